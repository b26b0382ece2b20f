"""Gymnasium Walker2d-v5 one-step transitions (CPU, float64): `benchmarks/data/gym_reference.npz` with --commit.

    python experiments/make_gym_reference.py [N]

See `jaxrl_cc.bench.gym_reference`.
"""

import sys

from jaxrl_cc import cli
from jaxrl_cc.bench import gym_reference

if __name__ == "__main__":
    sys.exit(cli.script(gym_reference.Args, gym_reference.main))
