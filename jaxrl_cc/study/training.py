"""The study's runs: training, reusing, resuming and slimming them, and collecting what the report needs.

A run folder (its format: `jaxrl_cc.runs.folder`) holds config.json, metrics.csv, summary.json once
finished, checkpoint/ (the whole training state, every few evaluations) or, once slimmed, only
policy.msgpack. `train` makes a folder a finished run: it reuses
a finished one, resumes an interrupted one from its checkpoint (the budget counting the time already
spent), and trains anything else from scratch, so a study longer than one device command is finished
by repeating the command.
"""

from __future__ import annotations

import os
import shutil
from typing import Any

import numpy as np

from jaxrl_cc.runs import checkpoint
from jaxrl_cc.runs.folder import finished, read_curves, read_summary, resumable, saved_env_options
from jaxrl_cc.study import interface


def slim(run_dir: str) -> int:
    """Export the policy of a finished run (policy.msgpack), then delete its checkpoint; returns bytes freed.

    A slimmed run keeps everything the study reads (config, metrics, summary, evaluation
    caches, the actor parameters) in a few megabytes, so a study can be carried between
    machines run by run; it can no longer be resumed or extended.
    """
    if not finished(run_dir):
        raise FileNotFoundError(f"{run_dir!r} is not a finished run: nothing to slim")
    if not os.path.exists(os.path.join(run_dir, interface.POLICY_FILE)):
        interface.export_policy(run_dir)
    freed = 0
    for name in ("checkpoint", "checkpoint.old"):
        path = os.path.join(run_dir, name)
        if os.path.isdir(path):
            freed += sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(path) for f in fs)
            shutil.rmtree(path)
    return freed


def check_trained_as(run_dir: str, sweep: str | None, buffer_size: int | None, physics_precision: str,
                     env: str | None = None, randomize: str | None = None, algo: str | None = None,
                     preset: str | None = None) -> None:
    """Raise ValueError unless the run found in RUN_DIR is of `algo` under `preset` (None: any), and was
    trained with this sweep, capacity, precision, task (`env=None`: any) and domain randomization preset
    (`randomize`, None: none).

    `buffer_size=None` accepts any capacity (the preset's); a run recorded before physics_precision
    existed is taken to match.
    """
    saved_config = interface.read_config(run_dir)
    for what, asked in (("algo", algo), ("preset", preset)):
        if asked is not None and saved_config.get(what, asked) != asked:
            raise ValueError(f"{run_dir!r} holds a run of {what} {saved_config[what]!r}, not {asked!r} as asked: pass "
                             "--retrain (it replaces that run) or another --run-root")
    saved = saved_config.get("args", {}).get("sweep")
    if (saved or None) != (sweep or None):
        raise ValueError(f"{run_dir!r} was trained with sweep={saved!r}, not {sweep!r}: pass --retrain or "
                         "another --run-root")
    kept = (saved_config.get("randomization") or {}).get("preset")
    if kept != randomize:
        raise ValueError(f"{run_dir!r} was trained with randomize={kept!r}, not {randomize!r}: pass --retrain or "
                         "another --run-root")
    kept = saved_config.get("train_config", {}).get("buffer_size")
    if buffer_size is not None and kept != buffer_size:
        raise ValueError(f"{run_dir!r} was trained with buffer_size={kept!r}, not {buffer_size!r}: pass "
                         "--retrain or another --run-root")
    if env is not None and saved_config.get("env") != env:
        raise ValueError(f"{run_dir!r} was trained on env {saved_config.get('env')!r}, not {env!r}: pass --retrain "
                         "or another --run-root")
    kept = saved_env_options(saved_config).get("physics_precision", physics_precision)
    if kept != physics_precision:
        raise ValueError(f"{run_dir!r} was trained with physics_precision={kept!r}, not {physics_precision!r}: "
                         "pass --retrain, --physics-precision " + kept + " or another --run-root")


