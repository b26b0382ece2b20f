"""Every Gymnasium task on both MJX implementations ("jax" and MuJoCo Warp) against Gymnasium's CPU task (float64).

Two checks per task and implementation, on states Gymnasium itself produced (`jaxrl_cc.evaluation.conformance`):
one step from each of N states of Gymnasium rollouts under varied actions (teacher-forced), and 20 steps
open loop from N reset-noise states under the same random actions on both sides.

Bounds. On its default implementation (the one that conforms, `base.default_impl`) a task's one-step errors at
the 99th percentile over states are within 1e-3 on the observation and on the reward (Humanoid's observation:
1e-2, `OBS_BOUNDS` says why). The observation's error
is scaled by max(1, |Gymnasium's value|): float32 rounds relative to magnitude, and Humanoid's contact forces
reach ~2,000 (2e-5 relative there is 0.04 absolute); the absolute error is measured and tabled beside it.
Open loop the errors compound, and contacts make the dynamics chaotic (one HalfCheetah episode of 32 leaves
1e-3 after 6 steps on both implementations): at every step t the median episode is within (1 + t) times the
one-step bound. Where MJX's JAX
implementation departs from MuJoCo (Ant: the friction pyramid of steep capsule contacts, docs/environment.md)
the departure is checked to be there, and bounded by the contact forces' clip width.

The figures of docs/environment.md's table are these tests' measurements: each test compares its figures with
its record under benchmarks/conformance/ (within a factor of 3: float32 arithmetic differs between CPUs), and
`JAXRL_CC_RECORD_CONFORMANCE=1` writes them there; `test_the_docs_table_is_the_records` checks the table.
"""

from __future__ import annotations

import json
import os
import pathlib
from importlib.metadata import version

import numpy as np
import pytest

from jaxrl_cc.evaluation import conformance as ref
from jaxrl_cc.envs import base, make_env

ROOT = pathlib.Path(__file__).resolve().parents[1]
RECORDS = ROOT / "benchmarks" / "conformance"
N, HORIZON = 32, 20
TASKS = {"walker2d": "Walker2d-v5", "hopper": "Hopper-v5", "halfcheetah": "HalfCheetah-v5", "ant": "Ant-v5",
         "humanoid": "Humanoid-v5"}
OBS_BOUND, REWARD_BOUND = 1e-3, 1e-3
# Humanoid's contact forces are what its constraint solution leaves ill-determined: on Gymnasium's own states
# MuJoCo's PGS (its XML's) and Newton solvers, both in float64, differ by 4.6e-3 on them at the 99th percentile
# (forces of a few N to ~2,000), and Newton on Warp (100 iterations or 8) by 8.6e-3 from MuJoCo's Newton, 1.4e-3
# scaled; its positions and velocities stay within 1e-4 (tests/test_locomotion.py bounds them by 1e-3). Its
# observation bound is 1e-2.
OBS_BOUNDS = {"humanoid": 1e-2}
DEPARTS = {("ant", "jax")}  # MJX-JAX's contact departs from MuJoCo's here (module docstring)
# Ant on Warp, its default, runs by default; the others with the slow tests. On a 2-core CPU JAX's Humanoid step
# compiles in ~3 min, Ant's in ~40 s, the others' in ~10 s (Walker2d's JAX conformance runs by default in
# tests/test_env.py); a task's Warp kernels in 20 to 60 s, once per session.
SLOW = {(task, impl) for task in TASKS for impl in ("jax", "warp")} - {("ant", "warp")}
CASES = [pytest.param(task, impl, marks=[pytest.mark.slow] if (task, impl) in SLOW else [], id=f"{task}-{impl}")
         for task in TASKS for impl in ("jax", "warp")]

try:
    import warp  # noqa: F401

    HAS_WARP = True
except ImportError:
    HAS_WARP = False


