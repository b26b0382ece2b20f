"""Reference scores per task, for normalizing returns across tasks (the cross-task aggregate).

A normalized score is `(R - random) / (reference - random)`: 0 is the uniform-random policy, 1 the
reference. As in rliable's aggregates (Agarwal et al., 2021), it puts tasks whose returns live on
different scales (Hopper's ~3,500 against HalfCheetah's ~10,000) on one axis.

* `random`: the mean undiscounted return of uniform random actions in Gymnasium's own v5 env
  (float64 MuJoCo on the CPU, 1,000-step limit), over 100 episodes from seeds 0-99:
  `python -m jaxrl_cc.bench random_scores` (benchmarks/random_scores_cpu.json). Measured, not
  quoted, because the v5 tasks differ from the v3 ones in published tables.
* `reference`: the best `mean_reward` that rl-baselines3-zoo's `benchmark.md` reports for the task
  (single trained agents of 1M-2M steps, deterministic policy, on the v3 tasks), with its algorithm;
  `zoo` keeps that table's figures for the algorithms jaxrl_cc has. The v3 and v5 rewards are the
  same terms for Hopper, Walker2d, HalfCheetah and Humanoid; Ant-v5 adds no contact cost by default
  where Ant-v3 had one, and its healthy range differs, so Ant's figure is a guide, not an equal.
"""

from __future__ import annotations

from typing import NamedTuple

ZOO = "rl-baselines3-zoo benchmark.md (DLR-RM/rl-baselines3-zoo, v3 tasks, one run each)"


class TaskReference(NamedTuple):
    gymnasium_id: str
    random: float  # uniform random actions, Gymnasium v5 (module docstring)
    reference: float  # the zoo's best figure for the task
    reference_algo: str
    zoo: dict[str, float]  # the zoo's figure for each of our algorithms that it lists


REFERENCES: dict[str, TaskReference] = {
    "hopper": TaskReference("Hopper-v5", 17.0, 3754.2, "tqc",
                            {"td3": 3606.4, "sac": 2325.5, "ppo": 2410.4, "a2c": 733.5}),
    "walker2d": TaskReference("Walker2d-v5", 1.9, 4933.1, "trpo",
                              {"td3": 4717.8, "sac": 3863.2, "ppo": 3478.8}),
    "halfcheetah": TaskReference("HalfCheetah-v5", -275.9, 12089.9, "tqc",
                                 {"td3": 9655.7, "sac": 9535.5, "ppo": 5819.1, "a2c": 3041.2}),
    "ant": TaskReference("Ant-v5", -51.9, 5813.3, "td3", {"td3": 5813.3, "sac": 4615.8, "ppo": 1327.2}),
    "humanoid": TaskReference("Humanoid-v5", 109.9, 7239.3, "tqc", {"td3": 5566.7, "sac": 6232.3}),
}


def reference(env: str) -> TaskReference:
    """The reference of task `env` (a registered env name); ValueError naming the tasks that have one."""
    if env not in REFERENCES:
        raise ValueError(f"task {env!r} has no reference score for normalizing; tasks with one: "
                         f"{', '.join(REFERENCES)}")
    return REFERENCES[env]


def normalized(env: str, returns):
    """`returns` (any shape) of task `env` as normalized scores (module docstring), same shape."""
    import numpy as np

    ref = reference(env)
    return (np.asarray(returns, dtype=np.float64) - ref.random) / (ref.reference - ref.random)
