"""Evaluation beyond training: uncertainty sets, the Gymnasium cross-check, conformance to Gymnasium, rendering.
Imports common, envs, algos, training and deploy (the Gymnasium loop an exported policy plays).
"""
