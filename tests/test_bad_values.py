"""Every numeric option of `run.py` (`RunSpec.KINDS`), of the study (`compare.py`, `StudyConfig.KINDS`), of
`render.py` (`Args.KINDS`) and of every benchmark (`python -m jaxrl_cc.bench NAME`, each `Args.KINDS`)
refuses bad values of its kind (hypothesis draws them: out of range, zero or negative, NaN/inf, huge,
not a number): exit status 2, one line `error: ...` naming the option, and nothing compiled
(tests/bad_values.py)."""

import importlib

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jaxrl_cc.bench import __main__ as bench
from jaxrl_cc.runs.spec import RunSpec
from jaxrl_cc.study.config import StudyConfig
from tests.bad_values import Compiles, dashed, refuses, script

Compiles.listen()


def _bench_tables() -> list[tuple[str, dict[str, str]]]:
    """(benchmark name, its Args.KINDS) of every benchmark."""
    return [(name, getattr(importlib.import_module(f"jaxrl_cc.bench.{module}"), args_name).KINDS)
            for name, (module, args_name, _) in bench.BENCHMARKS.items()]


POSITIONAL = {("gym_reference", "n")}  # options given without a flag
BASE_ARGV = {"policy_health": ["/nonexistent/run"], "collect_train": []}
CASES = ([("run", field, kind) for field, kind in RunSpec.KINDS.items()]
         + [("compare", field, kind) for field, kind in StudyConfig.KINDS.items()]
         + [("render", field, kind) for field, kind in script("render").Args.KINDS.items()]
         + [(f"bench {name}", field, kind) for name, table in _bench_tables() for field, kind in table.items()])


def _entry(name: str):
    """(entry point, the arguments before the drawn option) of a case's command."""
    if name.startswith("bench "):
        bench_name = name.split()[1]
        return bench.run, [bench_name, *BASE_ARGV.get(bench_name, [])]
    return script(name).main, (["/nonexistent/run"] if name == "render" else [])


def test_every_table_is_tried():
    """The tables are read (a check that can fail): the study's, render's and a dozen benchmarks'."""
    commands = {c for c, _, _ in CASES}
    assert {"run", "compare", "render", "bench seeds", "bench soak", "bench env_throughput"} <= commands
    assert len(commands) >= 15 and len(CASES) >= 80


@pytest.mark.parametrize("command, field, kind", CASES, ids=[f"{c}:{f}" for c, f, _ in CASES])
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_a_bad_value_is_refused_before_anything_compiles(capsys, data, command, field, kind):
    entry, argv = _entry(command)
    positional = (command.removeprefix("bench "), field) in POSITIONAL
    refuses(data, entry, field, kind, capsys, flags=(lambda f: []) if positional else dashed, argv=argv)
