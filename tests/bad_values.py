"""Bad command-line values of each kind of `jaxrl_cc.common.checks.KINDS`, and the property every entry point
must have for them: exit status 2 and one line `error: ...` naming the option, before anything compiles.

    @given(st.data())
    def test_...(data):
        refuses(data, entry, "num_seeds", "count", flags=flag_of, argv=["--preset", "cheap"])

`entry(argv)` is a script's `main` (what `jaxrl_cc.cli.run` calls); the drawn text goes on the command
line as `--flag=TEXT` (so that "-1" is a value, not a flag), or alone for a positional option.
"""

from __future__ import annotations

import importlib.util
import os
import re
import sys
from collections.abc import Callable

import jax
from hypothesis import strategies as st

from jaxrl_cc import cli
from jaxrl_cc.common import checks

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def script(name: str):
    """experiments/NAME.py as a module (its `main(argv)` is what `jaxrl_cc.cli.run` calls)."""
    spec = importlib.util.spec_from_file_location(f"script_{name}", os.path.join(ROOT, "experiments", f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


WRONG_TYPE = ["abc", "1.5.2", "0x", "[1]", "true"]  # no number at all (tyro's own parse error)
NOT_FINITE = ["nan", "inf", "-inf", "1e400", "-1e400"]


def _ints(low: int, high: int) -> st.SearchStrategy[str]:
    """Ints outside [low, high] as text, plus a float where an int is asked."""
    return st.one_of(st.integers(max_value=low - 1), st.integers(min_value=high + 1),
                     st.sampled_from(["1.5", "0.5"] if low <= 1 <= high else ["-0.5"])).map(str)


def bad_text(kind: str) -> st.SearchStrategy[str]:
    """Command-line texts that no option of `kind` may take (`jaxrl_cc.common.checks.KINDS`)."""
    ints = {"count": (1, checks.INT_MAX), "index": (0, checks.INT_MAX), "pixels": (1, checks.MAX_PIXELS)}
    if kind in ints:
        return st.one_of(_ints(*ints[kind]), st.sampled_from(WRONG_TYPE + NOT_FINITE))
    below = {"seconds": st.floats(max_value=0.0, allow_nan=False), "nonnegative": st.floats(max_value=-1e-9, allow_nan=False),
             "fraction": st.floats(max_value=-1e-9, allow_nan=False), "finite": st.nothing()}[kind]
    above = st.floats(min_value=1.0 + 1e-9, allow_infinity=False) if kind == "fraction" else st.nothing()
    return st.one_of(below.map(repr), above.map(repr), st.sampled_from(WRONG_TYPE + NOT_FINITE))


def dashed(field: str) -> list[str]:
    """The flag of an option: `--num-seeds` for field num_seeds (tyro's spelling)."""
    return ["--" + field.replace("_", "-")]


class Compiles:
    """Counts XLA compilations while it is registered (jax.monitoring's backend-compile event)."""

    count = 0

    @classmethod
    def listen(cls) -> None:
        def on_event(event: str, duration: float, **kwargs) -> None:
            if event == "/jax/core/compile/backend_compile_duration":
                cls.count += 1

        jax.monitoring.register_event_duration_secs_listener(on_event)


def refuses(data: st.DataObject, entry: Callable[[list[str] | None], object], field: str, kind: str,
            capsys, flags: Callable[[str], list[str]] = dashed, argv: list[str] = ()) -> None:
    """Draw a bad text of `kind` for option `field`, run `entry` on `argv` + that option, and assert exit
    status 2 with one `error:` line that names the option (its field name or its flag), nothing compiled."""
    text = data.draw(bad_text(kind), label=field)
    flag = flags(field)
    option = [f"{flag[0]}={text}"] if flag else [text]
    before = Compiles.count
    capsys.readouterr()
    assert cli.run(entry, [*argv, *option]) == cli.BAD_INPUT, (field, text)
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    names = [field, *flag] if flag else [field, field.upper()]
    assert any(re.search(rf"(?<![\w-]){re.escape(n)}(?![\w-])", err) for n in names), (names, err)
    assert Compiles.count == before, f"{field}={text!r} compiled a program before it was refused"
