"""jaxrl_cc.bench.soak (experiments/soak.py)'s throughput bookkeeping against hand-computed values."""

import os

import pytest

from jaxrl_cc import cli
from jaxrl_cc.runs import checkpoint
from jaxrl_cc.bench import soak


def _rows(steps, train_s, n):
    return [{"env_steps": str(s), "train_s": str(t), "wall_s": str(t + 1)} for s, t in zip(steps, train_s)
            for _ in range(n)]


def test_chunk_throughput_per_chunk_over_all_programs():
    # 2 programs, chunks of 100 env steps each per program, after a 50-step warm-up
    rows = _rows([150, 250, 350], [1.0, 3.0, 4.0], n=2)
    chunks = soak.chunk_throughput(rows, 2)
    assert [c["env_steps"] for c in chunks] == [150, 250, 350]
    assert [c["env_steps_per_s"] for c in chunks] == [200.0, 100.0, 200.0]


def test_slowdown_is_last_third_over_first_third():
    chunks = [{"env_steps_per_s": v} for v in (100, 100, 90, 90, 50, 50)]
    assert soak.slowdown(chunks) == 0.5
    assert soak.slowdown(chunks[:2]) is None


def _args(tmp_path, **kw):
    return soak.Args(**{"preset": "cheap", "num_seeds": 2, "num_envs": None, "batch_size": None, "buffer_size": None,
                        "eval_every": None, "total_env_steps": 10**9, "budget_s": 2.0, "sample_s": 0.02,
                        "write_every": 1, "run_dir": str(tmp_path / "run"), "out": str(tmp_path / "soak.json"), **kw})


def test_soak_json_is_written_while_the_run_goes_and_a_failure_is_recorded(tmp_path, monkeypatch):
    import json
    import time

    seen = []

    def fake_run(**kw):  # stands in for a long run: the sampler must have written the JSON meanwhile
        time.sleep(0.5)
        seen.append(json.load(open(tmp_path / "soak.json")))
        raise FloatingPointError("non-finite critic_loss at env step 1234 in seed=1")

    monkeypatch.setattr(soak.runner, "run", fake_run)
    with pytest.raises(cli.Failed, match=r"the soak failed \(FloatingPointError: non-finite .* env step 1234.*recorded in"):
        soak.main(_args(tmp_path))  # a failed soak is recorded, and its command exits 1
    assert seen and seen[0]["status"] == "running" and seen[0]["failure"] is None
    out = json.load(open(tmp_path / "soak.json"))
    assert out["status"] == "failed" and out["failure"]["type"] == "FloatingPointError"
    assert "env step 1234" in out["failure"]["message"]
    on_disk = out
    assert on_disk["status"] == "failed" and len(on_disk["memory_samples"]) >= len(seen[0]["memory_samples"]) >= 1
    assert not os.path.exists(str(tmp_path / "soak.json") + ".tmp")


