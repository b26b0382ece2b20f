"""The run folder, the one module that knows its format.

    RUN_DIR/config.json          the spec (`args`) and what it resolved to: algo, preset, env, env_options,
                                 labels (one per program), sweep, randomization (the ranges the training
                                 envs draw from, jaxrl_cc.envs.randomize), algo_config, train_config, schedule,
                                 device, packages, placement
    RUN_DIR/metrics.csv          one row per program and evaluation period (phase "train": env_steps, wall_s,
                                 train_s, losses, eval_return, eval_return_std, eval_length, eval_env_steps,
                                 eval_valid, ...), rewritten after each one; with in-loop evaluation, one more
                                 row per program (phase "final") for the separate evaluation of the last
                                 parameters
    RUN_DIR/summary.json         the final returns, the curve, throughput, traces, what stopped the run
    RUN_DIR/learning_curve.png   eval return against env steps, per program and mean with a 95% CI
    RUN_DIR/checkpoint/STEP/     the whole training state after STEP evaluation periods (orbax, by leaf
                                 name) and its meta; the newest --keep-checkpoints steps (jaxrl_cc.runs.checkpoint)
    RUN_DIR/policy.msgpack       every program's actor parameters alone (`policy_io.export_policy`)
    RUN_DIR/policy.onnx, .npz    one program's deterministic policy for use without JAX, each with its
                                 PATH.json (`jaxrl_cc.runs.export`)
    RUN_DIR/tb/                  TensorBoard events (when tensorboardX is installed)
    RUN_DIR/videos/, *.npz       renders (experiments/render.py) and the study's evaluation caches

The folder belongs to one run: config.json's `run_id` names it, and the checkpoints' meta repeats it.
A new run takes only a new or empty folder, or, with `overwrite`, a folder that holds nothing but a
run's files (`jaxrl_cc.runs.ownership`). Every file here is written atomically
(`jaxrl_cc.common.atomic`), so a run killed at any moment leaves each file whole, old or new.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
from typing import Any

import numpy as np

from jaxrl_cc.common import atomic

CONFIG, METRICS, SUMMARY, CURVE = "config.json", "metrics.csv", "summary.json", "learning_curve.png"
CHECKPOINT, POLICY, TENSORBOARD = "checkpoint", "policy.msgpack", "tb"
TRAIN, FINAL = "train", "final"  # metrics.csv's phases: a period's row, the last parameters' separate evaluation
TEXT_COLUMNS = ("program", "sweep_value", "phase")
REQUIRED = ("algo", "env", "labels", "algo_config", "train_config")


def path(run_dir: str, name: str) -> str:
    return os.path.join(run_dir, name)


def config_dict(config: Any) -> dict[str, Any]:
    """A config dataclass as plain values (what config.json stores)."""
    return {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}


def from_dict(cls: type, values: dict[str, Any]) -> Any:
    """`cls(**values)` with JSON lists turned back into tuples; unknown fields named in the error."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ValueError(f"config.json has fields {unknown} that {cls.__module__}.{cls.__name__} does not know")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})


def write_config(run_dir: str, resolved: dict[str, Any]) -> None:
    try:
        os.makedirs(run_dir, exist_ok=True)
    except OSError as err:
        raise OSError(f"--run-dir {run_dir!r} cannot be written ({err.strerror or err})") from None
    atomic.write_json(path(run_dir, CONFIG), resolved)


def read_config(run_dir: str) -> dict[str, Any]:
    """`RUN_DIR/config.json` as a dict; a clear error when `run_dir` is not a run folder."""
    if not os.path.isdir(run_dir):
        raise FileNotFoundError(f"run folder {run_dir!r} does not exist")
    if not os.path.isfile(path(run_dir, CONFIG)):
        raise FileNotFoundError(f"{run_dir!r} is not a run folder: no config.json (written by experiments/run.py)")
    try:
        with open(path(run_dir, CONFIG)) as f:
            cfg = json.load(f)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path(run_dir, CONFIG)} is not valid JSON: {err}") from None
    missing = [k for k in REQUIRED if k not in cfg]
    if missing:
        raise ValueError(f"{path(run_dir, CONFIG)} lacks {', '.join(missing)}: not written by jaxrl_cc.runs.runner")
    return cfg


