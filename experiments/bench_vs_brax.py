"""Benchmark on MJX Walker2d-v5: ours (N vmapped seeds, wall-clock budget) vs Brax's own trainer.

    python experiments/bench_vs_brax.py --algo sac --num-seeds 5 --budget-s 240 --brax-budget-s 240

See `jaxrl_cc.bench.vs_brax` for what is compared.
"""

import tyro

from jaxrl_cc.bench import vs_brax

if __name__ == "__main__":
    vs_brax.main(tyro.cli(vs_brax.Args))
