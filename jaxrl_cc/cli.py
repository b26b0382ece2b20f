"""What every command-line entry point shares: bad input becomes one line and exit code 2.

    if __name__ == "__main__":
        sys.exit(cli.run(main))              # main(argv) parses with cli.parse(Options, argv)

`run(main, argv)` calls `main(argv)` and returns 0, or prints `error: MESSAGE` to stderr and
returns `BAD_INPUT` (2) for the errors that mean the input was wrong (`USER_ERRORS`: a bad value, a
missing, unreadable or mismatched run folder or checkpoint, an unwritable path, a size too large for
the memory), or `FAILED` (1) with one line for a run stopped by a non-finite value (its step and
component are in the message) and for a measurement that failed (`Failed`: recorded in its file), or
128 + the signal's number for a run a signal stopped after saving (`jaxrl_cc.runs.interrupts`);
anything else is a bug and keeps its traceback. `parse(Options, argv)` is tyro's parse with its
errors as one ValueError line (`--help` still prints the help and exits 0), then the options'
`validate()`; `script(Options, main)` is `run` of `main(parse(Options, argv))`.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

from jaxrl_cc.runs.checkpoint import CheckpointError
from jaxrl_cc.runs.interrupts import RunInterrupted

BAD_INPUT, FAILED = 2, 1
USER_ERRORS = (ValueError, TypeError, OSError, CheckpointError)


class Failed(RuntimeError):
    """A measurement failed and its failure was recorded (the message names where): exit status 1."""


def run(main: Callable[[list[str] | None], Any], argv: list[str] | None = None, also: tuple = ()) -> int:
    """`main(argv)`, with bad input (`USER_ERRORS` and the entry point's own `also`) reported as one
    line; the process exit code."""
    try:
        main(argv)
    except (*USER_ERRORS, *also) as err:
        print(f"error: {err}", file=sys.stderr)
        return BAD_INPUT
    except MemoryError as err:
        print(f"error: out of memory ({err or 'MemoryError'}); allowed: smaller sizes (fewer seeds, envs, "
              "a smaller buffer or batch)", file=sys.stderr)
        return BAD_INPUT
    except (FloatingPointError, Failed) as err:  # a NaN/inf stopped the run (NonFiniteError), or a measurement failed
        print(f"error: {err}", file=sys.stderr)
        return FAILED
    except RunInterrupted as err:  # a signal: the run saved a checkpoint and stopped
        print(f"interrupted: {err}", file=sys.stderr)
        return err.exit_code
    return 0


def parse(options_cls: type, argv: Sequence[str] | None = None, **kwargs: Any) -> Any:
    """`tyro.cli(options_cls, args=argv, **kwargs)`, then its `validate()` where it has one; tyro's parse
    error (an unknown flag, a value of the wrong type) as a ValueError of one line naming the flag and
    the value. `--help` prints the help and exits 0 (SystemExit) as tyro does."""
    import tyro

    argv = list(sys.argv[1:] if argv is None else argv)
    if "-h" in argv or "--help" in argv:
        options = tyro.cli(options_cls, args=argv, **kwargs)
    else:
        buffer, columns = io.StringIO(), os.environ.get("COLUMNS")
        os.environ["COLUMNS"] = "10000"  # tyro's message on one line of its box
        try:
            with contextlib.redirect_stderr(buffer), contextlib.redirect_stdout(buffer):
                options = tyro.cli(options_cls, args=argv, **kwargs)
        except SystemExit as exit_:
            if exit_.code in (0, None):
                print(buffer.getvalue(), end="")
                raise
            raise ValueError(parse_error(buffer.getvalue())) from None
        finally:
            if columns is None:
                os.environ.pop("COLUMNS", None)
            else:
                os.environ["COLUMNS"] = columns
    validate = getattr(options, "validate", None)
    return validate() if callable(validate) else options


def parse_error(text: str) -> str:
    """The essential line of tyro's boxed parse error `text` (its first section, and the flag it suggests)."""
    sections: list[list[str]] = [[]]
    for raw in text.splitlines():
        line = raw.strip().strip("│").strip()
        if not line or set(line) <= set("─-╭╮╰╯ "):
            sections.append([])
        elif raw.strip().startswith("╭"):  # a box's title (unicode boxes have no rule under it)
            sections += [[line.strip("╭╮─ ")], []]
        else:
            sections[-1].append(line)
    sections = [s for s in sections if s]
    body = sections[1] if len(sections) > 1 else (sections[0] if sections else ["could not parse the arguments"])
    message = " ".join(body).removeprefix("Error parsing ")
    for section in sections[2:]:
        if section[0].startswith("Perhaps you meant") and len(section) > 1:
            message += f"; perhaps you meant {section[1].split()[0]}"
    return f"{message} (see --help)"


def script(options_cls: type, main: Callable[..., Any], argv: list[str] | None = None) -> int:
    """`main(parse(options_cls, argv))` under `run`: the exit code of an options-dataclass entry point (one
    whose options have `refused_leaves_nothing()`, the benchmarks', runs `main` inside it)."""
    return run(lambda a: guarded(main, parse(options_cls, a)), argv)


def guarded(main: Callable[..., Any], options: Any, *args: Any) -> Any:
    """`main(options, *args)` inside `options.refused_leaves_nothing()` where the options have it."""
    with getattr(options, "refused_leaves_nothing", contextlib.nullcontext)():
        return main(options, *args)
