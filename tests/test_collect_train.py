"""jaxrl_cc.bench.collect_train (experiments/collect_train.py): a train_* command's files become one benchmark record (host only)."""

import json
import tarfile

import numpy as np
import pytest

from jaxrl_cc.bench import collect_train


def _fake_files(tmp_path, rets):
    files = tmp_path / "files"
    run = tmp_path / "src" / "runs" / "compare" / "td3"
    run.mkdir(parents=True)
    files.mkdir()
    (run / "config.json").write_text(json.dumps({"packages": {"jax": "x"}, "algo": "td3"}))
    (run / "metrics.csv").write_text("program,eval_return\n")
    summary = {"device": "GPU-X", "curve_env_steps": [500_000, 1_100_000, 1_500_000],
               "curve_eval_return": rets, "curve_wall_s": [50.0, 100.0, 420.0],
               "compile_and_warmup_s": 80.0, "stopped_by": "time_budget"}
    (run / "summary.json").write_text(json.dumps(summary))
    (files / "train_td3_summary.json").write_text(json.dumps(summary))
    (files / "train_td3.log").write_text("log")
    (files / "gpu.txt").write_text("GPU 0: X")
    with tarfile.open(files / "study.tgz", "w:gz") as tar:
        tar.add(tmp_path / "src" / "runs", arcname="runs")
    return files


def test_goal_first_crossing_and_1m_point(tmp_path):
    rets = [[100.0] * 5, [4400.0, 4600, 4700, 4500, 4400], [4000.0] * 5]
    files = _fake_files(tmp_path, rets)
    r = collect_train.collect(files, "td3", "rec", "cmd", "note", tmp_path / "rec")
    on_disk = json.loads((tmp_path / "rec.json").read_text())
    assert on_disk["goal"] == r["goal"]
    first = r["goal"]["first_eval_reaching_it"]
    assert first["env_steps"] == 1_100_000 and first["mean"] == pytest.approx(4520.0)
    assert first["wall_s_with_compile"] == pytest.approx(180.0) and r["goal"]["met"]
    assert r["at_1M_env_steps"]["env_steps"] == 1_100_000  # the evaluation nearest to 1M
    assert "note" not in r["at_1M_env_steps"]  # 1.1M is within 10% of 1M
    far = collect_train.at_steps(np.array([2_048_000, 4_096_000]), np.ones((2, 3)), 1_000_000)
    assert far["env_steps"] == 2_048_000 and "2,048,000" in far["note"]
    assert r["final"]["mean"] == pytest.approx(4000.0) and r["best_mean_eval"]["env_steps"] == 1_100_000
    lo, hi = r["by_eval"][1]["ci95"]
    assert 4400 <= lo < 4520 < hi <= 4700
    assert {"summary.json", "metrics.csv", "config.json", "train.log", "gpu.txt"} <= set(r["files"])


def test_goal_reached_after_8_minutes_is_not_met(tmp_path):
    rets = [[100.0] * 5, [200.0] * 5, [4600.0] * 5]  # reached at 420 + 80 = 500 s > 480 s
    r = collect_train.collect(_fake_files(tmp_path, rets), "td3", "rec", "cmd", "", tmp_path / "rec")
    assert r["goal"]["first_eval_reaching_it"]["wall_s_with_compile"] == pytest.approx(500.0)
    assert not r["goal"]["met"]
    assert np.isnan(collect_train.mean_ci([1.0])[1])


def test_unknown_algo_names_the_choices(tmp_path):
    with pytest.raises(ValueError, match=r"--algo must be one of .*'sac'.*got 'dqn'"):
        collect_train.collect(tmp_path, "dqn", "rec", "cmd", "", tmp_path / "rec")
