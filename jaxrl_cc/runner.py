"""Host side of a training run: configs, compiled vmapped calls, progress, logs, plots, checkpoint.

The device does all the work inside `run_chunk` (one `lax.scan` of env steps and updates
per evaluation period); the host only logs between chunks. Used by `experiments/run.py`.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl_cc import buffer as rb
from jaxrl_cc import checkpoint as ckpt
from jaxrl_cc import presets
from jaxrl_cc import sharding
from jaxrl_cc.envs import make_env
from jaxrl_cc.train import example_transition, make_train
from jaxrl_cc.train_onpolicy import make_train as make_train_onpolicy

# Every XLA compilation in this process, counted through jax.monitoring: the training loop
# reads it before and after each chunk to prove nothing recompiles between chunks.
_COMPILES = [0]
_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


def _count_compile(event: str, duration: float, **kwargs: Any) -> None:
    if event == _COMPILE_EVENT:
        _COMPILES[0] += 1


jax.monitoring.register_event_duration_secs_listener(_count_compile)


class NonFiniteError(FloatingPointError):
    """A loss, metric or state became NaN/inf; the message names the step and the component."""


def parse_value(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"expected a number, got {text!r}") from None


def numeric_fields(config: Any) -> list[str]:
    return [f.name for f in dataclasses.fields(config) if f.metadata.get("pytree_node", True)]


def apply_overrides(config: Any, assignments: list[str]) -> Any:
    """`FIELD=VALUE` strings applied to a config; unknown or static fields are rejected by name."""
    allowed = numeric_fields(config)
    changes = {}
    for item in assignments:
        if "=" not in item:
            raise ValueError(f"--set expects FIELD=VALUE, got {item!r}")
        name, value = item.split("=", 1)
        if name not in allowed:
            raise ValueError(f"--set {name}: unknown hyperparameter for {type(config).__module__}; allowed: {', '.join(allowed)}")
        changes[name] = parse_value(value)
    return config.replace(**changes)


def check_finite(metrics: dict[str, np.ndarray], env_steps: int, labels: list[str]) -> None:
    for name, value in metrics.items():
        bad = ~np.isfinite(np.asarray(value, np.float64))
        if name in ("train_episode_return", "eval_return_std"):
            continue  # NaN means "no episode finished in this period"
        if bad.any():
            which = [labels[i] for i in np.flatnonzero(bad.reshape(-1))]
            raise NonFiniteError(f"non-finite {name} at env step {env_steps} in {', '.join(which)}")


def env_options(env_name: str, physics_precision: str) -> dict[str, Any]:
    """The env's constructor options a run records in config.json (`env_options`); checked here.

    `physics_precision` goes to the envs that take it (the MJX ones); PointMass has no physics.
    """
    from jaxrl_cc.envs import base
    from jaxrl_cc.envs.walker2d import check_physics_precision

    check_physics_precision(physics_precision, owner="--physics-precision: Walker2d")
    return {"physics_precision": physics_precision} if base.env_accepts(env_name, "physics_precision") else {}


def schedule(tc: Any, steps_per_iter: int) -> dict[str, Any]:
    """The env-step schedule a train config resolves to, per seed, and whether it rounds what was asked.

    The loop runs whole iterations of `steps_per_iter` transitions (the envs' step, or an on-policy
    rollout): the warm-up is rounded up to whole iterations, the evaluation period down (at least
    one), and the run ends after the last whole period that fits in `total_env_steps`.
    """
    warmup = tc.warmup_iters * steps_per_iter
    period = tc.iters_per_eval * steps_per_iter
    total = warmup + tc.num_evals * period
    rounded = (total != tc.total_env_steps or period != tc.eval_every
               or warmup != getattr(tc, "learning_starts", 0))
    text = (f"{total:,} env steps per seed = " + (f"warm-up {warmup:,} + " if warmup else "")
            + f"{tc.num_evals} evaluation period(s) of {period:,} ({tc.iters_per_eval} x {steps_per_iter:,})")
    if rounded:
        asked = [f"total_env_steps={tc.total_env_steps:,}", f"eval_every={tc.eval_every:,}"]
        if warmup:
            asked.append(f"learning_starts={tc.learning_starts:,}")
        text += (f"; asked {', '.join(asked)}: the loop runs whole iterations of {steps_per_iter:,} transitions "
                 "and stops after the last whole evaluation period that fits")
    return {"warmup_env_steps": warmup, "eval_period_env_steps": period, "num_evals": tc.num_evals,
            "total_env_steps": total, "rounded": rounded, "text": text}


def run(
    algo: str = "sac",
    preset: str = "default",
    num_seeds: int = 1,
    seed: int = 0,
    total_env_steps: int | None = None,
    num_envs: int | None = None,
    updates_per_step: int | None = None,
    batch_size: int | None = None,
    buffer_size: int | None = None,
    eval_every: int | None = None,
    set: list[str] | None = None,  # noqa: A002 - mirrors the CLI flag
    sweep: str | None = None,
    run_dir: str | None = None,
    checkpoint: bool = True,
    quiet: bool = False,
    time_budget_s: float | None = None,
    stop_at_return: float | None = None,
    stop_at_wall_s: float | None = None,
    algo_config: Any = None,
    rollout_length: int | None = None,
    resume: str | None = None,
    checkpoint_every: int = 5,
    devices: int | str = 1,
    shard_envs: bool = False,
    physics_precision: str = "highest",
    on_compiled: Callable[[], None] | None = None,
) -> dict:
    """Train `num_seeds` (x sweep values) agents; returns the summary dict also written to summary.json.

    With `resume=RUN_DIR` the run continues from its last checkpoint with the configuration
    saved in RUN_DIR/config.json (only `total_env_steps` may change, to extend the run);
    N steps then a resume to N+M steps equals N+M steps in one go. The whole training state
    is checkpointed every `checkpoint_every` evaluations and at the end.

    `devices` ("all" or N: the first N of `jax.devices()`) spreads the programs over several
    devices of this host (`jaxrl_cc.sharding`): the program axis is sharded, so the number of
    programs (seeds x sweep values) must be divisible by the device count. With `shard_envs`
    (PPO/A2C) each program's environment axis is sharded instead and gradients are averaged
    over all environments on all devices. The placement is not part of the run: a resumed run
    may use other devices. 1 device (the default) compiles the same programs as before.

    `time_budget_s` bounds the wall-clock after compilation (of this process, for a resumed run):
    the run stops before an evaluation period (chunk + evaluation) that would end past the budget,
    judged by how long the last one took, so it ends within the budget unless a period slows down.
    At least one period runs. Like `stop_at_wall_s`, it must be a positive finite number of seconds.

    `physics_precision` ("highest" or "default"): the precision of the matrix products in the env's
    physics (`Walker2d(physics_precision=...)`); recorded in config.json's `env_options`, which
    `--resume` reuses.

    `on_compiled()`, if given, is called once after compiling and warming up, before the training
    clock (and `time_budget_s`) starts: e.g. to wait for its turn, so that processes sharing one
    device train one at a time (`experiments/ablation_td3.py`).

    `stop_at_return` ends the run after the first evaluation whose return, averaged over all
    programs (seeds x sweep values), is at least this value: "reached R within T seconds" then
    costs no more device time than it takes. `stop_at_wall_s` ends it after the first evaluation
    period that ends at least this many seconds into the run's training clock (the `wall_s` of
    metrics.csv, which a resumed run carries on): "train T seconds in all" over several processes.
    `summary["stopped_by"]` says what ended the run: "return", "wall", "time_budget" or
    "total_env_steps".
    """
    from rich.console import Console

    console = Console(quiet=quiet)
    args = dict(algo=algo, preset=preset, num_seeds=num_seeds, seed=seed, total_env_steps=total_env_steps,
                num_envs=num_envs, updates_per_step=updates_per_step, batch_size=batch_size, buffer_size=buffer_size,
                eval_every=eval_every, set=list(set or []), sweep=sweep, rollout_length=rollout_length,
                physics_precision=physics_precision)
    saved = None
    if resume is not None:
        saved = _read_run_config(resume)
        new_total = total_env_steps
        args = {**saved["args"], "set": []}  # `set` is already part of the saved algo_config
        if new_total is not None:
            args["total_env_steps"] = new_total
        algo, preset, num_seeds, seed, sweep = (args[k] for k in ("algo", "preset", "num_seeds", "seed", "sweep"))
        # a run saved before the option existed ran the backend's default precision
        physics_precision = saved.get("env_options", {}).get("physics_precision", "default")
        args["physics_precision"] = physics_precision
        total_env_steps, num_envs, updates_per_step, batch_size, buffer_size, eval_every, rollout_length = (
            args[k] for k in ("total_env_steps", "num_envs", "updates_per_step", "batch_size", "buffer_size",
                              "eval_every", "rollout_length"))
        set = []  # noqa: A001
        from jaxrl_cc.policy_io import _from_dict

        algo_config = _from_dict(presets.algo_module(algo).Config, saved["algo_config"])
        run_dir = resume
    if not isinstance(checkpoint_every, int) or checkpoint_every < 1:
        raise ValueError(f"checkpoint_every must be a positive int, got {checkpoint_every!r}")
    if stop_at_return is not None and (isinstance(stop_at_return, bool) or not isinstance(stop_at_return, (int, float))
                                       or not np.isfinite(stop_at_return)):
        raise ValueError(f"stop_at_return must be a finite number (a mean eval return) or None, got {stop_at_return!r}")
    _check_seconds("stop_at_wall_s", stop_at_wall_s)
    _check_seconds("time_budget_s", time_budget_s)
    module = presets.algo_module(algo)
    if not isinstance(num_seeds, int) or num_seeds < 1:
        raise ValueError(f"num_seeds must be a positive int, got {num_seeds!r}")
    base = algo_config if algo_config is not None else presets.algo_config(algo, preset)
    config = apply_overrides(base, list(set or []))
    tc = presets.train_config(algo, preset)
    on_policy = algo in presets.ON_POLICY
    common = dict(total_env_steps=total_env_steps, num_envs=num_envs, eval_every=eval_every)
    specific = (dict(rollout_length=rollout_length) if on_policy else
                dict(updates_per_step=updates_per_step, batch_size=batch_size, buffer_size=buffer_size))
    wrong = (dict(updates_per_step=updates_per_step, batch_size=batch_size, buffer_size=buffer_size) if on_policy
             else dict(rollout_length=rollout_length))
    for k, v in wrong.items():
        if v is not None:
            raise ValueError(f"--{k.replace('_', '-')} does not apply to {algo} "
                             f"({'on' if on_policy else 'off'}-policy); allowed: {', '.join(sorted(specific))}")
    tc = tc.replace(**{k: v for k, v in {**common, **specific}.items() if v is not None})
    tc.validate()
    config.validate()
    device_list = sharding.resolve_devices(devices)
    if shard_envs and not on_policy:
        raise ValueError(f"--shard-envs applies to the on-policy algorithms ({', '.join(presets.ON_POLICY)}), "
                         f"not {algo}; off-policy runs shard seeds with --devices alone")
    env_name = presets.preset_env(preset)
    env_opts = env_options(env_name, physics_precision)
    env = make_env(env_name, **env_opts)

    # --- the batch of programs: sweep values x seeds
    # FIELD=V1,V2,... ; FIELD1+FIELD2=V1,... sets every named field to each value (tied, e.g. all learning rates)
    sweep_field, sweep_values, tied = None, [None], []
    if sweep:
        if "=" not in sweep:
            raise ValueError(f"--sweep expects FIELD=V1,V2,... or FIELD1+FIELD2=V1,V2,..., got {sweep!r}")
        sweep_field, values = sweep.split("=", 1)
        tied = sweep_field.split("+")
        for name in tied:
            if name not in numeric_fields(config):
                raise ValueError(f"--sweep {name}: not a numeric hyperparameter; allowed: {', '.join(numeric_fields(config))}")
        sweep_values = [parse_value(v) for v in values.split(",") if v]
    labels = [f"seed={seed + s}" + (f",{sweep_field}={v:g}" if sweep_field else "") for v in sweep_values for s in range(num_seeds)]
    n = len(labels)
    if shard_envs:
        placement = sharding.Placement.envs(device_list, tc.num_envs)
    else:
        placement = sharding.Placement.programs(
            device_list, n, f"num_seeds={num_seeds} x {len(sweep_values)} sweep value(s)")
    keys = jnp.stack([jax.random.PRNGKey(seed + s) for _ in sweep_values for s in range(num_seeds)])
    if sweep_field:
        configs = jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x, jnp.float32) for x in xs]),
                               *[config.replace(**dict.fromkeys(tied, v)) for v in sweep_values for _ in range(num_seeds)])
        cfg_axis = 0
    else:
        configs, cfg_axis = config, None
    if not on_policy:
        # copies per device: the program axis is split, unless the "devices" share host RAM
        per_device = n if jax.default_backend() == "cpu" else n // placement.num_devices
        rb.check_capacity(tc.buffer_size, example_transition(env.observation_size, env.action_size), copies=per_device)
    steps_per_iter = tc.steps_per_iter if on_policy else tc.num_envs
    updates_per_iter = config.num_epochs * config.num_minibatches if on_policy else tc.updates_per_step

    backend = jax.default_backend()
    device = str(jax.devices()[0].device_kind)
    if backend == "cpu":
        console.print("[yellow]No GPU found: running on the CPU. MJX is slow here; the ETA below is measured, "
                      "not guessed (use --preset tiny for a smoke run).[/yellow]")
    console.print(f"{algo} | preset={preset} | env={env_name} | {n} program(s): {', '.join(labels)} | device: {device}"
                  + (f" | {placement.describe()}" if placement.mesh is not None else ""))

    sched = schedule(tc, steps_per_iter)
    if sched["rounded"]:
        console.print(f"schedule: {sched['text']}")

    tr = (make_train_onpolicy if on_policy else make_train)(module, env)
    ts_axes = state_axes(jax.eval_shape(lambda k, c: tr.init(k, c, tc), keys[0], config))
    ts_sh, batch_sh = placement.state(ts_axes), placement.batch
    keys = placement.put(keys, batch_sh)
    if cfg_axis == 0:
        configs = placement.put(configs, batch_sh)

    def vm(f):  # vmap over programs; the shared update counter stays unbatched (see state_axes)
        return jax.vmap(f, in_axes=(ts_axes, cfg_axis), out_axes=(ts_axes, 0))
    run_dir = run_dir or os.path.join("runs", f"{algo}-{preset}-{time.strftime('%Y%m%d-%H%M%S')}")
    os.makedirs(run_dir, exist_ok=True)
    resolved = {"args": args, "algo": algo, "preset": preset, "env": env_name, "env_options": env_opts, "labels": labels, "sweep_field": sweep_field,
                "sweep_values": sweep_values, "algo_config": _config_dict(config), "train_config": _config_dict(tc),
                "schedule": sched, "device": device, "packages": ckpt.package_versions(),
                "placement": {"devices": [str(d) for d in device_list], "sharded_axis": placement.axis}}
    if saved is not None:
        _check_same_run(saved, resolved)
    with open(os.path.join(run_dir, "config.json"), "w") as f:
        json.dump(resolved, f, indent=2, default=str)

    t0 = time.perf_counter()
    jit = placement.jit  # jax.jit; with several devices, outputs keep the inputs' placement
    init_fn = jit(jax.vmap(lambda k, c: tr.init(k, c, tc), in_axes=(0, cfg_axis), out_axes=ts_axes), ts_sh)
    warm_fn = jit(jax.vmap(lambda ts, c: tr.warmup(ts, c, tc), in_axes=(ts_axes, cfg_axis), out_axes=ts_axes),
                  ts_sh, donate_argnums=0)
    traces = {"chunk": 0, "eval": 0}  # Python side effects run once per trace

    def chunk_body(ts, c):
        traces["chunk"] += 1
        return tr.run_chunk(ts, c, tc, tc.iters_per_eval)

    def eval_body(ts, k, c):
        traces["eval"] += 1
        return tr.evaluate(ts, k, c, tc)

    chunk_fn = jit(vm(chunk_body), (ts_sh, batch_sh), donate_argnums=0)
    eval_fn = jit(jax.vmap(eval_body, in_axes=(ts_axes, 0, cfg_axis)), batch_sh)
    ts = init_fn(keys, configs)
    # trace both programs here; on an accelerator, compile them in two threads (XLA compiles outside
    # the GIL) while this thread runs the warm-up. On the CPU the host's cores also run the programs,
    # and overlapping only slows everything (measured on 2 cores). Eval keys get the keys' placement.
    lowered = (chunk_fn.lower(ts, configs), eval_fn.lower(ts, keys, configs))
    on_cpu = backend == "cpu"
    pool = ThreadPoolExecutor(max_workers=1 if on_cpu else 2)
    compiling = [pool.submit(low.compile) for low in lowered]
    if on_cpu:  # finish compiling before the warm-up runs
        for f in compiling:
            f.result()
    eval_key = jax.random.PRNGKey(10_000 + seed)
    ckpt_dir = os.path.join(run_dir, "checkpoint")
    rows, curve, start, train_s, wall0 = [], [], 0, 0.0, 0.0
    if saved is not None:
        ts, eval_key = ckpt.restore_train_state(ckpt_dir, ts)
        ts, eval_key = placement.put(jax.tree.map(jnp.asarray, ts), ts_sh), jnp.asarray(eval_key)
        meta = ckpt.load_meta(ckpt_dir)
        start, train_s, wall0 = meta["chunks_done"], meta["train_s"], meta["wall_s"]
        rows = _read_csv(os.path.join(run_dir, "metrics.csv"))[: start * n]
        curve = [(int(rows[c * n]["env_steps"]), np.array([rows[c * n + j]["eval_return"] for j in range(n)]))
                 for c in range(start)]
        console.print(f"resumed {run_dir} after {start} evaluation(s), {int(rows[-1]['env_steps']) if rows else 0} env steps")
    else:
        ts = warm_fn(ts, configs)
    compiled_chunk, compiled_eval = (f.result() for f in compiling)
    pool.shutdown()
    jax.block_until_ready(ts)
    compile_s = time.perf_counter() - t0
    console.print(f"compiled and warmed up in {compile_s:.1f} s")
    if on_compiled is not None:
        on_compiled()

    def save_checkpoint(chunks_done: int) -> None:  # metrics.csv is already current (written after each pass)
        ckpt.save_train_state(ckpt_dir, ts, eval_key,
                              meta={"config": resolved, "chunks_done": chunks_done, "train_s": train_s,
                                    "wall_s": time.perf_counter() - t_start})  # t_start counts wall0 in

    writer = _tensorboard(run_dir)
    total = sched["total_env_steps"]
    t_start = time.perf_counter() - wall0
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("env steps"),
               TextColumn("{task.fields[sps]} steps/s"), TextColumn("eval {task.fields[ret]}"),
               TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn()]
    last_saved = start
    stopped_by = "total_env_steps"
    with Progress(*columns, console=console, disable=quiet) as progress:
        done0 = int(curve[-1][0]) if curve else sched["warmup_env_steps"]
        task = progress.add_task(algo, total=total, completed=done0, sps="-", ret="-")
        loop_compiles = []  # XLA compilations during each pass of the loop (the first may compile host ops)
        for i in range(start, tc.num_evals):
            compiles0 = _COMPILES[0]
            t1 = time.perf_counter()
            ts, metrics = compiled_chunk(ts, configs)
            metrics = jax.device_get(metrics)
            dt = time.perf_counter() - t1
            train_s += dt
            eval_key, k = jax.random.split(eval_key)
            result = jax.device_get(compiled_eval(ts, placement.put(jax.random.split(k, n), batch_sh), configs))
            env_steps = int(np.asarray(jax.device_get(ts.env_steps))[0])
            metrics["eval_return"] = result.returns.mean(axis=-1)
            metrics["eval_return_std"] = result.returns.std(axis=-1)
            metrics["eval_length"] = result.lengths.mean(axis=-1)
            check_finite(metrics, env_steps, labels)
            sps = sched["eval_period_env_steps"] * n / dt
            wall_s = round(time.perf_counter() - t_start, 3)  # the run's training clock at this evaluation
            for j, label in enumerate(labels):
                row = {"program": label, "seed": seed + j % num_seeds,
                       "sweep_value": sweep_values[j // num_seeds], "env_steps": env_steps,
                       "wall_s": wall_s, "train_s": round(train_s, 3), **{k: float(np.asarray(v)[j]) for k, v in metrics.items()}}
                rows.append(row)
                if writer is not None:
                    for k2, v in row.items():
                        if isinstance(v, float):
                            writer.add_scalar(f"{label}/{k2}", v, env_steps)
            curve.append((env_steps, np.asarray(metrics["eval_return"])))
            _write_csv(os.path.join(run_dir, "metrics.csv"), rows)  # a run cut off keeps its curve so far
            mean_return = float(np.mean(metrics["eval_return"]))  # over all programs
            progress.update(task, completed=env_steps, sps=f"{sps:,.0f}", ret=f"{mean_return:.1f}")
            if checkpoint and (i + 1) % checkpoint_every == 0 and i + 1 < tc.num_evals:
                save_checkpoint(i + 1)
                last_saved = i + 1
            loop_compiles.append(_COMPILES[0] - compiles0)
            now = time.perf_counter()
            pass_s = now - t1  # this evaluation period: chunk, evaluation, logging, checkpoint
            session_s = now - t_start - wall0  # this process's training time (a resumed run's earlier part left out)
            if stop_at_return is not None and mean_return >= stop_at_return:
                stopped_by = "return"
                console.print(f"mean eval return {mean_return:.1f} >= {stop_at_return:g} (stop_at_return): stopping "
                              f"after {env_steps} env steps ({session_s:.0f} s after compiling)")
                break
            if stop_at_wall_s is not None and wall_s >= stop_at_wall_s:
                stopped_by = "wall"
                console.print(f"training clock {wall_s:.0f} s >= {stop_at_wall_s:g} s (stop_at_wall_s): stopping "
                              f"after {env_steps} env steps")
                break
            if budget_exhausted(session_s, pass_s, time_budget_s):
                stopped_by = "time_budget"
                console.print(f"time budget of {time_budget_s:.0f} s: stopping after {env_steps} env steps "
                              f"({session_s:.0f} s; one more evaluation period takes {pass_s:.0f} s)")
                break
    if writer is not None:
        writer.close()
    _plot(os.path.join(run_dir, "learning_curve.png"), curve, labels, algo, env_name)
    final = curve[-1][1]
    iters = len(curve) * tc.iters_per_eval
    summary = {
        "algo": algo, "preset": preset, "env": env_name, "device": device, "programs": labels,
        "final_eval_return": [float(x) for x in final], "final_eval_return_mean": float(np.mean(final)),
        "env_steps_per_program": int(curve[-1][0]), "compile_and_warmup_s": round(compile_s, 2),
        "train_s": round(train_s, 2), "wall_s_after_compile": round(time.perf_counter() - t_start, 2),
        "curve_env_steps": [int(c[0]) for c in curve], "curve_eval_return": [[float(x) for x in c[1]] for c in curve],
        "curve_wall_s": [r["wall_s"] for r in rows[:: n]],
        "env_steps_per_s_total": iters * steps_per_iter * n / train_s,
        "updates_per_s_per_program": iters * updates_per_iter / train_s,
        "run_dir": run_dir,
        "num_devices": placement.num_devices, "sharded_axis": placement.axis,
        "state_devices": sharding.devices_of(ts),
        "traces": dict(traces),
        "compiles_per_loop_pass": loop_compiles,
        "stopped_by": stopped_by, "stop_at_return": stop_at_return,
        "stop_at_wall_s": stop_at_wall_s, "time_budget_s": time_budget_s,
    }
    if any(loop_compiles[1:]):
        console.print(f"[yellow]warning: XLA compiled during later training chunks {loop_compiles}: "
                      "something in the loop retraces[/yellow]")
    if checkpoint and len(curve) > last_saved:
        save_checkpoint(len(curve))
    with open(os.path.join(run_dir, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    console.print(f"final eval return {summary['final_eval_return_mean']:.1f} (per program: "
                  f"{', '.join(f'{x:.0f}' for x in final)}) after {summary['env_steps_per_program']} steps; "
                  f"{summary['env_steps_per_s_total']:,.0f} env steps/s; outputs in {run_dir}")
    return summary


def _check_seconds(name: str, value: Any) -> None:
    """Raise unless `value` is None or a positive finite number of seconds (bools refused)."""
    if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                              or not 0 < value < float("inf")):
        raise ValueError(f"{name} must be a positive finite number of seconds or None, got {value!r}")


def budget_exhausted(elapsed_s: float, last_pass_s: float, budget_s: float | None) -> bool:
    """Whether one more evaluation period, taking as long as the last (`last_pass_s`), would end
    past `budget_s` seconds from `elapsed_s` (None: no budget)."""
    return budget_s is not None and elapsed_s + last_pass_s > budget_s


def state_axes(ts: Any) -> Any:
    """vmap axes of a TrainState over programs: 0 everywhere except the agent's update counter.

    Every program takes the same number of updates, so `agent.step` is one shared scalar.
    Keeping it unbatched keeps TD3's delayed actor update a real `lax.cond` under vmap
    (a batched predicate would turn it into a select that computes both branches).
    """
    axes = jax.tree.map(lambda _: 0, ts)
    return axes.replace(agent=axes.agent.replace(step=None))


def _read_run_config(run_dir: str) -> dict:
    path = os.path.join(run_dir, "config.json")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"--resume {run_dir}: not a run folder (no config.json)")
    with open(path) as f:
        saved = json.load(f)
    if "args" not in saved:
        raise ValueError(f"--resume {run_dir}: config.json was written by an older jaxrl_cc (no 'args')")
    if not os.path.isdir(os.path.join(run_dir, "checkpoint")) and not os.path.isdir(os.path.join(run_dir, "checkpoint.old")):
        raise FileNotFoundError(f"--resume {run_dir}: the run has no checkpoint/ (trained with --no-checkpoint?)")
    return saved


def _check_same_run(saved: dict, resolved: dict) -> None:
    for key in ("algo", "env", "labels", "algo_config"):
        if json.loads(json.dumps(saved[key], default=str)) != json.loads(json.dumps(resolved[key], default=str)):
            raise ValueError(f"--resume: {key} differs from the saved run ({saved[key]!r} vs {resolved[key]!r})")
    a = {k: v for k, v in saved["train_config"].items() if k != "total_env_steps"}
    b = {k: v for k, v in resolved["train_config"].items() if k != "total_env_steps"}
    if a != b:
        raise ValueError(f"--resume: only total_env_steps may change; train_config differs: {a} vs {b}")


def _read_csv(path: str) -> list[dict]:
    if not os.path.isfile(path):
        return []
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for row in rows:
        for k, v in row.items():
            if k not in ("program", "sweep_value"):
                row[k] = float(v)
    return rows


def _config_dict(config: Any) -> dict:
    return {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}


def _tensorboard(run_dir: str):
    try:
        from tensorboardX import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(os.path.join(run_dir, "tb"))


def _write_csv(path: str, rows: list[dict]) -> None:
    if not rows:
        return
    keys = list(rows[0].keys())
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def _plot(path: str, curve: list, labels: list[str], algo: str, env_name: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([c[0] for c in curve])
    rets = np.stack([c[1] for c in curve])  # [evals, programs]
    fig, ax = plt.subplots(figsize=(6, 4))
    for j, label in enumerate(labels):
        ax.plot(steps, rets[:, j], alpha=0.35, lw=1, label=label if len(labels) <= 8 else None)
    mean = rets.mean(axis=1)
    ax.plot(steps, mean, color="k", lw=2, label="mean")
    if rets.shape[1] > 1:
        half = 1.96 * rets.std(axis=1, ddof=1) / math.sqrt(rets.shape[1])
        ax.fill_between(steps, mean - half, mean + half, color="k", alpha=0.15, label="95% CI of mean")
    ax.set_xlabel("environment steps per seed")
    ax.set_ylabel("deterministic eval return")
    ax.set_title(f"{algo} on {env_name}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
