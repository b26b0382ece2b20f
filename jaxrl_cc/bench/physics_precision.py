"""Error against Gymnasium and env throughput of the physics at each `physics_precision`, in one process.

For every setting in `PHYSICS_PRECISIONS` ("highest": true float32 products; "default": the
backend's own, TF32 on tensor-core GPUs) it measures, on the same device:

* the one-step teacher-forced error on the reference states of `benchmarks/data/gym_reference.npz`
  (`conformance.one_step_errors`);
* the open-loop error over `horizon` steps of `num_episodes` episodes against Gymnasium run here
  on the host (`conformance.open_loop_errors`);
* env steps/s of `Walker2d.step` at each batch size (`common.env_program`, random actions drawn
  inside one `lax.scan`), the settings timed alternately, with the ratio highest / default.

All programs are compiled before anything is timed; the record is rewritten after each part, so a
run cut off keeps what it measured.

    python experiments/bench_physics_precision.py                   # runs/bench/physics_precision-TIMESTAMP.json
    python -m jaxrl_cc.bench physics_precision --commit             # benchmarks/physics_precision.json
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl_cc.evaluation import conformance
from jaxrl_cc.runs import provenance
from jaxrl_cc.bench.common import Output, compile_all, env_program, median_time, steps_per_call, write_json
from jaxrl_cc.envs.walker2d import PHYSICS_PRECISIONS, Walker2d


@dataclass
class Args(Output):
    batch_sizes: list[int] = field(default_factory=lambda: [4096, 16384])
    transitions_per_call: int = 409_600
    """batch x steps per timed call: a batch B runs max(min_steps, this // B) steps"""
    min_steps: int = 10
    repeats: int = 3
    num_episodes: int = 64
    """open-loop episodes per setting"""
    horizon: int = 20
    """open-loop steps per episode"""
    reference: str = "benchmarks/data/gym_reference.npz"
    compile_workers: int = 8

    COMMITTED = "benchmarks/physics_precision.json"
    KINDS = {"batch_sizes": "count", "transitions_per_call": "count", "min_steps": "count", "repeats": "count",
             "num_episodes": "count", "horizon": "count", "compile_workers": "count"}


def steps_for(args: Args, batch: int) -> int:
    return steps_per_call(batch, args.transitions_per_call, args.min_steps)


def _jobs(args: Args, envs: dict[str, Walker2d], ref: dict, inputs: dict) -> dict:
    jobs = {}
    for p, env in envs.items():
        one = jax.eval_shape(jax.vmap(env.reset_to), jnp.asarray(ref["qpos"], jnp.float32), jnp.asarray(ref["qvel"], jnp.float32))
        jobs[("one_step", p)] = (jax.vmap(env.step), (one, jnp.asarray(ref["action"], jnp.float32)))
        ol = jax.eval_shape(jax.vmap(env.reset_to), jnp.asarray(inputs["qpos0"], jnp.float32),
                            jnp.asarray(inputs["qvel0"], jnp.float32))
        jobs[("open_loop", p)] = (jax.vmap(env.step), (ol, jnp.asarray(inputs["actions"][0])))
        for b in args.batch_sizes:
            keys = jax.ShapeDtypeStruct((b, 2), jnp.uint32)
            jobs[("throughput", p, b)] = (env_program(env, steps_for(args, b), env.action_size),
                                          (jax.eval_shape(jax.vmap(env.reset), keys), jax.random.PRNGKey(1)))
    return jobs


def run(args: Args) -> dict[str, Any]:
    result = {**provenance.record(), "what": "Walker2d physics_precision: error vs Gymnasium and env steps/s",
              "global_matmul_precision": str(jax.config.jax_default_matmul_precision),
              "solver": {"iterations": 8, "ls_iterations": 8}, "conformance": {}, "throughput": []}
    save = lambda: write_json(args.out, result)  # noqa: E731
    envs = {p: Walker2d(physics_precision=p) for p in PHYSICS_PRECISIONS}
    ref = dict(np.load(args.reference))
    t0 = time.perf_counter()
    inputs = conformance.open_loop_inputs(args.num_episodes, args.horizon)
    gym = conformance.gym_open_loop(inputs)
    result["gymnasium_open_loop_s"] = round(time.perf_counter() - t0, 2)
    t0 = time.perf_counter()
    compiled = compile_all(_jobs(args, envs, ref, inputs), args.compile_workers)
    result["compile_s"] = {" ".join(map(str, k)): round(v[1], 2) for k, v in compiled.items()}
    print(f"compiled {len(compiled)} programs in {time.perf_counter() - t0:.1f} s", flush=True)
    for p, env in envs.items():
        result["conformance"][p] = {
            "one_step": conformance.one_step_errors(env, ref, compiled[("one_step", p)][0]),
            "open_loop": conformance.open_loop_errors(env, inputs, gym, compiled[("open_loop", p)][0]),
        }
        print(p, {k: v["obs_max_abs_err"] for k, v in result["conformance"][p].items()}, flush=True)
        save()
    for b in args.batch_sizes:
        state = jax.vmap(envs["highest"].reset)(jax.random.split(jax.random.PRNGKey(0), b))
        n = steps_for(args, b)
        times = {p: [] for p in envs}
        for _ in range(2):  # the settings alternate, so a drift of the card affects both
            for p in envs:
                times[p].append(median_time(compiled[("throughput", p, b)][0], state, jax.random.PRNGKey(1),
                                            repeats=args.repeats))
        row = {"batch": b, "steps_per_call": n,
               **{f"{p}_env_steps_per_s": b * n / min(t) for p, t in times.items()},
               "highest_over_default": min(times["default"]) / min(times["highest"])}
        print(row, flush=True)
        result["throughput"].append(row)
        save()
    return result
