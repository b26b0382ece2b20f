"""Writing a file so that a reader never sees half of it: a temporary file, fsync, then `os.replace`."""

from __future__ import annotations

import os


def write_atomic(path: str, data: bytes) -> str:
    """Write `data` to `path` through `path.tmp` (flushed and fsynced, then renamed over `path`); returns `path`."""
    tmp = f"{path}.tmp"
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path
