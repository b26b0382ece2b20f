"""Benchmark on MJX Walker2d-v5: ours (N vmapped seeds, wall-clock budget) vs Brax's own trainer.

    python experiments/bench_vs_brax.py --algo sac --num-seeds 5 --budget-s 240 --brax-budget-s 240

See `jaxrl_cc.bench.vs_brax` for what is compared.
"""

import sys

from jaxrl_cc import cli
from jaxrl_cc.bench import vs_brax

if __name__ == "__main__":
    sys.exit(cli.script(vs_brax.Args, vs_brax.main))