def read_resume_config(run_dir: str) -> dict[str, Any]:
    """config.json of a run to resume; it must hold the spec (`args`). A run without a checkpoint yet
    (stopped while compiling, or before its first save) starts again from the beginning."""
    cfg = read_config(run_dir)
    if "args" not in cfg:
        raise ValueError(f"--resume {run_dir}: config.json was written by an older jaxrl_cc (no 'args')")
    return cfg


def has_checkpoint(run_dir: str) -> bool:
    """RUN_DIR/checkpoint holds a complete checkpoint (`jaxrl_cc.runs.checkpoint.exists`)."""
    from jaxrl_cc.runs import checkpoint

    return checkpoint.exists(path(run_dir, CHECKPOINT))


def saved_env_options(cfg: dict[str, Any]) -> dict[str, Any]:
    """config.json's `env_options`; a walker2d run saved before they were recorded ran the physics at
    the backend's default precision (`physics_precision="default"`), and is rebuilt so."""
    if "env_options" in cfg:
        return _impl_named(cfg.get("env", "walker2d"), dict(cfg["env_options"]))
    return {"physics_precision": "default"} if cfg.get("env", "walker2d") == "walker2d" else {}


def _impl_named(env: str, options: dict[str, Any]) -> dict[str, Any]:
    """`options` with `impl="jax"` where it is absent (a run records it only where it is not "jax", or the
    task's default is another) and the task's default is another (Ant's, "warp"): the run's implementation."""
    from jaxrl_cc.envs import base

    if "impl" not in options and env in base.env_names() and base.default_impl(env) != "jax":
        return {**options, "impl": "jax"}
    return options


def check_same_run(saved: dict[str, Any], resolved: dict[str, Any]) -> None:
    """A resumed run must be the saved one: same algo, env and options, programs and configs (the
    total number of env steps may grow)."""
    saved = {**saved, "env_options": saved_env_options(saved)}
    for key in ("algo", "env", "env_options", "labels", "algo_config", "randomization"):
        was, now = saved.get(key), resolved.get(key)  # a run saved before randomization existed had none
        if json.loads(json.dumps(was, default=str)) != json.loads(json.dumps(now, default=str)):
            raise ValueError(f"--resume: {key} differs from the saved run ({was!r} vs {now!r})")
    a = {k: v for k, v in saved["train_config"].items() if k != "total_env_steps"}
    b = {k: v for k, v in resolved["train_config"].items() if k != "total_env_steps"}
    if a != b:
        raise ValueError(f"--resume: only total_env_steps may change; train_config differs: {a} vs {b}")


def write_metrics(run_dir: str, rows: list[dict[str, Any]]) -> None:
    """metrics.csv, written whole (a run cut off keeps its curve so far); a column that only some rows
    have (the training metrics, absent from the final evaluation's rows) is empty in the others."""
    if not rows:
        return
    columns = list(dict.fromkeys(k for row in rows for k in row))
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=columns)
    w.writeheader()
    w.writerows(rows)
    atomic.write_text(path(run_dir, METRICS), buf.getvalue(), point="metrics")


def read_metrics(run_dir: str) -> list[dict[str, Any]]:
    """metrics.csv's rows, numbers as floats (an empty cell as NaN; `program`, `sweep_value` and
    `phase` kept as text); [] if absent."""
    if not os.path.isfile(path(run_dir, METRICS)):
        return []
    with open(path(run_dir, METRICS), newline="") as f:
        rows = list(csv.DictReader(f))
    for i, row in enumerate(rows):
        for k, v in row.items():
            if k not in TEXT_COLUMNS:
                try:
                    row[k] = float(v) if v != "" else math.nan
                except (TypeError, ValueError):  # a row cut short (None), a column shifted, or no header
                    raise ValueError(f"{path(run_dir, METRICS)} line {i + 2}: {k}={v!r} is not a number: the file "
                                     f"was cut off while being written; rebuild it with: python experiments/run.py "
                                     f"--resume {run_dir}") from None
    return rows


def rows_until(run_dir: str, meta: dict[str, Any], count: int) -> list[dict[str, Any]]:
    """The first `count` training rows of a run resumed from a checkpoint whose meta is `meta`: the copy
    the checkpoint keeps (`rows`), else metrics.csv's (a checkpoint written before it kept them)."""
    if "rows" in meta:
        rows = [dict(r) for r in meta["rows"]]
    else:
        rows = [r for r in read_metrics(run_dir) if r.get("phase", TRAIN) == TRAIN]
    if len(rows) < count:
        raise ValueError(f"{path(run_dir, METRICS)} has {len(rows)} training rows, but the checkpoint's "
                         f"{meta.get('chunks_done')} evaluation periods need {count}: it was cut, and the checkpoint "
                         "keeps no copy; allowed: the file as the run wrote it")
    return rows[:count]


