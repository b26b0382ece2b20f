"""Named fault-injection points: a process asked to die at one does, with SIGKILL (no handler, no cleanup).

    JAXRL_CC_FAULT=metrics:3 python experiments/run.py ...       # killed at the 3rd metrics.csv write
    JAXRL_CC_FAULT=checkpoint:1:0.2 python experiments/run.py ... # 0.2 s after the 1st checkpoint save began

`point(name)` counts the times it is reached in this process and kills the process at the `N`-th
time of `JAXRL_CC_FAULT=NAME:N`, or `DELAY` seconds later with `NAME:N:DELAY` (from a timer thread,
while the process goes on: e.g. into the middle of the save that follows the point). Unset (always, outside a fault campaign), a point is a lookup of
one environment variable. The points (`POINTS`) sit where a kill can hurt a run folder: while the
programs compile, while a training chunk runs, inside a checkpoint save, between a file's write and
its rename (metrics.csv, summary.json), so that tests/test_fault_campaign.py can show that a run
killed at any of them resumes to the same bits.
"""

from __future__ import annotations

import os
import signal
import threading

VARIABLE = "JAXRL_CC_FAULT"
POINTS = ("compile", "chunk", "checkpoint", "metrics", "summary")
_hits: dict[str, int] = {}


def point(name: str) -> None:
    """Reach fault point `name`: SIGKILL this process if `JAXRL_CC_FAULT` asks for this hit."""
    spec = os.environ.get(VARIABLE)
    if not spec:
        return
    parts = spec.split(":")
    want, nth, delay = parts[0], (parts[1:2] or ["1"])[0], (parts[2:3] or ["0"])[0]
    if want != name:
        return
    _hits[name] = _hits.get(name, 0) + 1
    if _hits[name] != int(nth):
        return
    kill = lambda: os.kill(os.getpid(), signal.SIGKILL)  # noqa: E731
    if float(delay) > 0:
        threading.Timer(float(delay), kill).start()
    else:
        kill()
