"""Which run owns a run folder: a new run claims a new or empty folder, `--overwrite` clears a run's files.

    ownership.claim(run_dir, overwrite)     # ValueError naming what the folder holds, unless it may be taken
    ownership.clear(run_dir)                # a run's files removed (the folder and anything else stay)

config.json's `run_id` names the run that owns the folder, and each checkpoint's meta repeats it
(`check_owner`). Nothing here writes a run's files: `jaxrl_cc.runs.folder` does, atomically.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import time
import uuid
from typing import Any

from jaxrl_cc.runs.folder import CHECKPOINT, CONFIG, CURVE, METRICS, SUMMARY, TENSORBOARD, path

# what a run (and the tools that read it) writes in its folder; `clear` removes only these
RUN_FILES = (CONFIG, METRICS, SUMMARY, CURVE, CHECKPOINT, TENSORBOARD, "videos")
_RUN_FILE = re.compile(r"(policy\..+|[a-z_]+\.npz|\..+\.tmp-\d+(\.\w+)?)")  # policies, study caches, atomic writes' temps


def new_run_id() -> str:
    return uuid.uuid4().hex


def owner(run_dir: str) -> str:
    """What RUN_DIR holds, in words: "a sac run (preset cheap, run_id ...)" or "files of no run"."""
    try:
        with open(path(run_dir, CONFIG)) as f:
            cfg = json.load(f)
        return f"a {cfg.get('algo', '?')} run (preset {cfg.get('preset', '?')}, run_id {cfg.get('run_id', '?')})"
    except (OSError, ValueError):
        return "files of no run" if not os.path.exists(path(run_dir, CONFIG)) else "a run with a damaged config.json"


def foreign_files(run_dir: str) -> list[str]:
    """The entries of RUN_DIR that no run writes (sorted)."""
    return sorted(n for n in os.listdir(run_dir) if n not in RUN_FILES and not _RUN_FILE.fullmatch(n))


def claim(run_dir: str, overwrite: bool = False) -> None:
    """Raise ValueError unless a new run may take RUN_DIR: absent or empty, or with `overwrite` a folder
    of nothing but a run's files. Reads only; `clear` empties it."""
    if not os.path.exists(run_dir):
        return
    if not os.path.isdir(run_dir):
        raise ValueError(f"--run-dir {run_dir!r} is a file; allowed: a new or empty folder")
    if not os.listdir(run_dir):
        return
    if not overwrite:
        raise ValueError(f"--run-dir {run_dir!r} is not empty: it holds {owner(run_dir)}; allowed: a new or empty "
                         f"folder, --resume {run_dir} to continue its run, or --overwrite to replace it")
    if foreign := foreign_files(run_dir):
        raise ValueError(f"--overwrite {run_dir!r}: it holds {', '.join(foreign[:3])}{' ...' if len(foreign) > 3 else ''}"
                         f", which no run writes; allowed: a folder of a run's files only (move the others away)")


def clear(run_dir: str) -> None:
    """Remove a run's files from RUN_DIR (`claim(run_dir, overwrite=True)` first): the folder stays."""
    for name in os.listdir(run_dir):
        if name in RUN_FILES or _RUN_FILE.fullmatch(name):
            p = path(run_dir, name)
            shutil.rmtree(p) if os.path.isdir(p) else os.remove(p)


def remove_temps(run_dir: str) -> None:
    """Delete the temporary files of atomic writes that a killed process left (`.NAME.tmp-PID`)."""
    if os.path.isdir(run_dir):
        for name in os.listdir(run_dir):
            if re.fullmatch(r"\..+\.tmp-\d+(\.\w+)?", name):
                os.remove(path(run_dir, name))


def default_run_dir(algo: str, preset: str, root: str = "runs") -> str:
    """runs/ALGO-PRESET-TIMESTAMP, with -2, -3, ... when a run of the same second already took it."""
    base = os.path.join(root, f"{algo}-{preset}-{time.strftime('%Y%m%d-%H%M%S')}")
    out, i = base, 1
    while os.path.exists(out):
        i += 1
        out = f"{base}-{i}"
    return out


def check_owner(run_dir: str, cfg: dict[str, Any], meta: dict[str, Any]) -> None:
    """Raise ValueError unless the checkpoint (its `meta`) belongs to the run of config.json (`cfg`): the same
    `run_id` where both record one."""
    mine, theirs = cfg.get("run_id"), meta.get("run_id")
    if mine and theirs and mine != theirs:
        raise ValueError(f"{path(run_dir, CHECKPOINT)} belongs to run {theirs}, not to the run {mine} of its "
                         f"config.json; allowed: a run folder of one run (start a new one with --overwrite)")
