"""Benchmarks: programs and measurements behind the figures in `benchmarks/`, run by scripts in `experiments/`."""
