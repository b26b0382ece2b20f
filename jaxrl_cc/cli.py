"""What every command-line entry point shares: bad input becomes one line and exit code 2.

    if __name__ == "__main__":
        sys.exit(cli.run(main))

`run(main, argv)` calls `main(argv)` and returns 0, or prints `error: MESSAGE` to stderr and
returns `BAD_INPUT` (2) for the errors that mean the input was wrong (`USER_ERRORS`: a bad value, a
missing, unreadable or mismatched run folder or checkpoint, an unwritable path), or `FAILED` (1) with
one line for a run stopped by a non-finite value (its step and component are in the message), or
128 + the signal's number for a run a signal stopped after saving (`jaxrl_cc.interrupts`);
anything else is a bug and keeps its traceback. `script(Args, main)` is the same for an entry point
that parses an options dataclass with tyro.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

from jaxrl_cc.checkpoint import CheckpointError
from jaxrl_cc.interrupts import RunInterrupted

BAD_INPUT, FAILED = 2, 1
USER_ERRORS = (ValueError, TypeError, OSError, CheckpointError)


def run(main: Callable[[list[str] | None], Any], argv: list[str] | None = None, also: tuple = ()) -> int:
    """`main(argv)`, with bad input (`USER_ERRORS` and the entry point's own `also`) reported as one
    line; the process exit code."""
    try:
        main(argv)
    except (*USER_ERRORS, *also) as err:
        print(f"error: {err}", file=sys.stderr)
        return BAD_INPUT
    except MemoryError as err:  # a size that cannot fit (jaxrl_cc.buffer.check_capacity says which, before allocating)
        print(f"error: {err or 'out of memory'}", file=sys.stderr)
        return BAD_INPUT
    except FloatingPointError as err:  # jaxrl_cc.runner.NonFiniteError: the run stopped on a NaN/inf
        print(f"error: {err}", file=sys.stderr)
        return FAILED
    except RunInterrupted as err:  # a signal: the run saved a checkpoint and stopped
        print(f"interrupted: {err}", file=sys.stderr)
        return err.exit_code
    return 0


def script(args_cls: type, main: Callable[..., Any], argv: list[str] | None = None) -> int:
    """`main(tyro.cli(args_cls, args=argv))` under `run`: the exit code of an options-dataclass entry point."""
    import tyro

    return run(lambda a: main(tyro.cli(args_cls, args=a)), argv)
