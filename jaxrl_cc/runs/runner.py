"""The run pipeline: `RunSpec` -> `Plan` (resolved and validated) -> `Programs` (compiled) -> the loop.

    summary = train(RunSpec(algo="sac", num_seeds=5))     # or run(algo="sac", num_seeds=5)

`jaxrl_cc.runs.plan.resolve(spec)` turns the spec into configs, the env, the programs (seeds x sweep
values) and their placement, before anything compiles; `train` writes config.json, compiles the
vmapped programs (`jaxrl_cc.runs.programs`) and drives them (`jaxrl_cc.runs.progress.loop`) with the outputs
and stop rules of `jaxrl_cc.runs.outputs`. The device does all the work inside `run_chunk` (one `lax.scan`
of env steps and updates per evaluation period); the host only logs between chunks.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from jaxrl_cc.common import _gc
from jaxrl_cc.runs import compile_cache, distributed, folder as runs, interrupts, outputs, ownership, sharding
from jaxrl_cc.runs import checkpoint as ckpt
from jaxrl_cc.runs.spec import RunSpec
from jaxrl_cc.runs.plan import Plan, resolve
from jaxrl_cc.runs.programs import Programs, compile_programs, finish_compiling
from jaxrl_cc.runs.progress import INTERRUPTED, Progress, _restore, final_evaluation, loop, stop_rules


def _summary(plan: Plan, programs: Programs, prog: Progress, ts: Any, compile_s: float, wall_s: float,
             stopped_by: str, compiles: list[int]) -> dict[str, Any]:
    spec, tc, n = plan.spec, plan.tc, plan.num_programs
    final = prog.curve[-1][1]
    iters = prog.passes * tc.iters_per_eval
    updates_per_iter = plan.config.num_epochs * plan.config.num_minibatches if plan.on_policy else tc.updates_per_step
    return {
        "algo": spec.algo, "preset": spec.preset, "env": plan.env_name, "device": plan.resolved["device"],
        "programs": plan.labels,
        "final_eval_return": [float(x) for x in final], "final_eval_return_mean": float(np.mean(final)),
        "env_steps_per_program": int(prog.curve[-1][0]), "compile_and_warmup_s": round(compile_s, 2),
        "train_s": round(prog.train_s, 2), "wall_s_after_compile": round(wall_s, 2),
        "eval_in_loop": tc.eval_in_loop, "evaluation_periods": prog.passes,
        "curve_env_steps": [int(c[0]) for c in prog.curve],
        "curve_eval_return": [[float(x) for x in c[1]] for c in prog.curve],
        "curve_wall_s": list(prog.curve_wall_s),
        "env_steps_per_s_total": iters * plan.steps_per_iter * n / prog.train_s,
        "updates_per_s_per_program": iters * updates_per_iter / prog.train_s,
        "run_dir": plan.run_dir,
        "num_devices": plan.placement.num_devices, "sharded_axis": plan.placement.axis,
        "num_processes": jax.process_count(),
        "state_devices": sharding.devices_of(ts),
        "traces": dict(programs.traces),
        "compiles_per_loop_pass": compiles,
        "stopped_by": stopped_by, "stop_at_return": spec.stop_at_return,
        "stop_at_wall_s": spec.stop_at_wall_s, "time_budget_s": spec.time_budget_s,
    }


def _start(plan: Plan, console: Any) -> tuple[Programs, Any, jax.Array, Progress, float]:
    """Compiled programs, the initial (or restored) state, its evaluation key and progress, and the
    seconds spent compiling and warming up."""
    t0 = time.perf_counter()
    programs, ts, pending = compile_programs(plan)
    if plan.restores:
        ts, eval_key, prog = _restore(plan, ts, programs)
        console.print(f"resumed {plan.run_dir} after {prog.start} evaluation(s), "
                      f"{int(prog.rows[-1]['env_steps']) if prog.rows else 0} env steps")
    else:
        if plan.saved is not None:
            console.print(f"{plan.run_dir} has no checkpoint yet: training it from the beginning")
        ts = programs.warmup(ts, plan.configs)
        eval_key, prog = jax.random.PRNGKey(10_000 + plan.spec.seed), Progress()
    finish_compiling(programs, pending)
    jax.block_until_ready(ts)
    return programs, ts, eval_key, prog, time.perf_counter() - t0


def _announce(plan: Plan, console: Any) -> None:
    if jax.default_backend() == "cpu":
        console.print("[yellow]No GPU found: running on the CPU. MJX is slow here; the ETA below is measured, "
                      "not guessed (use --preset tiny for a smoke run).[/yellow]")
    placed = f" | {plan.placement.describe()}" if plan.placement.mesh is not None else ""
    rz = plan.resolved.get("randomization")
    placed += f" | randomized: {rz['preset'] or ', '.join(rz['ranges'])}" if rz else ""
    labels = plan.labels if len(plan.labels) <= 8 else [*plan.labels[:3], "...", plan.labels[-1]]
    console.print(f"{plan.spec.algo} | preset={plan.spec.preset} | env={plan.env_name} | {plan.num_programs} program(s): "
                  f"{', '.join(labels)} | device: {plan.resolved['device']}{placed}")
    if plan.schedule["rounded"]:
        console.print(f"schedule: {plan.schedule['text']}")


def _cache_note(cache: compile_cache.CacheStats) -> str:
    if cache.dir is None:
        return " (no compilation cache)"
    return f" ({cache.hits} of {cache.hits + cache.misses} programs from the compilation cache in {cache.dir})"


def train(spec: RunSpec, algo_config: Any = None, on_compiled: Callable[[], None] | None = None,
          explicit: frozenset[str] = frozenset()) -> dict:
    """Train the programs of `spec`; returns the summary also written to summary.json.

    `algo_config` replaces the preset's algorithm config. `on_compiled()`, if given, is called once
    after compiling and warming up, before the training clock (and `time_budget_s`) starts: e.g. to
    wait for its turn, so that processes sharing one device train one at a time
    (`experiments/ablation_td3.py`). `explicit` names the fields a command line set (`RunSpec.given`):
    with `--resume` each must agree with the run. SIGINT, SIGTERM and SIGUSR1 end the run after the
    current chunk, with a checkpoint (`jaxrl_cc.runs.interrupts.RunInterrupted`). See `RunSpec` for the
    fields, `jaxrl_cc.runs.folder` for what is written.
    """
    from rich.console import Console

    distributed.initialize(spec.coordinator, spec.num_processes, spec.process_id)  # several processes: join them
    plan = resolve(spec, algo_config, explicit)
    spec, console = plan.spec, Console(quiet=plan.spec.quiet or not distributed.is_primary())  # one prints
    _announce(plan, console)
    if distributed.is_primary():
        if plan.saved is None and spec.overwrite and os.path.isdir(plan.run_dir):
            ownership.clear(plan.run_dir)  # resolve checked that it holds a run's files only
        ownership.remove_temps(plan.run_dir)  # what a killed process was writing
        runs.write_config(plan.run_dir, plan.resolved)
    cache = compile_cache.CacheStats(compile_cache.enable(spec.compile_cache)).listen()
    watch = interrupts.Watch(lambda msg: console.print(f"[yellow]{msg}[/yellow]"))
    try:
        with watch, _gc.fewer_collections():  # tracing allocates millions of short-lived objects (_gc)
            programs, ts, eval_key, prog, compile_s = _start(plan, console)
    finally:
        cache.stop()
    _gc.trim_heap()  # what compiling freed goes back to the system now, not at some moment of training
    if watch.signum:  # while compiling: nothing trained, nothing to save
        raise interrupts.RunInterrupted(watch.signum, plan.run_dir, 0, saved=False)
    console.print(f"compiled and warmed up in {compile_s:.1f} s{_cache_note(cache)}")
    if on_compiled is not None:
        on_compiled()
    checkpoints = (ckpt.Checkpoints(runs.path(plan.run_dir, runs.CHECKPOINT), keep=spec.keep_checkpoints,
                                    async_save=spec.async_checkpoint) if spec.checkpoint else None)
    try:
        with watch:
            return _train(plan, programs, ts, eval_key, prog, console, checkpoints, compile_s, cache, watch)
    finally:
        if checkpoints is not None:
            checkpoints.close()  # an async save still running completes first


def _train(plan: Plan, programs: Programs, ts: Any, eval_key: jax.Array, prog: Progress, console: Any,
           checkpoints: ckpt.Checkpoints | None, compile_s: float, cache: compile_cache.CacheStats,
           watch: interrupts.Watch | None = None) -> dict:
    """The loop, the final evaluation (in-loop runs), the last checkpoint and summary.json; after a
    signal (`watch`), the checkpoint alone, then `RunInterrupted`."""
    spec = plan.spec

    def save(state: tuple, chunks_done: int) -> None:  # metrics.csv is already current (written after each pass)
        ts, eval_key, train_s, wall_s = state
        checkpoints.save(chunks_done, {"ts": ts, "eval_key": eval_key},
                         meta={"config": plan.resolved, "run_id": plan.resolved["run_id"], "chunks_done": chunks_done,
                               "train_s": train_s, "wall_s": wall_s,
                               "rows": [r for r in prog.rows if r["phase"] == runs.TRAIN]})

    outs = _outputs(plan, prog, console, save)
    t_start = time.perf_counter() - prog.wall0
    t_start_unix = time.time() - prog.wall0  # the training clock's zero on the wall (process-start timings)
    try:
        ts, eval_key, stopped_by, compiles = loop(plan, programs, ts, eval_key, prog, outs, stop_rules(spec), console,
                                                  t_start, watch)
    finally:
        for out in outs:
            out.close()
    wall_s = time.perf_counter() - t_start
    periodic = next((o for o in outs if isinstance(o, outputs.PeriodicCheckpoint)), None)
    if stopped_by == INTERRUPTED:
        saved = periodic is not None and prog.passes > periodic.last_saved
        if saved:
            save((ts, eval_key, prog.train_s, wall_s), prog.passes)
        env_steps = int(np.asarray(distributed.fetch(ts.env_steps))[0])
        raise interrupts.RunInterrupted(watch.signum, plan.run_dir, env_steps, saved or periodic is not None)
    final_s = final_evaluation(plan, programs, ts, eval_key, prog, round(wall_s, 3)) if plan.tc.eval_in_loop else 0.0
    if distributed.is_primary():
        runs.plot_curve(plan.run_dir, prog.curve, plan.labels, f"{spec.algo} on {plan.env_name}")
    summary = _summary(plan, programs, prog, ts, compile_s, wall_s, stopped_by, compiles)
    summary["compile_cache"] = cache.record()
    summary["train_clock_start_unix"] = round(t_start_unix, 3)
    summary["final_evaluation_s"] = round(final_s, 3)  # the in-loop run's separate evaluation of its last parameters
    if any(compiles[1:]):
        console.print(f"[yellow]warning: XLA compiled during later training chunks {compiles}: "
                      "something in the loop retraces[/yellow]")
    if periodic is not None and prog.passes > periodic.last_saved:
        save((ts, eval_key, prog.train_s, wall_s), prog.passes)
    if distributed.is_primary():
        runs.write_summary(plan.run_dir, summary)
    final = prog.curve[-1][1]
    console.print(f"final eval return {summary['final_eval_return_mean']:.1f} (per program: "
                  f"{', '.join(f'{x:.0f}' for x in final)}) after {summary['env_steps_per_program']} steps; "
                  f"{summary['env_steps_per_s_total']:,.0f} env steps/s; outputs in {plan.run_dir}")
    return summary


def _outputs(plan: Plan, prog: Progress, console: Any, save: Callable) -> list:
    """metrics.csv, TensorBoard (if installed), the progress bar (those on process 0 only), periodic
    checkpoints (if on; every process writes its own shards)."""
    spec = plan.spec
    done = int(prog.rows[-1]["env_steps"]) if prog.rows else plan.schedule["warmup_env_steps"]
    outs: list = []
    if distributed.is_primary():
        outs.append(outputs.MetricsCsv(plan.run_dir))
        if outputs.TensorBoard.available():
            outs.append(outputs.TensorBoard(plan.run_dir, plan.num_programs))
        outs.append(outputs.Progress(console, spec.algo, plan.schedule["total_env_steps"], done, disable=spec.quiet))
    if spec.checkpoint:
        outs.append(outputs.PeriodicCheckpoint(save, spec.checkpoint_every, plan.tc.num_evals, prog.start))
    return outs


def run(algo_config: Any = None, on_compiled: Callable[[], None] | None = None, **fields: Any) -> dict:
    """`train(RunSpec(**fields), algo_config, on_compiled)`: the keyword form (lists become tuples)."""
    fields = {k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()}
    if fields.get("set") is None:
        fields.pop("set", None)
    return train(RunSpec(**fields), algo_config=algo_config, on_compiled=on_compiled)
