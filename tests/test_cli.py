"""experiments/run.py end to end: the tiny Walker2d preset, the cheap task, and clear errors."""

import csv
import importlib.util
import json
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# experiments/run.py, imported from its file (experiments/ is no package)
_spec = importlib.util.spec_from_file_location("experiments_run", os.path.join(ROOT, "experiments", "run.py"))
run = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(run)


def test_tiny_preset_sac_on_walker2d(tmp_path):
    out = tmp_path / "sac"
    summary = run.main(["--algo", "sac", "--preset", "tiny", "--num-seeds", "2", "--run-dir", str(out)])
    for name in ("config.json", "metrics.csv", "learning_curve.png", "summary.json", "checkpoint/meta.json"):
        assert (out / name).exists(), name
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert {r["program"] for r in rows} == {"seed=0", "seed=1"}
    assert all(float(r["env_steps"]) > 0 for r in rows)
    assert summary["env"] == "walker2d" and len(summary["final_eval_return"]) == 2
    assert json.load(open(out / "config.json"))["train_config"]["num_envs"] == 8


@pytest.mark.parametrize("algo", ["ddpg", "td3"])
def test_cheap_preset_with_sweep(tmp_path, algo):
    out = tmp_path / algo
    summary = run.main(["--algo", algo, "--preset", "cheap", "--sweep", "actor_lr=1e-3,3e-4", "--total-env-steps", "1300",
                        "--run-dir", str(out), "--no-checkpoint"])
    assert summary["programs"] == ["seed=0,actor_lr=0.001", "seed=0,actor_lr=0.0003"]
    cfg = json.load(open(out / "config.json"))
    if algo == "ddpg":
        assert cfg["algo_config"]["twin_critics"] is False and cfg["algo_config"]["policy_delay"] == 1


@pytest.mark.parametrize(
    "argv, pattern",
    [
        (["--algo", "ppo9"], "ppo9"),
        (["--set", "nonsense=3"], "allowed: "),
        (["--num-envs", "0", "--preset", "cheap"], "num_envs"),
    ],
)
def test_bad_arguments_give_clear_errors(argv, pattern):
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "experiments", "run.py"), *argv],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode != 0
    assert pattern in proc.stderr + proc.stdout


def test_time_budget_stops_before_an_evaluation_period_that_would_overrun():
    from jaxrl_cc.runner import budget_exhausted

    assert not budget_exhausted(100.0, 50.0, None)  # no budget
    assert not budget_exhausted(100.0, 50.0, 150.0)  # the next period ends exactly at the budget
    assert budget_exhausted(100.0, 50.1, 150.0)  # it would end past it
    assert budget_exhausted(151.0, 0.0, 150.0)  # already past
