"""One-step error of Walker2d against Gymnasium for several solver caps (CPU).

    python experiments/solver_conformance.py                     # runs/bench/solver_conformance-TIMESTAMP.json
    python -m jaxrl_cc.bench solver_conformance --commit         # benchmarks/solver_conformance_cpu.json

For every (iterations, ls_iterations) in `SETTINGS`, the reference states of `benchmarks/data/gym_reference.npz`
are stepped once and compared with Gymnasium's next observation, reward and termination; one JSON row per
setting is printed, and all of them are written to `--out` (`jaxrl_cc.bench.common.Output`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl_cc.bench.common import Output, write_json
from jaxrl_cc.envs.walker2d import Walker2d

SETTINGS = [(100, 50), (8, 8), (4, 8), (4, 4), (2, 4), (1, 4)]


@dataclass
class Args(Output):
    reference: str = "benchmarks/data/gym_reference.npz"
    """the Gymnasium reference transitions (experiments/make_gym_reference.py)"""

    COMMITTED = "benchmarks/solver_conformance_cpu.json"


def row(ref: dict, it: int, ls: int) -> dict:
    """The errors of one step at solver caps (`it`, `ls`) on the reference states `ref`."""
    env = Walker2d(solver_iterations=it, ls_iterations=ls)
    start = jax.vmap(env.reset_to)(jnp.asarray(ref["qpos"], jnp.float32), jnp.asarray(ref["qvel"], jnp.float32))
    out = jax.jit(jax.vmap(env.step))(start, jnp.asarray(ref["action"]))
    e = np.abs(np.asarray(out.obs) - ref["obs"]).max(axis=-1)
    r = np.abs(np.asarray(out.reward) - ref["reward"])
    return dict(iterations=it, ls_iterations=ls, obs_max_abs_err=float(e.max()), obs_p99_abs_err=float(np.quantile(e, 0.99)),
                obs_median_abs_err=float(np.median(e)), frac_states_obs_err_gt_1e3=float(np.mean(e > 1e-3)),
                reward_max_abs_err=float(r.max()),
                terminated_agreement=float(np.mean(np.asarray(out.terminated) == ref["terminated"])))


def main(args: Args) -> list[dict]:
    ref = np.load(args.reference)
    rows = []
    for it, ls in SETTINGS:
        rows.append(row(ref, it, ls))
        print(json.dumps(rows[-1]), flush=True)
    write_json(args.out, rows)
    return rows
