"""A/B of `Walker2d.step`'s per-instance `jax.jit` (commit 51d7866) against the step before it.

    python experiments/ab_step_jit.py --batch 4096 --steps 100 --commit   # benchmarks/step_jit_ab.json

See `jaxrl_cc.bench.step_jit_ab` for what is compared.
"""

import sys

from jaxrl_cc import cli
from jaxrl_cc.bench import step_jit_ab

if __name__ == "__main__":
    sys.exit(cli.script(step_jit_ab.Args, step_jit_ab.main))
