"""Throughput of the batched MJX Walker2d-v5 against a bare `mjx.step` loop, and solver trade-offs.

    python experiments/bench_env.py                            # runs/bench/env_throughput-TIMESTAMP.json
    python -m jaxrl_cc.bench env_throughput --commit           # benchmarks/env_throughput.json

For each batch size, both programs run `steps` environment steps inside one `lax.scan`
(random actions drawn inside the scan for both): the bare loop calls `mjx.step`
`frame_skip` times per env step on the same model; ours calls `Walker2d.step` (rewards,
health, observation, non-finite guard) and, separately, the `AutoReset` wrapper used for
training. Compile time is reported apart. Then, at one batch size, the constraint
solver's `iterations`/`ls_iterations` are swept against throughput and against the
one-step error versus Gymnasium's CPU env on reference states in `benchmarks/data/`.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
from jaxrl_cc.envs._mjx import mjx

from jaxrl_cc.runs import provenance
from jaxrl_cc.bench.common import Output, compile_all, env_program, median_time, steps_per_call, write_json
from jaxrl_cc.envs.walker2d import DEFAULT_PHYSICS_PRECISION, Walker2d
from jaxrl_cc.envs.wrappers import AutoReset


@dataclass
class Args(Output):
    batch_sizes: list[int] = field(default_factory=lambda: [1024, 4096, 16384, 65536])
    steps: int = 100
    """env steps per timed call (at most; see transitions_per_call)"""
    transitions_per_call: int = 409_600
    """cap on batch x steps per timed call: a batch B runs min(steps, max(min_steps, this // B)) steps,
    so that large batches stay within a device command (65536 x 100 steps take ~65 s per call on an H100)"""
    min_steps: int = 10
    autoreset_batches: list[int] | None = None
    """batch sizes at which the auto-reset wrapper is also timed (default: every batch size)"""
    repeats: int = 3
    solver_batch: int = 4096
    solver_settings: list[str] = field(default_factory=lambda: ["8,8", "4,8", "2,4", "1,4", "16,16", "100,50"])
    """ITERATIONS,LS_ITERATIONS pairs for the solver sweep"""
    compile_workers: int = 8
    """programs compiled concurrently in threads before timing (1: one after the other)"""
    reference: str = "benchmarks/data/gym_reference.npz"
    """the Gymnasium reference transitions (experiments/make_gym_reference.py)"""

    COMMITTED = "benchmarks/env_throughput.json"
    KINDS = {"batch_sizes": "count", "steps": "count", "transitions_per_call": "count", "min_steps": "count",
             "autoreset_batches": "count", "repeats": "count", "solver_batch": "count", "compile_workers": "count"}

    def check(self) -> None:
        """Every solver setting is ITERATIONS,LS_ITERATIONS, two positive ints."""
        for setting in self.solver_settings:
            parts = setting.split(",")
            if len(parts) != 2 or not all(p.strip().isdigit() and int(p) >= 1 for p in parts):
                raise ValueError(f"solver_settings: {setting!r} is invalid; allowed: ITERATIONS,LS_ITERATIONS "
                                 "(two ints >= 1)")


def _time(compiled, *args, repeats: int):
    """(compile seconds, median run seconds) of `compiled` = (executable, compile_s) from `compile_all`."""
    exe, compile_s = compiled
    return compile_s, median_time(exe, *args, repeats=repeats)


def steps_for(args: Args, batch: int) -> int:
    """Env steps per timed call at `batch` (see `Args.transitions_per_call`)."""
    return steps_per_call(batch, args.transitions_per_call, args.min_steps, args.steps)


def bare_program(env: Walker2d, steps: int):
    model, frame_skip, nu = env.model, env.frame_skip, env.action_size

    def run(data, key):
        def body(carry, _):
            data, key = carry
            key, k = jax.random.split(key)
            ctrl = jax.random.uniform(k, (data.qpos.shape[0], nu), minval=-1, maxval=1)
            data = data.replace(ctrl=ctrl)
            with jax.default_matmul_precision(env.physics_precision):  # as inside Walker2d.step
                data = jax.vmap(lambda d: jax.lax.fori_loop(0, frame_skip, lambda _, x: mjx.step(model, x), d))(data)
            return (data, key), None

        (data, _), _ = jax.lax.scan(body, (data, key), None, length=steps)
        return data.qpos

    return run


def throughput(args: Args, rows: list[dict], save) -> list[dict]:
    env = Walker2d()
    wrapped = AutoReset(env)
    key = jax.random.PRNGKey(1)
    jobs = {}
    for b in args.batch_sizes:
        keys = jax.ShapeDtypeStruct((b, 2), jnp.uint32)
        n = steps_for(args, b)
        jobs[("bare", b)] = (bare_program(env, n), (jax.eval_shape(jax.vmap(env.reset), keys).data, key))
        jobs[("env", b)] = (env_program(env, n, env.action_size), (jax.eval_shape(jax.vmap(env.reset), keys), key))
        if args.autoreset_batches is None or b in args.autoreset_batches:
            jobs[("autoreset", b)] = (env_program(wrapped, n, env.action_size),
                                      (jax.eval_shape(jax.vmap(wrapped.reset), keys), key))
    t0 = time.perf_counter()
    compiled = compile_all(jobs, args.compile_workers)
    print(f"compiled {len(jobs)} throughput programs in {time.perf_counter() - t0:.1f} s "
          f"({args.compile_workers} worker(s))", flush=True)
    for b in args.batch_sizes:
        n = steps_for(args, b)
        keys = jax.random.split(jax.random.PRNGKey(0), b)
        state = jax.vmap(env.reset)(keys)
        c_bare, t_bare = _time(compiled.pop(("bare", b)), state.data, key, repeats=args.repeats)
        c_env, t_env = _time(compiled.pop(("env", b)), state, key, repeats=args.repeats)
        row_ar = {}
        if ("autoreset", b) in compiled:
            ar_state = jax.vmap(wrapped.reset)(keys)
            c_ar, t_ar = _time(compiled.pop(("autoreset", b)), ar_state, key, repeats=args.repeats)
            row_ar = {"autoreset_env_steps_per_s": b * n / t_ar, "autoreset_over_bare": t_bare / t_ar,
                      "autoreset_compile_s": c_ar}
        del state
        row = {
            "batch": b,
            "steps_per_call": n,
            "bare_mjx_steps_per_s": b * n / t_bare,
            "env_steps_per_s": b * n / t_env,
            "env_over_bare": t_bare / t_env,
            "compile_s": {"bare": c_bare, "env": c_env},
            **row_ar,
        }
        print(json.dumps(row), flush=True)
        rows.append(row)
        save()  # a run cut short still leaves what it measured
    return rows


def solver_sweep(args: Args, rows: list[dict], save, throughput_rows: list[dict] = ()) -> list[dict]:
    ref = np.load(args.reference)
    opt = Walker2d().mj_model.opt
    # the default solver at solver_batch, if the throughput table timed it: reused, not compiled again
    measured = next((r for r in throughput_rows if r["batch"] == args.solver_batch), None)
    envs, jobs = {}, {}
    keys_spec = jax.ShapeDtypeStruct((args.solver_batch, 2), jnp.uint32)
    ref_qpos, ref_qvel = jnp.asarray(ref["qpos"], jnp.float32), jnp.asarray(ref["qvel"], jnp.float32)
    for setting in args.solver_settings:
        it, ls = (int(x) for x in setting.split(","))
        env = envs[setting] = Walker2d(solver_iterations=it, ls_iterations=ls)
        start = jax.eval_shape(jax.vmap(env.reset_to), ref_qpos, ref_qvel)
        jobs[("conformance", setting)] = (jax.vmap(env.step), (start, jnp.asarray(ref["action"])))
        if measured is None or (it, ls) != (opt.iterations, opt.ls_iterations):
            jobs[("timed", setting)] = (env_program(env, steps_for(args, args.solver_batch), env.action_size),
                                        (jax.eval_shape(jax.vmap(env.reset), keys_spec), jax.random.PRNGKey(1)))
    t0 = time.perf_counter()
    compiled = compile_all(jobs, args.compile_workers)
    print(f"compiled {len(jobs)} solver-sweep programs in {time.perf_counter() - t0:.1f} s", flush=True)
    for setting in args.solver_settings:
        it, ls = (int(x) for x in setting.split(","))
        env = envs[setting]
        start = jax.vmap(env.reset_to)(ref_qpos, ref_qvel)
        out = compiled[("conformance", setting)][0](start, jnp.asarray(ref["action"]))
        obs_err = np.abs(np.asarray(out.obs) - ref["obs"]).max(axis=-1)
        rew_err = np.abs(np.asarray(out.reward) - ref["reward"])
        term_agree = float(np.mean(np.asarray(out.terminated) == ref["terminated"]))
        if ("timed", setting) not in compiled:  # the default solver at this batch was timed above
            c, t = measured["compile_s"]["env"], args.solver_batch * measured["steps_per_call"] / measured["env_steps_per_s"]
        else:
            keys = jax.random.split(jax.random.PRNGKey(0), args.solver_batch)
            state = jax.vmap(env.reset)(keys)
            c, t = _time(compiled.pop(("timed", setting)), state, jax.random.PRNGKey(1), repeats=args.repeats)
        row = {
            "iterations": it,
            "ls_iterations": ls,
            "batch": args.solver_batch,
            "env_steps_per_s": args.solver_batch * steps_for(args, args.solver_batch) / t,
            "obs_max_abs_err": float(obs_err.max()),
            "obs_median_abs_err": float(np.median(obs_err)),
            "reward_max_abs_err": float(rew_err.max()),
            "terminated_agreement": term_agree,
            "compile_s": c,
            "num_reference_states": int(len(rew_err)),
        }
        print(json.dumps(row), flush=True)
        rows.append(row)
        save()
    return rows


def main(args: Args) -> None:
    result = {
        **provenance.record(),
        "physics_precision": DEFAULT_PHYSICS_PRECISION,
        "matmul_precision": str(jax.config.jax_default_matmul_precision),  # None: the backend default (may use TF32 on GPU)
        "max_steps_per_call": args.steps,
        "transitions_per_call": args.transitions_per_call,
    }
    result["throughput"], result["solver_sweep"] = [], []
    save = lambda: write_json(args.out, result)  # noqa: E731
    throughput(args, result["throughput"], save)
    solver_sweep(args, result["solver_sweep"], save, result["throughput"])
