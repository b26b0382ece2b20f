"""Where a benchmark writes (jaxrl_cc.bench.common.Output): a new file under runs/bench/ by default, never
benchmarks/ without --commit, an existing --out kept unless --overwrite, every file replaced atomically;
a failed measured case exits 1; every numeric option has a kind. Nothing here compiles or trains."""

import dataclasses
import importlib
import json
import os
import typing
from dataclasses import dataclass

import pytest

from jaxrl_cc import cli
from jaxrl_cc.common import atomic
from jaxrl_cc.bench import __main__ as bench
from jaxrl_cc.bench import common
from jaxrl_cc.runs.spec import RunSpec
from jaxrl_cc.study.config import StudyConfig
from tests.bad_values import script


@dataclass
class Args(common.Output):
    size: int = 1
    """a count"""

    COMMITTED = "benchmarks/example.json"
    KINDS = {"size": "count"}


def test_the_default_record_is_new_and_under_runs_bench(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    first = Args().validate().out
    assert first.startswith(os.path.join("runs", "bench", "test_bench_output-")) and first.endswith(".json")
    common.write_json(first, {"a": 1})
    second = Args().validate().out  # the same second: another name, the first record kept
    assert second != first and not os.path.exists(second) and json.load(open(first)) == {"a": 1}
    assert not os.path.exists(tmp_path / "benchmarks")


def test_commit_writes_the_committed_record_and_an_existing_out_needs_overwrite(tmp_path):
    assert Args(commit=True).validate().out == os.path.join(common.ROOT, "benchmarks", "example.json")
    out = tmp_path / "r.json"
    assert Args(out=str(out)).validate().out == str(out)
    out.write_text("{}")
    with pytest.raises(ValueError, match=r"--out '.*r\.json' is invalid: .* exists; allowed: a new path, or --overwrite"):
        Args(out=str(out)).validate()
    assert Args(out=str(out), overwrite=True).validate().out == str(out)
    with pytest.raises(ValueError, match=r"size=0 is invalid"):
        Args(size=0, out=str(tmp_path / "new.json")).validate()


def test_a_write_is_atomic_and_a_failed_one_keeps_the_previous_file(tmp_path):
    path = str(tmp_path / "sub" / "r.json")
    common.write_json(path, {"v": 1})
    with pytest.raises(RuntimeError), atomic.replacing(path) as tmp:
        open(tmp, "w").write('{"v": 2')  # cut off: never replaces the record
        raise RuntimeError("killed while writing")
    assert json.load(open(path)) == {"v": 1} and os.listdir(tmp_path / "sub") == ["r.json"]


def test_bad_input_while_running_removes_the_record_it_wrote(tmp_path):
    args = Args(out=str(tmp_path / "r.json")).validate()

    def main(a):
        common.write_json(a.out, {"status": "running"})
        raise ValueError("a child's bad input")

    assert cli.script(Args, main, ["--out", args.out]) == cli.BAD_INPUT
    assert not os.path.exists(args.out)


def test_a_failed_measured_case_is_recorded_and_exits_1(tmp_path, capsys):
    def main(a):
        common.write_json(a.out, {"rows": [{"error": "XlaRuntimeError: RESOURCE_EXHAUSTED"}]})
        common.raise_failures(a.out, ["warp at batch 65536: XlaRuntimeError: RESOURCE_EXHAUSTED"])

    out = str(tmp_path / "r.json")
    assert cli.script(Args, main, ["--out", out]) == cli.FAILED
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "1 measured case(s) failed" in err and f"recorded in {out}" in err
    assert os.path.exists(out)
    with pytest.raises(ValueError, match="bad"):  # bad input inside a measurement is no measured outcome
        common.failure(ValueError("bad"))
    assert common.failure(MemoryError("replay needs 9 GB")) == "MemoryError: replay needs 9 GB"


def test_help_still_prints_and_exits_0(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.parse(Args, ["--help"])
    assert exit_.value.code == 0 and "--overwrite" in capsys.readouterr().out


def test_memory_error_is_one_line_exit_2(capsys):
    def main(argv):
        raise MemoryError("replay buffer of 9.1 GB does not fit the 8.0 GB free")

    assert cli.run(main, []) == cli.BAD_INPUT
    err = capsys.readouterr().err
    assert err.startswith("error: out of memory (replay buffer") and "smaller sizes" in err and err.count("\n") == 1


def _numeric_fields(cls: type) -> list[str]:
    """The fields of options dataclass `cls` whose type holds int or float (not bool)."""
    hints, out = typing.get_type_hints(cls), []
    for f in dataclasses.fields(cls):
        types = set()
        for t in typing.get_args(hints[f.name]) or (hints[f.name],):
            types |= set(typing.get_args(t) or (t,))
        if types & {int, float}:
            out.append(f.name)
    return out


def test_every_numeric_option_declares_its_kind():
    classes = [getattr(importlib.import_module(f"jaxrl_cc.bench.{m}"), a) for m, a, _ in bench.BENCHMARKS.values()]
    classes += [StudyConfig, script("render").Args, RunSpec]
    assert all(issubclass(c, common.Output) for c in classes[:len(bench.BENCHMARKS)])
    missing = {c.__module__: [f for f in _numeric_fields(c) if f not in c.KINDS] for c in classes}
    assert not any(missing.values()), missing
    assert "num_seeds" in _numeric_fields(StudyConfig)  # the fields are read (a check that can fail)
