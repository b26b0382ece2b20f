"""The GPU stages (jaxrl_cc.bench.stages) and their launcher (jaxrl_cc.bench.launch), with no GPU and no
training: every stage's command parses through its target's options (and their checks), every action it
names exists, the listing lists them, and the launcher runs a fake stage within its deadline."""

from __future__ import annotations

import hashlib
import importlib
import pathlib
import subprocess
import sys
import time

import pytest

from jaxrl_cc import cli
from jaxrl_cc.bench import __main__ as bench
from jaxrl_cc.bench import launch, stage_actions, stages

ROOT = pathlib.Path(__file__).resolve().parents[1]
SHELL = ROOT / "experiments" / "gpu_stages.sh"


def _target(argv: list[str]) -> tuple[type, list[str]]:
    """(options class, its arguments) of a step's interpreter arguments: a benchmark by name, or a script."""
    if argv[:2] == ["-m", "jaxrl_cc.bench"]:
        module, args_name, _ = bench.BENCHMARKS[argv[2]]
        return getattr(importlib.import_module(f"jaxrl_cc.bench.{module}"), args_name), argv[3:]
    assert (ROOT / argv[0]).is_file(), argv[0]
    from jaxrl_cc.runs.spec import RunSpec
    from jaxrl_cc.study.config import StudyConfig

    return {"experiments/run.py": RunSpec, "experiments/compare.py": StudyConfig}[argv[0]], argv[1:]


@pytest.mark.parametrize("name", list(stages.STAGES))
def test_every_stage_command_parses_through_its_target(name, tmp_path):
    stage = stages.STAGES[name]
    steps = stage.build(stages.resolve(stage, {}, {}))
    assert steps and stage.description and stage.budget_s <= 590
    for step in steps:
        for action, *_ in step.before + step.after:
            assert action in stage_actions.ACTIONS, action
        if step.args:
            cls, rest = _target([a.replace("$OUT", str(tmp_path)) for a in step.argv(stage.budget_s)])
            cli.parse(cls, rest)  # tyro's parse and the options' own checks: unknown flags, bad values
            assert step.log


def test_options_are_checked_before_anything_runs():
    with pytest.raises(ValueError, match="stage 'nope' is unknown; allowed: .*train_sac"):
        stages.plan(["fast", "nope"], {}, {})
    with pytest.raises(ValueError, match="option TG_S is invalid for fast"):
        stages.plan(["fast"], {"TG_S": "1"}, {})
    with pytest.raises(ValueError, match="ABL_STEPS='x' is invalid"):
        stages.plan(["ablation"], {}, {"ABL_STEPS": "x"})
    (_, (sac,)), = stages.plan(["fast"], {"FAST_ALGOS": "sac", "FAST_S": "9"}, {"FAST_S": "5", "FAST_GOAL": "7"})
    assert sac.args[sac.args.index("--stop-at-wall-s") + 1] == "9" and "7" in sac.args  # given, then environ
    (_, (train,)), = stages.plan(["train_ppo"], {}, {})
    assert train.argv(300)[-2:] == ("--budget-s", "180") and train.argv(590)[-1] == "410"  # within its deadline


def test_the_listing_names_every_stage():
    done = subprocess.run([sys.executable, "-m", "jaxrl_cc.bench", "stages"], capture_output=True, text=True, cwd=ROOT, check=False)
    assert done.returncode == 0 and all(f"\n{n} " in done.stdout for n in stages.STAGES), done.stderr
    assert "590s" in done.stdout and "FAST_ALGOS='td3 sac'" in done.stdout
    bad = subprocess.run([sys.executable, "-m", "jaxrl_cc.bench", "stages", "x"], capture_output=True, text=True, cwd=ROOT, check=False)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1