def train(algo: str, run_dir: str, preset: str, num_seeds: int, seed: int, budget_s: float | None,
          total_env_steps: int | None, eval_every: int | None, checkpoint_every: int, retrain: bool,
          sweep: str | None = None, stop_at_return: float | None = None, buffer_size: int | None = None,
          physics_precision: str = "highest", eval_in_loop: bool = False, env: str | None = None,
          randomize: str | None = None) -> str:
    """Make RUN_DIR a finished run of `algo`: "reused", "resumed" or "trained" (see the module docstring).

    `sweep` ("FIELD=V1,V2,..." as `runner.run` takes it) trains seeds x values in one program;
    a run found in RUN_DIR must be of `algo` under `preset` and have been trained with the same sweep
    (else a ValueError), and with
    the same `buffer_size` (if given) and `physics_precision` (`check_trained_as`). `retrain`
    deletes RUN_DIR first. A resumed run gets what is left of `budget_s` (at least 1 s); a new run
    evaluates in the loop with `eval_in_loop` (a found one keeps how it was trained). `env` is the task
    (None: the preset's); a run found in RUN_DIR on another task is an error. `randomize` is the domain
    randomization preset of the training envs (None: nominal); a run found must have been trained with it.
    """
    if retrain:
        shutil.rmtree(run_dir, ignore_errors=True)
    if os.path.isfile(os.path.join(run_dir, "config.json")) and (finished(run_dir) or resumable(run_dir)):
        check_trained_as(run_dir, sweep, buffer_size, physics_precision, env, randomize, algo, preset)
    if finished(run_dir):
        return "reused"
    if resumable(run_dir):
        ckpt_dir = os.path.join(run_dir, "checkpoint")  # none yet: a run stopped while compiling starts again
        spent = checkpoint.load_meta(ckpt_dir).get("wall_s", 0.0) if checkpoint.exists(ckpt_dir) else 0.0
        left = None if budget_s is None else max(1.0, budget_s - spent)
        interface.resume_run(run_dir, time_budget_s=left, total_env_steps=total_env_steps,
                             checkpoint_every=checkpoint_every, stop_at_return=stop_at_return)
        return "resumed"
    interface.train_run(algo=algo, preset=preset, num_seeds=num_seeds, seed=seed, run_dir=run_dir,
                        time_budget_s=budget_s, eval_every=eval_every, sweep=sweep, buffer_size=buffer_size,
                        physics_precision=physics_precision, total_env_steps=total_env_steps,
                        checkpoint_every=checkpoint_every, stop_at_return=stop_at_return, eval_in_loop=eval_in_loop,
                        env=env, randomize=randomize)
    return "trained"


def collect(run_dir: str, evaluation: dict[str, Any]) -> dict[str, Any]:
    """The raw inputs of the report for one algorithm: evaluation arrays, curves, timings, configs.

    `evaluation` is `evaluation.evaluate_run`'s result (returns/lengths/terminated `[S, P, E]`,
    cells, eval_s, device); the arrays become nested lists (the study is written as JSON).
    """
    cfg = interface.read_config(run_dir)
    summary = read_summary(run_dir)
    return {"algo": cfg["algo"], "run_dir": run_dir, "labels": cfg["labels"], "env": cfg["env"],
            "randomization": cfg.get("randomization"),
            "preset": cfg["preset"], "device": cfg.get("device"), "algo_config": cfg["algo_config"],
            "train_config": cfg["train_config"], "curves": read_curves(run_dir),
            "train_s": summary["train_s"], "compile_s": summary["compile_and_warmup_s"],
            "env_steps_per_seed": summary["env_steps_per_program"],
            "env_steps_per_s_total": summary.get("env_steps_per_s_total"),
            "returns": np.asarray(evaluation["returns"]).tolist(),
            "lengths": np.asarray(evaluation["lengths"]).tolist(),
            "terminated": np.asarray(evaluation["terminated"]).tolist(),
            "cells": [list(c) for c in evaluation["cells"]], "eval_s": evaluation["eval_s"],
            "eval_device": evaluation.get("device")}