@pytest.mark.slow  # a real soak on PointMass in two parts (~17 s on a 2-core CPU): the GPU soak's harness
def test_a_resumed_soak_continues_the_run_and_its_throughput_series(tmp_path):
    # part one, a cheap soak end to end, ends by its step count (3 chunks of 256 after the warm-up,
    # however slow the machine), part two by the clock
    first = soak.main(_args(tmp_path, write_every=10**6, eval_every=256, total_env_steps=1024, budget_s=60.0,
                            out=str(tmp_path / "a.json")))
    assert first["status"] == "finished" and first["failure"] is None and len(first["chunks"]) == 3
    assert first["summary"]["stopped_by"] == "total_env_steps" and first["summary"]["traces"]["chunk"] == 1
    assert first["wall_s_total"] >= first["summary"]["train_s"]
    until = first["chunks"][-1]["wall_s"] + 1e-3  # the soak's clock goes on: one more chunk reaches it
    second = soak.main(_args(tmp_path, write_every=10**6, budget_s=60.0, until_wall_s=until, resume=True,
                             num_seeds=5, out=str(tmp_path / "b.json")))
    assert second["status"] == "finished" and second["failure"] is None
    k = second["resumed_after_chunks"]
    assert k == len(first["chunks"]) and len(second["chunks"]) == k + 1
    assert second["summary"]["stopped_by"] == "wall" and second["chunks"][-1]["wall_s"] >= until
    # the final checkpoint's clock is the run's (part one's time counted once), for a third part
    meta = checkpoint.load_meta(str(tmp_path / "run" / "checkpoint"))
    assert second["chunks"][-1]["wall_s"] <= meta["wall_s"] < second["chunks"][-1]["wall_s"] + first["chunks"][-1]["wall_s"]
    assert second["chunks"][:k] == first["chunks"]  # part one's chunks, then the resumed part's
    steps = [c["env_steps"] for c in second["chunks"]]
    assert steps == sorted(set(steps)) and steps[k] - steps[k - 1] == steps[1] - steps[0]  # same chunk size
    assert second["config"]["labels"] == first["config"]["labels"]  # the saved run's size, not num_seeds=5
    assert second["summary"]["traces"]["chunk"] == 1
    # a last part run with checkpoint=False trains on and leaves the run's checkpoint as it was
    until3 = second["chunks"][-1]["wall_s"] + 1e-3
    third = soak.main(_args(tmp_path, write_every=10**6, budget_s=60.0, until_wall_s=until3, resume=True,
                            checkpoint=False, out=str(tmp_path / "c.json")))
    assert third["status"] == "finished" and len(third["chunks"]) == len(second["chunks"]) + 1
    assert checkpoint.load_meta(str(tmp_path / "run" / "checkpoint")) == meta


def test_resuming_a_soak_without_a_checkpoint_is_bad_input_and_writes_nothing(tmp_path):
    (tmp_path / "run").mkdir()
    with pytest.raises(FileNotFoundError, match="not a run folder"):  # exit 2 (jaxrl_cc.cli), before the run starts
        soak.main(_args(tmp_path, resume=True))
    assert not os.path.exists(tmp_path / "soak.json")


def test_first_and_last_minute_ratio_by_hand():
    # values sampled each 10 s from t=5 (compile until 5 s): the first minute 5..65 s holds 1, 2, ..., 7 (median 4),
    # the last minute (of a run ending at 185 s) 125..185 s holds 13..19 (median 16)
    points = [(5.0 + 10 * i, float(i + 1)) for i in range(19)]
    assert soak.first_last_window(points, start_s=5.0) == 4.0
    assert soak.first_last_window(points, start_s=0.0) == 4.0  # the window starts at the first point
    assert soak.first_last_window(points[:10], start_s=5.0) is None  # 90 s: the minutes would overlap
    assert soak.first_last_window([(1.0, 9.0), *points], start_s=5.0) == 4.0  # a sample while compiling is left out


@pytest.mark.slow
def test_ten_minute_cpu_soak_keeps_memory_and_throughput_flat(tmp_path):
    """The cheap preset trained for 10 minutes on the CPU: its resident memory in the last minute agrees with
    the first within 5%, and its throughput is not 5% lower (a shared host's other work moves it either
    way; a leak or a loop that slows down lowers it)."""
    import json
    import subprocess
    import sys

    out, run_dir = str(tmp_path / "soak.json"), str(tmp_path / "run")
    cmd = [sys.executable, "-m", "jaxrl_cc.bench", "soak", "--preset", "cheap", "--num-seeds", "2", "--num-envs", "None",
           "--batch-size", "None", "--buffer-size", "None", "--eval-every", "20000", "--budget-s", "600",
           "--sample-s", "1", "--run-dir", run_dir, "--out", out]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.load(open(out))
    assert abs(result["rss_last_over_first_minute"] - 1) <= 0.05, result["rss_last_over_first_minute"]
    assert result["throughput_last_over_first_minute"] >= 0.95, result["throughput_last_over_first_minute"]
