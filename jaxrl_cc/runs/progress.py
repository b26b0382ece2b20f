"""The training loop of a compiled plan: evaluation periods, their metrics rows, the stop rules.

`loop` runs periods until the schedule ends, a stop rule fires or a signal arrived
(`jaxrl_cc.runs.interrupts`); each period is one chunk program (`_pass`), its rows and curve point
(`_record`), and what the outputs see (`outputs.Evaluation`). `Progress` is where a run stands;
`_restore` rebuilds it from a checkpoint.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl_cc.common import fault
from jaxrl_cc.runs import compile_cache, distributed, folder as runs, interrupts, outputs
from jaxrl_cc.runs import checkpoint as ckpt
from jaxrl_cc.runs.spec import RunSpec
from jaxrl_cc.runs.plan import Plan
from jaxrl_cc.runs.programs import Programs
from jaxrl_cc.training.loops import check_finite


@dataclass
class Progress:
    """Where a run stands: evaluation periods done, metrics rows, the curve, the training clocks."""

    start: int = 0  # periods done by earlier processes (resume)
    rows: list = dataclasses.field(default_factory=list)
    curve: list = dataclasses.field(default_factory=list)  # [(env_steps of the parameters, eval_return [programs])]
    curve_wall_s: list = dataclasses.field(default_factory=list)  # the training clock when each point was known
    train_s: float = 0.0
    wall0: float = 0.0  # training clock carried over from earlier processes (resume)
    passes: int = 0  # periods done, this process's included


def _restore(plan: Plan, ts: Any, programs: Programs) -> tuple[Any, jax.Array, Progress]:
    """The state, evaluation key and progress of the checkpoint of the run resumed."""
    ckpt_dir = runs.path(plan.run_dir, runs.CHECKPOINT)
    meta = ckpt.load_meta(ckpt_dir)  # the newest complete step
    ts, eval_key = ckpt.restore_train_state(ckpt_dir, ts, meta.get("step"))  # `ts`: the initial state, the target
    ts, eval_key = plan.placement.put(jax.tree.map(jnp.asarray, ts), programs.state_sharding), jnp.asarray(eval_key)
    n, start = plan.num_programs, meta["chunks_done"]
    rows = runs.rows_until(plan.run_dir, meta, start * n)
    if distributed.is_primary():  # metrics.csv as the checkpoint left it (a cut or damaged one is rebuilt)
        runs.write_metrics(plan.run_dir, rows)
    prog = Progress(start, rows, train_s=meta["train_s"], wall0=meta["wall_s"], passes=start)
    for c in range(start):
        _add_curve_point(prog, rows[c * n:(c + 1) * n])
    return ts, eval_key, prog


def _add_curve_point(prog: Progress, rows: list[dict[str, Any]]) -> None:
    """The curve's point of one period's rows (one per program), once its evaluation has a result: at
    the env steps of the parameters it scored, with the training clock of the period that reported it."""
    if (steps := runs.curve_point(rows[0])) is not None:
        prog.curve.append((steps, np.array([r["eval_return"] for r in rows])))
        prog.curve_wall_s.append(rows[0]["wall_s"])


def _eval_stats(result: Any, env_steps: int) -> dict[str, np.ndarray]:
    """A separate evaluation's statistics per program, as the in-loop evaluation reports them."""
    n = result.returns.shape[0]
    return {"eval_return": result.returns.mean(axis=-1), "eval_return_std": result.returns.std(axis=-1),
            "eval_length": result.lengths.mean(axis=-1), "eval_env_steps": np.full(n, env_steps),
            "eval_valid": np.ones(n, np.float32)}


