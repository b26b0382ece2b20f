"""Write `benchmarks/data/gym_reference.npz`: Gymnasium Walker2d-v5 one-step transitions (CPU, float64).

    python experiments/make_gym_reference.py [N]

See `jaxrl_cc.bench.gym_reference`.
"""

import tyro

from jaxrl_cc.bench import gym_reference

if __name__ == "__main__":
    gym_reference.main(tyro.cli(gym_reference.Args))