def test_the_launcher_runs_a_fake_stage_within_its_deadline(tmp_path, monkeypatch):
    fake = stages.Stage("fake", "sleeps", 100, ("fake.log",), lambda o: (
        stages.Step(("-c", f"import time; print('hi {o['N']}', flush=True); time.sleep(60)"), "$OUT/fake.log",
                    after=(("copy", "$OUT/fake.log", "$OUT/fake_copy.log"),)),
        stages.Step(("-c", "print('late')"), "$OUT/late.log")), {"N": "1"})
    monkeypatch.setitem(stages.STAGES, "fake", fake)
    began = time.monotonic()
    outcomes = launch.main(["fake", "N=7", "--deadline-s", str(launch.HAND_BACK_S + 2), "--out", str(tmp_path)])
    assert time.monotonic() - began < 15  # the 60 s sleep was stopped at the deadline
    assert outcomes == [("fake", 124), ("fake", "skipped: 0 s left")]
    assert (tmp_path / "fake.log").read_text() == "hi 7\n" == (tmp_path / "fake_copy.log").read_text()
    assert not (tmp_path / "late.log").exists() and "Name: jax" in (tmp_path / "gpu.txt").read_text()


def test_a_bad_stage_name_is_one_line_and_exit_2(tmp_path, capsys):
    assert cli.run(launch.main, ["fast", "nope", "--out", str(tmp_path)]) == cli.BAD_INPUT
    err = capsys.readouterr().err
    assert err.startswith("error: stage 'nope' is unknown") and err.count("\n") == 1
    assert not list(tmp_path.iterdir())  # nothing ran, nothing written


def test_the_study_travels_without_its_tensorboard_events(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs/compare/sac/tb").mkdir(parents=True)
    (tmp_path / "runs/compare/sac/tb/events").write_text("e")
    (tmp_path / "runs/compare/sac/summary.json").write_text("{}")
    ctx = stage_actions.Context(str(tmp_path), lambda: 100)
    stage_actions.pack_study(ctx)
    (tmp_path / "study.tgz").rename(tmp_path / ".study.tgz")
    stage_actions.rm(ctx, "runs/compare")
    stage_actions.unpack_study(ctx)
    assert (tmp_path / "runs/compare/sac/summary.json").is_file() and not (tmp_path / "runs/compare/sac/tb").exists()


def test_warp_lang_is_joined_from_its_parts_and_checked(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    wheel, installed = b"0123456789" * 7, []
    for k, d in enumerate(stage_actions.WARP_PARTS):
        (tmp_path / d).mkdir()
        (tmp_path / d / "partaa").write_bytes(wheel[k * 30:(k + 1) * 30])
    (tmp_path / ".warp3/sha256").write_text(hashlib.sha256(wheel).hexdigest() + "\n")
    monkeypatch.setattr(stage_actions, "WARP_WHEEL", str(tmp_path / "warp.whl"))
    monkeypatch.setattr(stage_actions.importlib.util, "find_spec", lambda name: None)
    monkeypatch.setattr(stage_actions.subprocess, "run", lambda argv, **_: installed.append(argv) or subprocess.CompletedProcess(argv, 0))
    stage_actions.install_warp(stage_actions.Context(str(tmp_path), lambda: 100))
    assert (tmp_path / "warp.whl").read_bytes() == wheel and installed[0][-1] == str(tmp_path / "warp.whl")
    (tmp_path / ".warp3/sha256").write_text("0" * 64)
    with pytest.raises(stage_actions.Skip, match="does not match"):
        stage_actions.install_warp(stage_actions.Context(str(tmp_path), lambda: 100))


def test_the_shell_installs_the_wheels_and_hands_over():
    text = SHELL.read_text()
    assert len(text.splitlines()) <= 40 and "exec python3 -m jaxrl_cc.bench.launch" in text and "wheels_stamp" in text
    assert subprocess.run(["bash", "-n", str(SHELL)], check=False).returncode == 0


def test_the_docs_table_names_every_stage_with_its_budget():
    text = (ROOT / "docs" / "benchmarks.md").read_text().split("## How the GPU figures are taken", 1)[1].split("\n## ")[0]
    rows = {}
    for line in text.splitlines():
        if line.startswith("| `"):
            cells = line.split("|")
            for name in cells[1].replace("`", "").split(","):
                rows[name.strip()] = int(cells[2].split()[0])
    assert rows == {n: s.budget_s for n, s in stages.STAGES.items()}
