"""The uniform-random policy's return on each Gymnasium task, in Gymnasium's own CPU env.

    python -m jaxrl_cc.bench random_scores              # runs/bench/random_scores-TIMESTAMP.json
    python -m jaxrl_cc.bench random_scores --commit     # benchmarks/random_scores_cpu.json

Episode k is reset with seed k and steps actions drawn uniformly from the action box (numpy
generator seeded with k) until it terminates or reaches the 1,000-step limit. These means are the
`random` end of `jaxrl_cc.study.tasks.REFERENCES`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from jaxrl_cc.runs import provenance
from jaxrl_cc.bench.common import Output, write_json


@dataclass
class Args(Output):
    envs: list[str] = field(default_factory=lambda: ["hopper", "walker2d", "halfcheetah", "ant", "humanoid"])
    """tasks of jaxrl_cc.study.tasks.REFERENCES"""
    episodes: int = 100
    """episodes per task (reset seeds 0 .. episodes - 1)"""

    COMMITTED = "benchmarks/random_scores_cpu.json"
    KINDS = {"episodes": "count"}

    def check(self) -> None:
        """Every task has a Gymnasium reference."""
        from jaxrl_cc.study.tasks import REFERENCES

        bad = [e for e in self.envs if e not in REFERENCES]
        if bad or not self.envs:
            raise ValueError(f"envs={self.envs!r} is invalid; allowed: one or more of {', '.join(REFERENCES)}")


def episode_return(gym_id: str, seed: int) -> tuple[float, int]:
    """(undiscounted return, length) of one uniform-random episode of Gymnasium task `gym_id`."""
    import gymnasium as gym

    env = gym.make(gym_id)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    total, steps, done = 0.0, 0, False
    while not done:
        _, reward, terminated, truncated, _ = env.step(rng.uniform(low, high))
        total, steps, done = total + float(reward), steps + 1, terminated or truncated
    env.close()
    return total, steps


def main(args: Args) -> dict:
    from jaxrl_cc.study.tasks import REFERENCES, reference

    record = {**provenance.record(device=False), "device": "CPU (Gymnasium, float64 MuJoCo)", "simulator": "gymnasium",
              "episodes": args.episodes, "tasks": {}}
    for env in args.envs:
        gym_id = reference(env).gymnasium_id
        runs = [episode_return(gym_id, k) for k in range(args.episodes)]
        returns = np.array([r for r, _ in runs])
        record["tasks"][env] = {"gymnasium_id": gym_id, "mean": round(float(returns.mean()), 1),
                                "std": round(float(returns.std()), 1),
                                "mean_length": float(np.mean([n for _, n in runs])),
                                "in_references": REFERENCES[env].random}
        print(env, record["tasks"][env], flush=True)
        write_json(args.out, record)
    return record
