"""Runs: the spec, its plan, programs, loop and runner, the run folder, outputs, checkpoints, policies, devices.
Imports every layer below (common, envs, algos, training, evaluation, deploy); study, bench and cli import it.
"""
