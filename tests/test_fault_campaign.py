"""The fault campaign: a run killed with SIGKILL at any moment resumes to the bits of the run never killed.

`experiments/run.py` runs in fresh processes, each killed at one of `jaxrl_cc.common.fault`'s points
(`JAXRL_CC_FAULT`): while compiling, during a training chunk, in the middle of a checkpoint save,
between metrics.csv's write and its rename, and between summary.json's write and its rename. After
every kill each file of the run folder must be readable, and `--resume` continues; the end state
(every leaf of the last checkpoint), metrics.csv (but its clocks) and summary.json's returns must
equal those of the same command run once without a kill.

    pytest tests/test_fault_campaign.py -m slow     # SAC and PPO, five random moments each

The default suite runs a short campaign (SAC, one kill).
"""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys

import jax
import numpy as np
import pytest

from jaxrl_cc.common import fault
from jaxrl_cc.runs import checkpoint, folder as runs, policy_io

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RUN = [sys.executable, os.path.join(ROOT, "experiments", "run.py")]
CLOCKS = ("wall_s", "train_s")  # metrics.csv's columns that differ between any two runs
SAC = ["--algo", "sac", "--preset", "cheap", "--num-seeds", "2", "--eval-every", "200", "--checkpoint-every", "1",
       "--quiet"]
PPO = ["--algo", "ppo", "--preset", "cheap", "--num-seeds", "2", "--checkpoint-every", "1", "--quiet"]


def _run(argv: list[str], faulty: str | None = None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != fault.VARIABLE}
    if faulty:
        env[fault.VARIABLE] = faulty
    return subprocess.run(RUN + argv, env=env, capture_output=True, text=True, timeout=600)


def _readable(run_dir: str) -> None:
    """Every file the run folder holds is whole: config.json, metrics.csv, summary.json, each checkpoint's meta."""
    assert "run_id" in runs.read_config(run_dir)
    if os.path.exists(runs.path(run_dir, runs.METRICS)):
        rows = runs.read_metrics(run_dir)
        assert rows and all(len(r) == len(rows[0]) for r in rows)
    if os.path.exists(runs.path(run_dir, runs.SUMMARY)):
        with open(runs.path(run_dir, runs.SUMMARY)) as f:
            json.load(f)
    ck = runs.path(run_dir, runs.CHECKPOINT)
    for step in checkpoint.steps(ck):
        assert checkpoint.load_meta(ck, step)["chunks_done"] == step


def campaign(tmp_path, argv: list[str], kills: list[str]) -> tuple[str, str, list[str]]:
    """The run of `argv` once straight, and once killed at each of `kills` in turn (each a JAXRL_CC_FAULT
    value; every kill but the first during a `--resume`), then resumed to its end. Returns both folders
    and, for each kill, the stderr tail of a process that was not killed (empty when all were)."""
    full, killed = str(tmp_path / "full"), str(tmp_path / "killed")
    proc = _run(argv + ["--run-dir", full])
    assert proc.returncode == 0, proc.stderr[-2000:]
    missed = []
    for i, fault_at in enumerate(kills):
        proc = _run(argv + ["--run-dir", killed] if i == 0 else ["--resume", killed, "--quiet"], fault_at)
        if proc.returncode != -9:
            missed.append(f"{fault_at}: exit {proc.returncode}: {proc.stderr[-1500:]}")
        _readable(killed)
    proc = _run(["--resume", killed, "--quiet"])
    assert proc.returncode == 0, proc.stderr[-2000:]
    _readable(killed)
    return full, killed, missed


