"""`mujoco.mjx`, imported without the two notices that mujoco-mjx 4.x prints to stdout when its optional
Warp backend is not installed ("Failed to import warp: ...", "Failed to import mujoco_warp: ...");
every other line it prints passes through unchanged.

    from jaxrl_cc._mjx import mjx
"""

from __future__ import annotations

import contextlib
import io
import sys

NOTICES = ("Failed to import warp:", "Failed to import mujoco_warp:")


class _DropNotices(io.TextIOBase):
    """A stdout that forwards whole lines to `out`, except those starting with one of `NOTICES`."""

    def __init__(self, out):
        self.out, self.pending = out, ""

    def write(self, text: str) -> int:
        self.pending += text
        while "\n" in self.pending:
            line, self.pending = self.pending.split("\n", 1)
            if not line.startswith(NOTICES):
                self.out.write(line + "\n")
        return len(text)

    def flush(self) -> None:
        if self.pending and not self.pending.startswith(NOTICES):
            self.out.write(self.pending)
        self.pending = ""
        self.out.flush()


def _import_mjx():
    if "mujoco.mjx" in sys.modules:
        return sys.modules["mujoco.mjx"]
    quiet = _DropNotices(sys.stdout)
    try:
        with contextlib.redirect_stdout(quiet):
            from mujoco import mjx
    finally:
        quiet.flush()
    return mjx


mjx = _import_mjx()
