"""What every command-line entry point shares: bad input becomes one line and exit code 2.

    if __name__ == "__main__":
        sys.exit(cli.run(main))

`run(main, argv)` calls `main(argv)` and returns 0, or prints `error: MESSAGE` to stderr and
returns `BAD_INPUT` (2) for the errors that mean the input was wrong (`USER_ERRORS`); anything
else is a bug and keeps its traceback.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

BAD_INPUT = 2
USER_ERRORS = (ValueError, TypeError, FileNotFoundError)


def run(main: Callable[[list[str] | None], Any], argv: list[str] | None = None) -> int:
    """`main(argv)`, with bad input reported as one line; the process exit code."""
    try:
        main(argv)
    except USER_ERRORS as err:
        print(f"error: {err}", file=sys.stderr)
        return BAD_INPUT
    return 0
