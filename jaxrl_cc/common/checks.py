"""The kinds of bad input, in one table: what each kind of command-line value allows, and its one-line error.

    checks.check("num_seeds", 0, "count")       # ValueError: num_seeds=0 is invalid; allowed: an int in 1..2147483647
    checks.check_fields(spec, RunSpec.KINDS)    # every field of the table (None skipped where the kind allows it)
    checks.check("batch_sizes", [1024, 0], "count")  # a list: one or more values, each of the kind

Every entry point declares its numeric options in such a table (`jaxrl_cc.runs.spec.RunSpec.KINDS`,
the study's and the benchmarks' options), so that every value is checked before anything compiles,
and `tests/test_bad_values.py` draws bad values of each kind for every entry of every table
(hypothesis, `tests/bad_values.py`). docs/troubleshooting.md has a message of each kind; a test checks it.

Counts are bounded by int32 (`INT_MAX`): the training state counts env steps, buffer slots and
updates in int32 on the device.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

INT_MAX = 2**31 - 1  # the device's int32 counters (env steps, buffer slots, keys' seeds)
MAX_PIXELS = 4096  # a rendered frame's width or height (jaxrl_cc.evaluation.render's offscreen buffer)


def is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


@dataclass(frozen=True)
class Kind:
    """A kind of value: what it allows, in words for the message, and the test of a value."""

    allowed: str
    ok: Callable[[Any], bool]


KINDS: dict[str, Kind] = {
    "count": Kind(f"an int in 1..{INT_MAX}", lambda x: is_int(x) and 1 <= x <= INT_MAX),
    "index": Kind(f"an int in 0..{INT_MAX}", lambda x: is_int(x) and 0 <= x <= INT_MAX),
    "seconds": Kind("a positive finite number of seconds", lambda x: is_number(x) and 0 < x < math.inf),
    "nonnegative": Kind("a finite number >= 0", lambda x: is_number(x) and 0 <= x < math.inf),
    "finite": Kind("a finite number", lambda x: is_number(x) and math.isfinite(x)),
    "fraction": Kind("a number in [0, 1]", lambda x: is_number(x) and 0 <= x <= 1),
    "pixels": Kind(f"an int in 1..{MAX_PIXELS}", lambda x: is_int(x) and 1 <= x <= MAX_PIXELS),
}


def message(name: str, value: Any, kind: str) -> str:
    """The one line a bad `value` of option `name` gets."""
    return f"{name}={value!r} is invalid; allowed: {KINDS[kind].allowed}"


def check(name: str, value: Any, kind: str, optional: bool = False) -> None:
    """Raise ValueError (one line naming `name`, `value` and what is allowed) unless `value` is of `kind`
    (or None, when `optional`); a list or tuple must hold one or more values, each of `kind`."""
    if value is None and optional:
        return
    if isinstance(value, (list, tuple)):
        if not value or not all(KINDS[kind].ok(x) for x in value):
            raise ValueError(f"{name}={list(value)!r} is invalid; allowed: one or more values, each "
                             f"{KINDS[kind].allowed}" + (" (or None)" if optional else ""))
        return
    if not KINDS[kind].ok(value):
        raise ValueError(message(name, value, kind) + (" or None" if optional else ""))


def check_fields(obj: Any, table: dict[str, str]) -> None:
    """`check` every field `name: kind` of `table` on `obj`; a field whose type admits None (`int | None`) or
    whose default is None may be None, and one whose default is an empty list or tuple (meaning "the default
    values") may be empty."""
    import dataclasses
    import typing

    defaults, optional = {}, set()
    if dataclasses.is_dataclass(obj):
        hints = typing.get_type_hints(type(obj))
        for f in dataclasses.fields(obj):
            defaults[f.name] = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
            if defaults[f.name] is None or type(None) in typing.get_args(hints.get(f.name)):
                optional.add(f.name)
    for name, kind in table.items():
        value, default = getattr(obj, name), defaults.get(name, 0)
        if isinstance(value, (list, tuple)) and not value and isinstance(default, (list, tuple)) and not default:
            continue
        check(name, value, kind, optional=name in optional)
