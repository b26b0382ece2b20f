"""What the training loop does after each evaluation: outputs (files, progress) and stop rules.

An output has `on_eval(ev)` and `close()`; a stop rule is a `StopRule(reason, check)` whose
`check(ev)` gives a message or None, the first message ends the run. `ev` is the `Evaluation` just made. The runner composes them
(`jaxrl_cc.runs.runner.train`); a caller can add its own.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

from jaxrl_cc.runs import folder as runs

EVAL_STATS = ("eval_return", "eval_return_std", "eval_length")


@dataclass
class Evaluation:
    """One pass of the loop: index `i` (0-based, counting earlier processes' passes), its rows."""

    i: int
    env_steps: int
    rows: list[dict[str, Any]]  # every row so far, one per program and evaluation
    mean_return: float  # over all programs
    wall_s: float  # the run's training clock at this evaluation (carried on by --resume)
    session_s: float  # this process's training time
    pass_s: float  # this evaluation period: chunk, evaluation, logging
    env_steps_per_s: float
    state: Any = None  # (TrainState, eval key, train_s, wall_s): what a checkpoint saves
    eval_env_steps: int | None = None  # the env steps of the parameters `mean_return` scored (NaN: none yet)


class Output(Protocol):
    def on_eval(self, ev: Evaluation) -> None: ...

    def close(self) -> None: ...


class MetricsCsv:
    """metrics.csv, rewritten after each evaluation (a run cut off keeps its curve so far)."""

    def __init__(self, run_dir: str):
        self.run_dir = run_dir

    def on_eval(self, ev: Evaluation) -> None:
        runs.write_metrics(self.run_dir, ev.rows)

    def close(self) -> None:
        pass


class TensorBoard:
    """Every finite float of each new row under `PROGRAM/NAME` at its env steps (needs tensorboardX); an
    evaluation's statistics at the env steps of the parameters they scored."""

    def __init__(self, run_dir: str, num_programs: int):
        from tensorboardX import SummaryWriter

        self.writer, self.n = SummaryWriter(runs.path(run_dir, runs.TENSORBOARD)), num_programs

    @staticmethod
    def available() -> bool:
        try:
            import tensorboardX  # noqa: F401
        except ImportError:
            return False
        return True

    def on_eval(self, ev: Evaluation) -> None:
        for row in ev.rows[-self.n:]:
            scored = runs.curve_point(row)
            for name, value in row.items():
                if isinstance(value, float) and math.isfinite(value):
                    at = scored if name in EVAL_STATS and scored is not None else ev.env_steps
                    self.writer.add_scalar(f"{row['program']}/{name}", value, at)

    def close(self) -> None:
        self.writer.close()


class Progress:
    """A rich progress bar over env steps, with throughput and the mean eval return."""

    def __init__(self, console: Any, description: str, total: int, done: int, disable: bool):
        from rich.progress import (BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn,
                                   TimeRemainingColumn)
        from rich.progress import Progress as Bar

        columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("env steps"),
                   TextColumn("{task.fields[sps]} steps/s"), TextColumn("eval {task.fields[ret]}"),
                   TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn()]
        self.bar = Bar(*columns, console=console, disable=disable)
        self.bar.start()
        self.task = self.bar.add_task(description, total=total, completed=done, sps="-", ret="-")

    def on_eval(self, ev: Evaluation) -> None:
        ret = f"{ev.mean_return:.1f}" if math.isfinite(ev.mean_return) else "-"
        self.bar.update(self.task, completed=ev.env_steps, sps=f"{ev.env_steps_per_s:,.0f}", ret=ret)

    def close(self) -> None:
        self.bar.stop()


class PeriodicCheckpoint:
    """`save(ev.state, chunks_done)` every `every` evaluations, except after the last one (the run saves
    that). `last_saved` starts at the evaluations a resumed checkpoint already holds."""

    def __init__(self, save: Callable[[Any, int], None], every: int, num_evals: int, last_saved: int = 0):
        self.save, self.every, self.num_evals, self.last_saved = save, every, num_evals, last_saved

    def on_eval(self, ev: Evaluation) -> None:
        done = ev.i + 1
        if done % self.every == 0 and done < self.num_evals:
            self.save(ev.state, done)
            self.last_saved = done

    def close(self) -> None:
        pass


# ------------------------------------------------------------------ stop rules
class StopRule(NamedTuple):
    """`check(ev)` returns the message that ends the run, or None; `reason` goes to summary.json's `stopped_by`."""

    reason: str
    check: Callable[[Evaluation], str | None]


def budget_exhausted(elapsed_s: float, last_pass_s: float, budget_s: float | None) -> bool:
    """Whether one more evaluation period, taking as long as the last (`last_pass_s`), would end
    past `budget_s` seconds from `elapsed_s` (None: no budget)."""
    return budget_s is not None and elapsed_s + last_pass_s > budget_s


def stop_at_return(target: float) -> StopRule:
    def check(ev: Evaluation) -> str | None:
        if ev.mean_return >= target:  # False while NaN (an in-loop evaluation with no result yet)
            scored = "" if ev.eval_env_steps in (None, ev.env_steps) else f" (the parameters at {ev.eval_env_steps})"
            return (f"mean eval return {ev.mean_return:.1f} >= {target:g} (stop_at_return){scored}: stopping "
                    f"after {ev.env_steps} env steps ({ev.session_s:.0f} s after compiling)")
        return None

    return StopRule("return", check)


def stop_at_wall(seconds: float) -> StopRule:
    def check(ev: Evaluation) -> str | None:
        if ev.wall_s >= seconds:
            return f"training clock {ev.wall_s:.0f} s >= {seconds:g} s (stop_at_wall_s): stopping after {ev.env_steps} env steps"
        return None

    return StopRule("wall", check)


def time_budget(seconds: float) -> StopRule:
    def check(ev: Evaluation) -> str | None:
        if budget_exhausted(ev.session_s, ev.pass_s, seconds):
            return (f"time budget of {seconds:.0f} s: stopping after {ev.env_steps} env steps "
                    f"({ev.session_s:.0f} s; one more evaluation period takes {ev.pass_s:.0f} s)")
        return None

    return StopRule("time_budget", check)