def curve_point(row: dict[str, Any]) -> int | None:
    """The env steps of the parameters a metrics row's evaluation scored (`eval_env_steps`; `env_steps`
    in rows written before it existed), or None while it has no result (an in-loop evaluation still
    running: `eval_valid` 0)."""
    if float(row.get("eval_valid", 1.0)) <= 0 or not np.isfinite(float(row["eval_return"])):
        return None
    return int(row.get("eval_env_steps", row["env_steps"]))


def write_summary(run_dir: str, summary: dict[str, Any]) -> None:
    atomic.write_json(path(run_dir, SUMMARY), summary, point="summary")


def plot_curve(run_dir: str, curve: list[tuple[int, np.ndarray]], labels: list[str], title: str) -> None:
    """learning_curve.png: eval return [programs] at each evaluation's env steps, with the mean and its 95% CI."""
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
    ax.set_title(title)
    ax.legend(fontsize=7)
    fig.tight_layout()
    atomic.save_figure(fig, path(run_dir, CURVE), dpi=120)
    plt.close(fig)


def read_summary(run_dir: str) -> dict[str, Any]:
    """The summary.json of a finished run (train_s, env_steps_per_program, final_eval_return, ...); a
    ValueError naming the file when it is not valid JSON."""
    return read_json(path(run_dir, SUMMARY), f"the run was cut off while writing it; rebuild it with: "
                                              f"python experiments/run.py --resume {run_dir}")


def read_json(file: str, why: str = "it was cut off while being written") -> Any:
    """The JSON in `file`; one line (ValueError) naming the file and `why` when it is not valid JSON."""
    try:
        with open(file) as f:
            return json.load(f)
    except json.JSONDecodeError as err:
        raise ValueError(f"{file} is not valid JSON ({err}): {why}") from None


def read_curves(run_dir: str) -> dict[str, Any]:
    """Learning curves of a run from metrics.csv: env_steps [K], train_s [K], wall_s [K], eval_return [K, S].

    A point is an evaluation's result at the env steps of the parameters it scored (`curve_point`),
    with the clocks of the row that reported it; only points that every program (label of
    config.json) reached are kept.
    """
    labels = read_config(run_dir)["labels"]
    if not os.path.isfile(path(run_dir, METRICS)):
        raise FileNotFoundError(f"{path(run_dir, METRICS)} does not exist")
    by_step: dict[int, dict[str, dict]] = {}
    for row in read_metrics(run_dir):
        if (steps := curve_point(row)) is not None:
            by_step.setdefault(steps, {})[row["program"]] = row
    complete = [s for s in sorted(by_step) if all(lab in by_step[s] for lab in labels)]
    return {
        "env_steps": complete,
        "train_s": [by_step[s][labels[0]]["train_s"] for s in complete],
        "wall_s": [by_step[s][labels[0]]["wall_s"] for s in complete],
        "eval_return": [[by_step[s][lab]["eval_return"] for lab in labels] for s in complete],
    }


def finished(run_dir: str) -> bool:
    """summary.json, metrics.csv, and the policy: the checkpoint, or policy.msgpack of a slimmed run."""
    return (all(os.path.exists(path(run_dir, p)) for p in (SUMMARY, METRICS))
            and any(os.path.exists(path(run_dir, p)) for p in (CHECKPOINT, POLICY)))


def summary_intact(run_dir: str) -> bool:
    """RUN_DIR/summary.json exists and is whole JSON (a finished run's; a cut one is rebuilt by --resume)."""
    try:
        with open(path(run_dir, SUMMARY)) as f:
            json.load(f)
    except (OSError, ValueError):
        return False
    return True


def resumable(run_dir: str) -> bool:
    """An interrupted run: a readable config.json with its spec, but no whole summary.json (its checkpoint,
    if any, is where `--resume` continues; without one it starts again from the beginning)."""
    if summary_intact(run_dir):
        return False
    try:
        return "args" in read_config(run_dir)
    except (OSError, ValueError):
        return False
