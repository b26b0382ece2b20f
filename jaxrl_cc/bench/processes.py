"""Processes on one host that take turns and share a deadline (the parallel ablation's children).

Standard library only, so a child that waits for its turn starts in a fraction of a second.
"""

from __future__ import annotations

import os
import subprocess
import time


class Turns:
    """Orders processes by turns, through marker files in `path` (on one host).

    Process k's turn at `kind` ("compile", "train") comes once processes 0..k-1 have each called
    `done(kind, j)`. Marker files rather than a lock, so the order is the variants' order, and a
    process that never got its turn can still pass it on (`done` does not wait).
    """

    def __init__(self, path: str, poll_s: float = 0.2):
        self.path, self.poll_s = path, poll_s
        os.makedirs(path, exist_ok=True)

    def _marker(self, kind: str, k: int) -> str:
        return os.path.join(self.path, f"{kind}-{k}.done")

    def wait(self, kind: str, k: int) -> float:
        """Block until turns 0..k-1 of `kind` are done; returns the seconds waited."""
        t = time.monotonic()
        while not all(os.path.exists(self._marker(kind, j)) for j in range(k)):
            time.sleep(self.poll_s)
        return round(time.monotonic() - t, 2)

    def done(self, kind: str, k: int) -> None:
        open(self._marker(kind, k), "a").close()

    def done_all(self, k: int) -> None:
        for kind in ("compile", "train"):
            self.done(kind, k)


def wait_all(procs: list[tuple[str, subprocess.Popen]], deadline_s: float | None, t0: float,
             grace_s: float = 10.0, on_exit=None) -> tuple[list[str], list[str]]:
    """Wait for every process; past `deadline_s` seconds from `t0` terminate the rest (kill after `grace_s`).

    `on_exit(name)` is called as each process is found to have exited, in the order of `procs`.
    Returns `(failed, stopped)`: the names that exited non-zero on their own, and those stopped.
    """
    failed, stopped = [], []
    for name, p in procs:
        left = None if deadline_s is None else max(0.0, deadline_s - (time.monotonic() - t0))
        try:
            rc = p.wait(timeout=left)
        except subprocess.TimeoutExpired:
            p.terminate()
            try:
                p.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            stopped.append(name)
            rc = None
        if on_exit is not None:
            on_exit(name)
        if rc is not None and rc != 0:
            failed.append(name)
    return failed, stopped
