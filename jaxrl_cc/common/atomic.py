"""Files written atomically: a reader (or a process started after a kill) sees the old file or the new
one, never a part of either.

    atomic.write_json("runs/x/summary.json", summary)
    atomic.write_text("runs/x/metrics.csv", text)
    atomic.save_figure(fig, "runs/x/learning_curve.png")
    with atomic.replacing("out.npz") as tmp:        # any writer that takes a path
        np.savez(tmp, x=x)

Each writes a temporary file beside the target (`.NAME.tmp-PID.EXT`), flushes it to disk (fsync),
renames it over the target (`os.replace`, atomic on POSIX file systems) and syncs the folder, so
the rename itself survives a power cut. `fault.point` names the moment between the write and the
rename, where the fault campaign (tests/test_fault_campaign.py) kills the process.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
from collections.abc import Iterator
from typing import Any

from jaxrl_cc.common import fault


def _sync_dir(folder: str) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return  # a platform without directory fds: the rename is still atomic
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def replacing(path: str, point: str | None = None) -> Iterator[str]:
    """A temporary path beside `path` to write (`.NAME.tmp-PID.EXT`: the same extension, for writers that
    pick a format by it, e.g. `np.savez`); when the block ends it is flushed to disk and renamed over
    `path`. A block that raises leaves `path` as it was and no temporary file. `point` names the
    fault-injection point between the write and the rename (`jaxrl_cc.common.fault`)."""
    folder, base = os.path.split(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    tmp = os.path.join(folder, f".{base}.tmp-{os.getpid()}{os.path.splitext(base)[1]}")
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        if point is not None:
            fault.point(point)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    _sync_dir(folder)


def write_bytes(path: str, data: bytes, point: str | None = None) -> str:
    """`data` at `path`, atomically (folders made); returns `path`. Imports no jax (the deploy runner uses it)."""
    with replacing(path, point) as tmp, open(tmp, "wb") as f:
        f.write(data)
    return path


def write_text(path: str, text: str, point: str | None = None) -> str:
    return write_bytes(path, text.encode(), point)


def write_json(path: str, value: Any, point: str | None = None, indent: int = 2) -> str:
    """`value` as indented JSON (values JSON has no type for written as their `str`)."""
    return write_text(path, json.dumps(value, indent=indent, default=str) + "\n", point)


def save_figure(fig: Any, path: str, **kwargs: Any) -> None:
    """A matplotlib figure saved atomically, in the format of `path`'s extension."""
    buf = io.BytesIO()
    fig.savefig(buf, format=os.path.splitext(path)[1].lstrip(".") or "png", **kwargs)
    write_bytes(path, buf.getvalue())