def measure(task: str, impl: str, seed: int = 5) -> dict:
    """One-step and open-loop statistics of `task` on `impl` against Gymnasium (`jaxrl_cc.evaluation.conformance`)."""
    env = make_env(task, impl=impl, **({"naconmax": 8 * N} if impl == "warp" else {}))
    env_id = TASKS[task]
    step = ref.batched_step(env)  # one program for the reset and the stepped states
    states = ref.collect_states(N, seed=seed, env_id=env_id, every=5)
    inputs = ref.open_loop_inputs(N, HORIZON, seed=seed + 2, env_id=env_id)
    return {"task": task, "task_order": list(TASKS).index(task), "gymnasium_id": env_id, "impl": impl,
            "default": base.default_impl(task) == impl, "physics_precision": env.physics_precision,
            "versions": {name: version(name) for name in ("jax", "mujoco", "mujoco-mjx", "warp-lang", "gymnasium")
                         if name != "warp-lang" or HAS_WARP},
            "one_step": ref.one_step_errors(env, ref.gym_one_step(states, env_id), step),
            "open_loop": ref.open_loop_errors(env, inputs, ref.gym_open_loop(inputs, env_id), step)}


def check_bounds(record: dict) -> None:
    """The module docstring's bounds on `record` (a `measure`)."""
    one, loop = record["one_step"], record["open_loop"]
    if (record["task"], record["impl"]) in DEPARTS:
        assert one["obs_p99_abs_err"] > 10 * OBS_BOUND, one  # the departure is there (else: revisit the default)
        assert one["obs_max_abs_err"] <= 1.0 + 1e-5 and one["reward_p99_abs_err"] < 0.5, one
        return
    bound = OBS_BOUNDS.get(record["task"], OBS_BOUND)
    assert one["obs_p99_scaled_err"] <= bound and one["reward_p99_abs_err"] <= REWARD_BOUND, one
    assert one["terminated_agreement"] >= 1 - 1 / N, one  # one state may sit within float32 of a health limit
    growth = bound * (1 + np.arange(HORIZON))
    median = np.asarray(loop["obs_median_scaled_err_per_step"])
    assert (median <= growth).all(), median


def check_record(record: dict) -> None:
    """`record`'s figures equal its committed record's within a factor of 3 (1e-6 absolute), or are written there."""
    path = RECORDS / f"{record['task']}_{record['impl']}.json"
    if os.environ.get("JAXRL_CC_RECORD_CONFORMANCE") == "1":
        RECORDS.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(record, indent=1) + "\n")
        return
    saved = json.loads(path.read_text())
    for part in ("one_step", "open_loop"):
        for key in ("obs_p99_abs_err", "obs_p99_scaled_err", "reward_p99_abs_err", "obs_median_scaled_err",
                    "reward_median_abs_err"):
            was, now = saved[part][key], record[part][key]
            assert was / 3 - 1e-6 <= now <= 3 * was + 1e-6, (part, key, was, now)


@pytest.mark.parametrize("task,impl", CASES)
def test_one_step_and_open_loop_conformance(task, impl):
    if impl == "warp" and not HAS_WARP:
        pytest.skip("warp-lang is not installed (pip install 'mujoco-mjx[warp]')")
    record = measure(task, impl)
    print(task, impl, {k: record["one_step"][k] for k in ("obs_p99_abs_err", "obs_p99_scaled_err",
                                                          "reward_p99_abs_err")})
    check_bounds(record)
    check_record(record)


def test_the_docs_table_is_the_records():
    """docs/environment.md's conformance table is `conformance.table` of the records, every task on both."""
    records = [json.loads(p.read_text()) for p in sorted(RECORDS.glob("*.json"))]
    assert {(r["task"], r["impl"]) for r in records} == {(t, i) for t in TASKS for i in ("jax", "warp")}
    assert all(r["default"] == (base.default_impl(r["task"]) == r["impl"]) for r in records)
    assert ref.table(records) in (ROOT / "docs" / "environment.md").read_text()
