"""experiments/run.py end to end: the tiny Walker2d preset, the cheap task, and clear errors."""

import csv
import importlib.util
import json
import os
import subprocess
import sys

import pytest

from jaxrl_cc import cli
from jaxrl_cc.runs import programs

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# experiments/run.py, imported from its file (experiments/ is no package)
_spec = importlib.util.spec_from_file_location("experiments_run", os.path.join(ROOT, "experiments", "run.py"))
run = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(run)


def test_tiny_walker2d_run_resolves_writes_its_config_and_lowers(tmp_path):
    """The tiny Walker2d run as the CLI parses it, without training: the plan, the config.json it
    writes (read back), and its training chunk traced (lowered, not compiled) with the exact physics.
    (The evaluation program's single trace is checked on every algorithm in tests/test_resume.py.)"""
    import jax
    import tyro

    from jaxrl_cc.runs import folder as runs, runner
    from jaxrl_cc.runs.spec import RunSpec

    spec = tyro.cli(RunSpec, args=["--algo", "sac", "--preset", "tiny", "--num-seeds", "2", "--run-dir", str(tmp_path)])
    plan = runner.resolve(spec.validate())
    runs.write_config(plan.run_dir, plan.resolved)
    cfg = runs.read_config(str(tmp_path))
    assert cfg["env"] == "walker2d" and cfg["env_options"] == {"physics_precision": "highest"}
    assert cfg["labels"] == ["seed=0", "seed=1"] and cfg["train_config"]["num_envs"] == 8
    assert cfg["args"]["algo"] == "sac" and cfg["args"]["num_seeds"] == 2 and cfg["algo_config"]["hidden_sizes"] == [64, 64]
    assert cfg["schedule"]["total_env_steps"] == plan.schedule["total_env_steps"] > 0
    init, _, chunk, _, _, traces = programs._jitted(plan)
    ts = jax.eval_shape(init, plan.keys, plan.configs)
    chunk_text = chunk.lower(ts, plan.configs, plan.keys).as_text()
    assert traces == {"chunk": 1, "eval": 0}
    assert "precision = [HIGHEST, HIGHEST]" in chunk_text  # the physics inside the training chunk


@pytest.mark.slow
def test_tiny_preset_sac_on_walker2d(tmp_path):
    out = tmp_path / "sac"
    summary = run.main(["--algo", "sac", "--preset", "tiny", "--num-seeds", "2", "--run-dir", str(out)])
    for name in ("config.json", "metrics.csv", "learning_curve.png", "summary.json", "checkpoint/2/meta/metadata"):
        assert (out / name).exists(), name
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert {r["program"] for r in rows} == {"seed=0", "seed=1"}
    assert all(float(r["env_steps"]) > 0 for r in rows)
    assert summary["env"] == "walker2d" and len(summary["final_eval_return"]) == 2
    assert json.load(open(out / "config.json"))["train_config"]["num_envs"] == 8


def test_cheap_preset_with_sweep(tmp_path):
    out = tmp_path / "td3"
    summary = run.main(["--algo", "td3", "--preset", "cheap", "--sweep", "actor_lr=1e-3,3e-4", "--total-env-steps", "656",
                        "--eval-every", "200", "--run-dir", str(out), "--no-checkpoint"])
    assert summary["programs"] == ["seed=0,actor_lr=0.001", "seed=0,actor_lr=0.0003"]
    assert json.load(open(out / "config.json"))["sweep_values"] == [0.001, 0.0003]


def test_ddpg_resolves_to_td3_with_its_fixes_off(tmp_path):
    """DDPG trains through the same programs as TD3 (tests/test_ablation.py runs it): its written config."""
    import tyro

    from jaxrl_cc.runs import folder as runs, runner
    from jaxrl_cc.runs.spec import RunSpec

    spec = tyro.cli(RunSpec, args=["--algo", "ddpg", "--preset", "cheap", "--sweep", "actor_lr=1e-3,3e-4",
                                   "--run-dir", str(tmp_path)])
    plan = runner.resolve(spec.validate())
    runs.write_config(plan.run_dir, plan.resolved)
    cfg = runs.read_config(str(tmp_path))["algo_config"]
    assert (cfg["twin_critics"], cfg["policy_delay"], cfg["target_noise"]) == (False, 1, 0.0)
    assert plan.resolved["labels"] == ["seed=0,actor_lr=0.001", "seed=0,actor_lr=0.0003"]


BAD_ARGUMENTS = [
    (["--algo", "ppo9"], "ppo9"),
    (["--set", "nonsense=3"], "allowed: "),
    (["--num-envs", "0", "--preset", "cheap"], "num_envs"),
]


@pytest.mark.parametrize("argv, pattern", BAD_ARGUMENTS)
def test_bad_arguments_give_clear_errors(argv, pattern, capsys):
    # the entry point's own path (jaxrl_cc.cli.run), in this process; the next test runs the script
    assert cli.run(run.main, argv) == cli.BAD_INPUT
    err = capsys.readouterr().err
    assert err.startswith("error: ") and pattern in err and "Traceback" not in err and err.count("\n") == 1


def test_the_script_exits_2_with_one_line_and_no_traceback():
    argv, pattern = BAD_ARGUMENTS[0]
    proc = subprocess.run([sys.executable, os.path.join(ROOT, "experiments", "run.py"), *argv],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and pattern in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


def test_time_budget_stops_before_an_evaluation_period_that_would_overrun():
    from jaxrl_cc.runs.outputs import budget_exhausted

    assert not budget_exhausted(100.0, 50.0, None)  # no budget
    assert not budget_exhausted(100.0, 50.0, 150.0)  # the next period ends exactly at the budget
    assert budget_exhausted(100.0, 50.1, 150.0)  # it would end past it
    assert budget_exhausted(151.0, 0.0, 150.0)  # already past
