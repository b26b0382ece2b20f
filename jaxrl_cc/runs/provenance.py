"""Where a result came from: the fields every benchmark record carries.

    record = provenance.record()   # {"command", "git_commit", "device", "python", "packages"}

`git_commit` is `git rev-parse HEAD` of the working tree (with `+dirty` when it has uncommitted
changes), or `$JAXRL_CC_GIT_COMMIT` where the tree is a copy without `.git`.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from typing import Any

from jaxrl_cc.runs import checkpoint


def git_commit() -> str:
    """The commit of the code that runs; "unknown" when neither git nor the variable says."""
    if os.environ.get("JAXRL_CC_GIT_COMMIT"):
        return os.environ["JAXRL_CC_GIT_COMMIT"]
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return head.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def record(argv: list[str] | None = None, device: bool = True) -> dict[str, Any]:
    """Command line, commit, device, Python and package versions of this process.

    `device=False` leaves the device None and starts no jax backend (a parent that only launches
    workers, whose device it reads from them)."""
    argv = sys.argv if argv is None else argv
    return {
        "command": "python " + " ".join(argv),
        "git_commit": git_commit(),
        "device": checkpoint.device_label() if device else None,
        "python": platform.python_version(),
        "packages": checkpoint.package_versions(),
    }
