"""Benchmarks: the programs and measurements behind the figures in `benchmarks/`, and the GPU stages.
Imports every layer, the study and cli; nothing of jaxrl_cc imports it.
"""
