"""Interrupts that save: SIGINT (Ctrl-C), SIGTERM and SIGUSR1 (SLURM's `--signal`) end a run cleanly.

    with interrupts.Watch() as watch:          # installs the handlers (main thread only), restores them after
        for period in ...:
            ...                                 # the current chunk finishes
            if watch.signum:                    # then the loop checkpoints and raises
                raise interrupts.RunInterrupted(watch.signum, run_dir, env_steps)

The first signal only sets `watch.signum` and prints one line; the training loop sees it after the
chunk in flight, writes a checkpoint and raises `RunInterrupted`, which `jaxrl_cc.cli` prints as one
line with the command that resumes the run, exiting 128 + the signal's number (130 for SIGINT, 143
for SIGTERM, 138 for SIGUSR1). A second signal stops the process at once (the last checkpoint is
kept: every file of the run folder is written atomically).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1)


class RunInterrupted(Exception):
    """A run stopped by a signal after saving; `exit_code` is 128 + the signal's number."""

    def __init__(self, signum: int, run_dir: str, env_steps: int, saved: bool):
        self.signum, self.run_dir, self.env_steps, self.saved = signum, run_dir, env_steps, saved
        self.exit_code = 128 + signum
        how = "saved" if saved else "nothing new to save"
        super().__init__(f"{signal.Signals(signum).name} at env step {env_steps} ({how}); resume with: "
                         f"python experiments/run.py --resume {run_dir}")


class Watch:
    """Catches `SIGNALS` while it is entered: `signum` is the first one received (0: none)."""

    def __init__(self, announce: Any = None):
        self.signum = 0
        self._announce = announce if announce is not None else (lambda msg: print(msg, file=sys.stderr, flush=True))
        self._old: dict[int, Any] = {}

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum:  # the second one: stop now
            self._announce(f"{signal.Signals(signum).name} again: stopping at once (the last checkpoint is kept)")
            os._exit(128 + signum)
        self.signum = signum
        self._announce(f"{signal.Signals(signum).name}: finishing the current chunk, then saving a checkpoint "
                       "(send it again to stop at once)")

    def __enter__(self) -> Watch:
        if threading.current_thread() is threading.main_thread():  # handlers can only be set there
            for s in SIGNALS:
                self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for s, old in self._old.items():
            signal.signal(s, old)
        self._old.clear()