def same_end(full: str, killed: str) -> None:
    *_, ts_a = policy_io.load_run(full)
    *_, ts_b = policy_io.load_run(killed)
    for (path, x), y in zip(jax.tree_util.tree_flatten_with_path(ts_a)[0], jax.tree.leaves(ts_b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=jax.tree_util.keystr(path))
    a, b = runs.read_metrics(full), runs.read_metrics(killed)
    assert len(a) == len(b)
    for ra, rb in zip(a, b):
        for k in ra:
            if k not in CLOCKS:
                np.testing.assert_equal(ra[k], rb[k], err_msg=k)
    sa, sb = runs.read_summary(full), runs.read_summary(killed)
    for k in ("final_eval_return", "curve_env_steps", "curve_eval_return", "env_steps_per_program", "stopped_by"):
        assert sa[k] == sb[k], k
    assert sorted(os.listdir(full)) == sorted(os.listdir(killed))  # no temporary file left behind


def test_short_campaign_killed_writing_metrics(tmp_path):
    """SAC, two periods, the same programs as tests/test_resume.py's (compiled once per session): killed
    between metrics.csv's second write and its rename, period 2's checkpoint not yet saved; resumed in
    this process from period 1's, it ends in the bits of the run never killed (trained here too)."""
    from jaxrl_cc.runs import runner

    kw = dict(algo="sac", preset="cheap", num_seeds=2, eval_every=200, checkpoint_every=1, total_env_steps=656,
              quiet=True)
    full, killed = str(tmp_path / "full"), str(tmp_path / "killed")
    runner.run(run_dir=full, **kw)
    proc = _run(SAC + ["--total-env-steps", "656", "--run-dir", killed], "metrics:2")
    assert proc.returncode == -9, proc.stderr[-2000:]
    _readable(killed)
    assert [n for n in os.listdir(killed) if n.startswith(".metrics.csv.tmp-")]  # the write it was killed in
    assert len(runs.read_metrics(killed)) == 2 and checkpoint.steps(runs.path(killed, runs.CHECKPOINT)) == [1]
    runner.run(resume=killed, quiet=True)
    same_end(full, killed)


def _moments(rng: random.Random, periods: int) -> list[str]:
    """Five kills at random moments: into the compile, a chunk, a checkpoint save, a metrics write, the summary.

    Each process resumes where the last left off; a chunk kill at period k leaves periods k.. to the next."""
    k = rng.randint(2, periods - 1)  # killed in period k's chunk: k - 1 periods checkpointed
    return [f"compile:1:{rng.uniform(0.0, 0.5):.3f}", f"chunk:{k}", f"checkpoint:1:{rng.uniform(0.0, 0.05):.3f}",
            "metrics:1", "summary:1"]


@pytest.mark.slow
@pytest.mark.parametrize("algo, argv, periods", [("sac", SAC + ["--total-env-steps", "1256"], 5), ("ppo", PPO, 4)])
def test_campaign_five_random_moments(tmp_path, algo, argv, periods):
    kills = _moments(random.Random(algo), periods)
    full, killed, missed = campaign(tmp_path, argv, kills)
    assert not missed, (kills, missed)
    same_end(full, killed)


def test_a_signal_is_caught_until_the_loop_can_save(tmp_path):
    """`interrupts.Watch` records the first signal instead of raising, and gives the handlers back."""
    import signal

    from jaxrl_cc.runs import interrupts

    before = signal.getsignal(signal.SIGUSR1)
    seen = []
    with interrupts.Watch(seen.append) as watch:
        os.kill(os.getpid(), signal.SIGUSR1)
        assert watch.signum == signal.SIGUSR1 and "SIGUSR1: finishing the current chunk" in seen[0]
    assert signal.getsignal(signal.SIGUSR1) is before
    err = interrupts.RunInterrupted(signal.SIGTERM, "runs/x", 1234, saved=True)
    assert err.exit_code == 143 and str(err) == ("SIGTERM at env step 1234 (saved); resume with: "
                                                 "python experiments/run.py --resume runs/x")


@pytest.mark.slow
@pytest.mark.parametrize("signame, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_signal_saves_and_the_run_resumes_to_the_same_bits(tmp_path, signame, code):
    """run.py stopped by Ctrl-C (SIGINT) or a scheduler's SIGTERM while training: one line, exit 128 + N, a
    checkpoint of the periods done; `--resume` ends in the bits of the run never stopped."""
    import signal
    import time

    argv = SAC + ["--total-env-steps", "40256", "--checkpoint-every", "1000"]  # 200 periods; no periodic save
    full, stopped = str(tmp_path / "full"), str(tmp_path / "stopped")
    assert _run(argv + ["--run-dir", full]).returncode == 0
    env = {k: v for k, v in os.environ.items() if k != fault.VARIABLE}
    proc = subprocess.Popen(RUN + argv + ["--run-dir", stopped], env=env, stderr=subprocess.PIPE, text=True)
    metrics = runs.path(stopped, runs.METRICS)
    deadline = time.time() + 300
    while not os.path.exists(metrics) and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(getattr(signal, signame))
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == code, err[-2000:]
    assert f"interrupted: {signame} at env step" in err and f"--resume {stopped}" in err, err[-2000:]
    done = checkpoint.load_meta(runs.path(stopped, runs.CHECKPOINT))["chunks_done"]
    assert 1 <= done < 200 and not os.path.exists(runs.path(stopped, runs.SUMMARY))
    proc = _run(["--resume", stopped, "--quiet"])
    assert proc.returncode == 0, proc.stderr[-2000:]
    same_end(full, stopped)