def _eval_keys(plan: Plan, eval_key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The next evaluation key and this period's per-program keys [programs, 2], placed."""
    eval_key, k = jax.random.split(eval_key)
    return eval_key, plan.placement.put(jax.random.split(k, plan.num_programs), plan.placement.batch)


def _pass(plan: Plan, programs: Programs, ts: Any, eval_key: jax.Array, configs: Any, prog: Progress
          ) -> tuple[Any, jax.Array, dict[str, np.ndarray], int, float]:
    """One evaluation period: the training chunk (with its in-loop evaluation rows, `tc.eval_in_loop`),
    else the chunk then the separate evaluation; metrics checked for NaN/inf."""
    eval_key, keys = _eval_keys(plan, eval_key)
    t1 = time.perf_counter()
    ts, metrics = programs.chunk(ts, configs, keys)
    fault.point("chunk")  # the chunk runs on the device meanwhile
    metrics = distributed.fetch(metrics)
    dt = time.perf_counter() - t1
    prog.train_s += dt
    env_steps = int(np.asarray(distributed.fetch(ts.env_steps))[0])
    if plan.tc.eval_in_loop:
        metrics["eval_env_steps"] = metrics.pop("eval_params_env_steps")
    else:
        metrics.update(_eval_stats(distributed.fetch(programs.evaluate(ts, keys, configs)), env_steps))
    check_finite(metrics, env_steps, plan.labels, plan.steps_per_iter, plan.tc.iters_per_eval)
    return ts, eval_key, metrics, env_steps, dt


def _rows(plan: Plan, prog: Progress, metrics: dict[str, np.ndarray], env_steps: int, wall_s: float,
          phase: str) -> list[dict[str, Any]]:
    spec = plan.spec
    return [{"program": label, "seed": spec.seed + j % spec.num_seeds, "phase": phase,
             "sweep_value": plan.sweep_values[j // spec.num_seeds], "env_steps": env_steps,
             "wall_s": wall_s, "train_s": round(prog.train_s, 3),
             **{k: float(np.asarray(v)[j]) for k, v in metrics.items()}} for j, label in enumerate(plan.labels)]


def _record(plan: Plan, prog: Progress, metrics: dict[str, np.ndarray], env_steps: int, wall_s: float,
            phase: str = runs.TRAIN) -> None:
    """Append this period's rows (one per program) and, once its evaluation has a result, its point of
    the curve (at the env steps of the parameters it scored)."""
    rows = _rows(plan, prog, metrics, env_steps, wall_s, phase)
    prog.rows.extend(rows)
    _add_curve_point(prog, rows)


def final_evaluation(plan: Plan, programs: Programs, ts: Any, eval_key: jax.Array, prog: Progress,
                     wall_s: float) -> float:
    """With in-loop evaluation, the run's last parameters scored by one separate evaluation: the rows of
    phase `final` and the curve's last point. Its key is folded from `eval_key`, which it leaves as it
    is, so that a run resumed from the last checkpoint evaluates as the same run trained straight on.
    Returns the seconds it took."""
    t0 = time.perf_counter()
    keys = plan.placement.put(jax.random.split(jax.random.fold_in(eval_key, 1), plan.num_programs),
                              plan.placement.batch)
    env_steps = int(np.asarray(distributed.fetch(ts.env_steps))[0])
    metrics = _eval_stats(distributed.fetch(programs.evaluate(ts, keys, plan.configs)), env_steps)
    check_finite(metrics, env_steps, plan.labels)
    _record(plan, prog, metrics, env_steps, wall_s, runs.FINAL)
    if distributed.is_primary():
        runs.write_metrics(plan.run_dir, prog.rows)
    return time.perf_counter() - t0


def stop_rules(spec: RunSpec) -> list[outputs.StopRule]:
    """The spec's stop rules, in the order they are checked: return, training clock, time budget."""
    rules = []
    if spec.stop_at_return is not None:
        rules.append(outputs.stop_at_return(spec.stop_at_return))
    if spec.stop_at_wall_s is not None:
        rules.append(outputs.stop_at_wall(spec.stop_at_wall_s))
    if spec.time_budget_s is not None:
        rules.append(outputs.time_budget(spec.time_budget_s))
    return rules


INTERRUPTED = "interrupted"  # summary's stopped_by were it written: a signal (jaxrl_cc.runs.interrupts) ended the loop


def _evaluation(plan: Plan, prog: Progress, i: int, ts: Any, eval_key: jax.Array, metrics: dict[str, np.ndarray],
                env_steps: int, dt: float, t_start: float, t1: float, console: Any) -> outputs.Evaluation:
    """Pass `i`'s rows recorded, and the `Evaluation` its outputs and stop rules see."""
    wall_s = round(time.perf_counter() - t_start, 3)  # the run's training clock at this evaluation
    _record(plan, prog, metrics, env_steps, wall_s)
    prog.passes = i + 1
    if np.sum(metrics.get("nonfinite_env_steps", 0)) > 0:
        console.print(f"[yellow]{int(np.sum(metrics['nonfinite_env_steps']))} env step(s) hit a non-finite physics "
                      f"state before env step {env_steps}: those episodes ended (terminated, zero reward; "
                      "metrics.csv: nonfinite_env_steps)[/yellow]")
    now = time.perf_counter()
    return outputs.Evaluation(i, env_steps, prog.rows, float(np.mean(metrics["eval_return"])), wall_s,
                              session_s=now - t_start - prog.wall0, pass_s=now - t1,
                              env_steps_per_s=plan.schedule["eval_period_env_steps"] * plan.num_programs / dt,
                              state=(ts, eval_key, prog.train_s, now - t_start),
                              eval_env_steps=int(np.asarray(metrics["eval_env_steps"])[0]))


def loop(plan: Plan, programs: Programs, ts: Any, eval_key: jax.Array, prog: Progress, outs: list,
         rules: list[outputs.StopRule], console: Any, t_start: float, watch: interrupts.Watch | None = None
         ) -> tuple[Any, jax.Array, str, list[int]]:
    """Evaluation periods until the schedule ends, a stop rule fires or `watch` has seen a signal
    (`INTERRUPTED`): `(ts, eval_key, stopped_by, compiles)`.

    `t_start` is the `perf_counter` time at which the run's training clock reads 0 (earlier
    processes' training counted in). `compiles` counts XLA compilations during each pass (the first
    may compile host-side ops; any later one means something retraced). A stop rule sees each
    period's evaluation (NaN while an in-loop evaluation has no result yet)."""
    stopped_by, compiles = "total_env_steps", []
    with compile_cache.CompileCount() as counter:
        for i in range(prog.start, plan.tc.num_evals):
            compiles0, t1 = counter.count, time.perf_counter()
            ts, eval_key, metrics, env_steps, dt = _pass(plan, programs, ts, eval_key, plan.configs, prog)
            ev = _evaluation(plan, prog, i, ts, eval_key, metrics, env_steps, dt, t_start, t1, console)
            for out in outs:
                out.on_eval(ev)
            compiles.append(counter.count - compiles0)
            messages = [rule.check(ev) for rule in rules]
            # process 0's choice in every process: the clock rules read each process's own clock
            fired = distributed.from_primary(next((j for j, msg in enumerate(messages) if msg is not None), -1))
            if fired >= 0:
                stopped_by = rules[fired].reason
                console.print(messages[fired])
                break
            if watch is not None and (signum := distributed.from_primary(watch.signum)):
                watch.signum, stopped_by = signum, INTERRUPTED  # process 0's signal, in every process
                break
    return ts, eval_key, stopped_by, compiles
