"""jaxrl_cc.bench.determinism (experiments/determinism.py) on the CPU: two runs of one seed agree bit for bit, and
the comparison reports a real difference when there is one.

The harness (runs C and D, their flags and caches, the leaf-by-leaf comparison, the record) is checked with
both runs trained in pytest's process; the same check with each run in a fresh process, as on the GPU, is
marked slow. That a fresh process reproduces a run bit for bit is also checked by tests/test_resume.py
(a run resumed in a fresh process equals the uninterrupted one).
"""

import json
import shutil
import subprocess
import types

import jax
import pytest
import tyro

from jaxrl_cc.runs import checkpoint, folder as runs, policy_io
from jaxrl_cc.bench import determinism

# C and D (both with deterministic ops, the flags the GPU comparison adds); the pairs across flags (A-C) are
# compared by the same code. Short evaluation periods (200 steps after the 256-step warm-up): the runs only
# need to be comparable.
RUNS = ("C", "D")


def _args(tmp_path) -> tuple[determinism.Args, list[str]]:
    argv = ["--preset", "cheap", "--num-seeds", "1", "--eval-every", "200", "--work-dir", str(tmp_path / "w"),
            "--out", str(tmp_path / "det.json"), "--runs", *RUNS]
    return tyro.cli(determinism.Args, args=argv), argv


def _check(result: dict, tmp_path) -> None:
    """What `determinism.main` returned and wrote for C and D, and a differing state reported leaf by leaf."""
    assert all(r["status"] == "ok" for r in result["runs"].values()), result["runs"]
    assert set(result["runs"]) == {"C", "D"} and "A_vs_B_same_flags" not in result
    assert "A_vs_C_deterministic_ops" not in result
    assert result["C_vs_D_deterministic_ops_same_flags"]["identical"]
    assert result["C_vs_D_deterministic_ops_same_flags"]["leaves"] > 20  # the whole state, not just the actor
    assert result["device"] and result["device"] == result["runs"]["D"]["device"]  # read from the runs
    assert result["runs"]["C"]["curve_eval_return"] == result["runs"]["D"]["curve_eval_return"]
    assert json.load(open(tmp_path / "det.json"))["total_env_steps_per_seed"] == result["total_env_steps_per_seed"]
    # a state that differs (C's checkpoint with its actor moved by 1e-3): the comparison names the leaves
    other = tmp_path / "w" / "other"
    shutil.copytree(tmp_path / "w" / "C", other)
    ck = str(other / runs.CHECKPOINT)
    step = checkpoint.steps(ck)[-1]
    *_, template = policy_io.load_run(str(other))
    ts, eval_key = checkpoint.restore_train_state(ck, template, step)
    agent = ts.agent.replace(actor_params=jax.tree.map(lambda x: x + 1e-3, ts.agent.actor_params))
    checkpoint.save_train_state(ck, ts.replace(agent=agent), eval_key, meta=checkpoint.load_meta(ck, step), step=step)
    diff = determinism.compare_states(str(tmp_path / "w" / "C"), str(other))
    assert not diff["identical"] and diff["actor_params_max_abs_diff"] == pytest.approx(1e-3, rel=1e-2)
    assert diff["differing"] and all("actor_params" in d["leaf"] for d in diff["differing"])
    assert diff["differing_leaves"] == len(jax.tree.leaves(agent.actor_params))
    shutil.rmtree(tmp_path / "w")


def test_runs_agree_and_a_changed_state_is_reported(tmp_path, monkeypatch):
    """Each run's command is trained here instead of in a fresh process: the harness as the GPU runs it."""
    launched = []

    def in_process(cmd, env, **kwargs):
        launched.append((cmd, env))
        child_argv = cmd[cmd.index("determinism") + 1:]  # bench_command("determinism"), then the run's arguments
        determinism.train_child(tyro.cli(determinism.Args, args=child_argv))
        return subprocess.CompletedProcess(cmd, 0, "", "")

    monkeypatch.setattr(determinism, "subprocess", types.SimpleNamespace(run=in_process))
    args, argv = _args(tmp_path)
    _check(determinism.main(args, argv), tmp_path)
    (cmd_c, env_c), (cmd_d, env_d) = launched
    assert cmd_c[-2:] == ["--child", str(tmp_path / "w" / "C")] and cmd_d[-1] == str(tmp_path / "w" / "D")
    for env in (env_c, env_d):  # deterministic ops added to this process's flags, and one cache for both runs
        assert env["XLA_FLAGS"].endswith(determinism.DETERMINISTIC_FLAG)
    suite_cache = jax.config.jax_compilation_cache_dir
    assert env_c["JAX_COMPILATION_CACHE_DIR"] == env_d["JAX_COMPILATION_CACHE_DIR"] != suite_cache


@pytest.mark.slow  # two training processes on PointMass (~20 s on a 2-core CPU): the GPU comparison as it runs
def test_fresh_process_runs_agree_and_a_changed_state_is_reported(tmp_path):
    # the second fresh process finds the first one's programs in the runs' compilation cache (same flags,
    # same programs), so the pair costs one compile
    args, argv = _args(tmp_path)
    _check(determinism.main(args, argv), tmp_path)


def test_runs_are_validated(tmp_path):
    for runs in [("A", "E"), ("A", "A"), ()]:
        with pytest.raises(ValueError, match=r"runs=.* is invalid; allowed: distinct names out of A, B, C, D"):
            determinism.Args(runs=runs, out=str(tmp_path / "x.json")).validate()  # before it runs (cli.parse)
