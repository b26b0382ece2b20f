"""Gymnasium Walker2d-v5 one-step transitions (CPU, float64), the reference `benchmarks/data/gym_reference.npz`.

    python experiments/make_gym_reference.py [N]             # runs/bench/gym_reference-TIMESTAMP.npz
    python experiments/make_gym_reference.py [N] --commit    # benchmarks/data/gym_reference.npz
    python -m jaxrl_cc.bench gym_reference [N] --out ref.npz

States come from Gymnasium rollouts under varied actions (`jaxrl_cc.evaluation.conformance.collect_states`); each is
loaded with a zero solver warm start and stepped once. Used by the env benchmarks on machines
without gymnasium.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import numpy as np
import tyro

from jaxrl_cc.evaluation import conformance as ref
from jaxrl_cc.common.atomic import replacing as atomic
from jaxrl_cc.bench.common import Output


@dataclass
class Args(Output):
    n: tyro.conf.Positional[Annotated[int, tyro.conf.arg(metavar="N")]] = 256
    """reference states to write"""

    COMMITTED = "benchmarks/data/gym_reference.npz"
    KINDS = {"n": "count"}


def main(args: Args) -> None:
    n = args.n
    s = ref.collect_states(n, seed=11)
    obs, rew, term = [], [], []
    for i in range(n):
        o, r, t, _ = ref.step_from(s["qpos"][i], s["qvel"][i], s["action"][i][None])
        obs.append(o[0]), rew.append(r[0]), term.append(t[0])
    with atomic(args.out) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, qpos=s["qpos"], qvel=s["qvel"], action=s["action"], obs=np.stack(obs),
                            reward=np.asarray(rew), terminated=np.asarray(term, np.float32))
    print("wrote", n, "states to", args.out, "; terminated:", int(np.sum(term)))
