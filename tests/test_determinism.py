"""jaxrl_cc.bench.determinism (experiments/determinism.py) on the CPU: two runs of one seed in fresh processes (default
flags; deterministic ops) agree bit for bit, and the comparison reports a real difference when there is one."""

import json
import shutil

import numpy as np

from jaxrl_cc.bench import determinism


def test_fresh_process_runs_agree_and_a_changed_state_is_reported(tmp_path):
    # A (default flags) and C (deterministic ops): the pair across flags; the same-flag pairs
    # (A-B, C-D) are compared by the same code
    # short evaluation periods (200 steps after the 256-step warm-up): the runs only need to be comparable
    argv = ["--preset", "cheap", "--num-seeds", "1", "--eval-every", "200", "--work-dir", str(tmp_path / "w"),
            "--out", str(tmp_path / "det.json"), "--runs", "A", "C"]
    args = determinism.Args(preset="cheap", num_seeds=1, eval_every=200, work_dir=str(tmp_path / "w"),
                            out=str(tmp_path / "det.json"), runs=("A", "C"))
    result = determinism.main(args, argv)
    assert all(r["status"] == "ok" for r in result["runs"].values()), result["runs"]
    assert set(result["runs"]) == {"A", "C"} and "A_vs_B_same_flags" not in result
    assert "C_vs_D_deterministic_ops_same_flags" not in result
    assert result["A_vs_C_deterministic_ops"]["identical"]
    assert result["A_vs_C_deterministic_ops"]["leaves"] > 20  # the whole state, not just the actor
    assert result["device"] and result["device"] == result["runs"]["C"]["device"]  # read from the runs
    assert result["runs"]["A"]["curve_eval_return"] == result["runs"]["C"]["curve_eval_return"]
    assert json.load(open(tmp_path / "det.json"))["total_env_steps_per_seed"] == result["total_env_steps_per_seed"]
    # a run trained with another seed differs, and the comparison names the leaves
    other = tmp_path / "w" / "other"
    determinism.train_child(determinism.Args(preset="cheap", num_seeds=1, eval_every=200, seed=1,
                                             child=str(other)))
    diff = determinism.compare_states(str(tmp_path / "w" / "A"), str(other))
    assert not diff["identical"] and diff["actor_params_max_abs_diff"] > 0
    assert any("actor_params" in d["leaf"] for d in diff["differing"])
    assert np.isfinite(diff["actor_params_max_abs_diff"])
    shutil.rmtree(tmp_path / "w")


def test_runs_are_validated(tmp_path):
    import pytest

    for runs in [("A", "E"), ("A", "A"), ()]:
        with pytest.raises(ValueError, match="runs must be distinct names out of A, B, C, D"):
            determinism.main(determinism.Args(runs=runs, out=str(tmp_path / "x.json")), [])
