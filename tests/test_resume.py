"""Exact resume (N + M steps == N+M steps, resumed part in a fresh process) and the NaN guard."""

import os
import shutil
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_cc.runs import checkpoint, policy_io, runner
from jaxrl_cc.training import loops
from jaxrl_cc.runs import folder as runs
from jaxrl_cc.algos import sac

# cheap presets with short evaluation periods: 200 steps off-policy (after 256 warm-up: 200 updates),
# 1024 for PPO (two iterations). TD3 evaluates in the loop, in periods of 160 steps (40 per env: two
# cohorts of 50-step episodes in flight), so that its resume also carries cohorts that are still
# running; it writes its checkpoints asynchronously (--async-checkpoint), and resumes from one of them.
TOTALS = {"sac": (456, 656), "td3": (576, 1056), "ppo": (1024, 2048)}
EXTRA = {"sac": dict(eval_every=200), "ppo": dict(eval_every=1024),
         "td3": dict(eval_in_loop=True, eval_every=160, async_checkpoint=True)}  # and saves in the background
PERIODS = {"sac": 2, "td3": 5, "ppo": 2}
PERIODS_AT_T1 = {"td3": 2, "ppo": 1}  # the checkpoint step written at t1

# Kills the process as it commits the checkpoint of step 2 (written, not yet renamed into place).
KILLED_CHILD = """
import os, sys, time
from orbax.checkpoint._src.path import atomicity
from jaxrl_cc.runs import runner
real = atomicity.AtomicRenameTemporaryPath.finalize
async def finalize(self, *args, **kwargs):
    if self.get_final().name == "2":
        open(sys.argv[1], "w").close()
        time.sleep(600)
    return await real(self, *args, **kwargs)
atomicity.AtomicRenameTemporaryPath.finalize = finalize
runner.run(algo="sac", preset="cheap", num_seeds=2, total_env_steps=656, eval_every=200, checkpoint_every=1,
           run_dir=sys.argv[2], quiet=True)
"""


def _killed_during_save(root) -> tuple[str, list[int], list[str]]:
    """A SAC run killed with SIGKILL while saving its final checkpoint (step 2): its folder, and the
    complete steps and other entries its checkpoint folder held right after."""
    run_dir, marker = str(root / "sac-killed"), str(root / "saving")
    proc = subprocess.Popen([sys.executable, "-c", KILLED_CHILD, marker, run_dir], stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    while not os.path.exists(marker) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    proc.kill()
    _, err = proc.communicate()
    assert os.path.exists(marker), err[-2000:]
    ck = os.path.join(run_dir, runs.CHECKPOINT)
    return run_dir, checkpoint.steps(ck), sorted(n for n in os.listdir(ck) if not n.isdigit())


def _from_step(full: str, part: str, step: int) -> None:
    """`part`: a copy of the run folder `full` as it stood once checkpoint step `step` was written."""
    shutil.copytree(full, part)
    os.remove(os.path.join(part, runs.SUMMARY))
    for later in checkpoint.steps(os.path.join(part, runs.CHECKPOINT)):
        if later > step:
            shutil.rmtree(os.path.join(part, runs.CHECKPOINT, str(later)))


@pytest.fixture(scope="module")
def resumed(tmp_path_factory):
    """For each algorithm, an uninterrupted run of t2 steps and a run resumed from t1 to t2 in one fresh
    process (all of them there: one interpreter start). SAC's is a run killed while saving its last
    checkpoint; TD3's and PPO's resume from the checkpoint their uninterrupted run wrote at t1 (kept:
    `keep_checkpoints`)."""
    root, out = tmp_path_factory.mktemp("resume"), {}
    for algo, (t1, t2) in TOTALS.items():
        full, part = str(root / f"{algo}-full"), str(root / f"{algo}-part")
        kw = dict(algo=algo, preset="cheap", num_seeds=2, quiet=True, **EXTRA.get(algo, {}))
        summary = runner.run(total_env_steps=t2, run_dir=full, checkpoint_every=1, keep_checkpoints=PERIODS[algo], **kw)
        if algo != "sac":
            _from_step(full, part, step=PERIODS_AT_T1[algo])
        out[algo] = (full, part, summary)
    # SAC's resumed run is one killed with SIGKILL while saving its final checkpoint (step 2): it
    # resumes from step 1, as a run of t1 steps would
    killed, steps, unfinished = _killed_during_save(root)
    out["killed"] = (killed, steps, unfinished)
    out["sac"] = (out["sac"][0], killed, out["sac"][2])
    parts = [(out[algo][1], TOTALS[algo][1]) for algo in TOTALS]
    code = "from jaxrl_cc.runs import runner\n" + "".join(
        f"runner.run(resume={part!r}, total_env_steps={total}, quiet=True)\n" for part, total in parts)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return out


def _same_state(a: str, b: str) -> None:
    *_, ts_a = policy_io.load_run(a)
    *_, ts_b = policy_io.load_run(b)
    paths = jax.tree_util.tree_flatten_with_path(ts_a)[0]
    for (path, x), y in zip(paths, jax.tree.leaves(ts_b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=jax.tree_util.keystr(path))


@pytest.mark.parametrize("algo", ["sac", "td3", "ppo"])
def test_resume_equals_uninterrupted_run(resumed, algo):
    full, part, summary = resumed[algo]
    periods = PERIODS[algo]
    # one trace per compiled function over the whole run, and nothing compiles in later chunks
    assert summary["traces"] == {"chunk": 1, "eval": 1}
    assert len(summary["compiles_per_loop_pass"]) == periods and not any(summary["compiles_per_loop_pass"][1:]), summary
    cache = runs.read_summary(part)["compile_cache"]
    assert cache["dir"] == jax.config.jax_compilation_cache_dir, cache
    _same_state(full, part)
    rows_full, rows_part = runs.read_metrics(full), runs.read_metrics(part)
    final_rows = 2 if EXTRA[algo].get("eval_in_loop") else 0  # the in-loop run's separate evaluation of its last parameters
    assert len(rows_full) == len(rows_part) == 2 * periods + final_rows
    for key in ("phase", "env_steps", "eval_env_steps", "eval_valid", "eval_return", "eval_length"):
        np.testing.assert_array_equal([r[key] for r in rows_full], [r[key] for r in rows_part], err_msg=key)
    assert runs.read_summary(part)["curve_env_steps"] == summary["curve_env_steps"]
    assert runs.read_summary(part)["final_eval_return"] == summary["final_eval_return"]
    assert summary["stopped_by"] == "total_env_steps"


def test_the_fresh_process_loads_programs_this_one_compiled(resumed):
    """The persistent compilation cache across processes: the resumed runs load programs the uninterrupted
    ones compiled (jax writes only programs that take 0.5 s or more to compile: conftest.py; a small
    program of one algorithm may compile faster on an idle host, so the three are counted together)."""
    hits = [runs.read_summary(resumed[algo][1])["compile_cache"]["hits"] for algo in TOTALS]
    assert sum(hits) >= 1, hits


def test_a_run_killed_while_saving_resumes_from_its_last_complete_checkpoint(resumed):
    """SIGKILL during the final save (step 2): step 1 is intact, the unfinished step is not taken for one,
    and the resumed run equals the uninterrupted one bit for bit."""
    (killed, steps, unfinished), (full, _, _) = resumed["killed"], resumed["sac"]
    assert steps == [1] and len(unfinished) == 1 and unfinished[0].startswith("2.orbax-checkpoint-tmp"), unfinished
    ck = os.path.join(killed, runs.CHECKPOINT)
    assert checkpoint.steps(ck)[-1] == 2 and checkpoint.load_meta(ck)["chunks_done"] == 2  # saved by the resume
    assert not [n for n in os.listdir(ck) if "tmp" in n]  # the killed save's folder was cleared
    _same_state(full, killed)
    rows_full, rows_killed = runs.read_metrics(full), runs.read_metrics(killed)
    for key in ("env_steps", "eval_return", "critic_loss"):
        np.testing.assert_array_equal([r[key] for r in rows_full], [r[key] for r in rows_killed], err_msg=key)


def test_in_loop_evaluation_through_the_runner(resumed):
    """TD3's run evaluates in the loop: each period's rows report the cohort begun two periods before
    (NaN and eval_valid 0 in the first), the final rows the last parameters; summary.json's curve and
    `runs.read_curves` give the points at the env steps of the parameters they scored."""
    full, _, summary = resumed["td3"]
    t2, warmup, period = TOTALS["td3"][1], 256, 160
    rows = runs.read_metrics(full)
    train = [r for r in rows if r["phase"] == runs.TRAIN]
    final = [r for r in rows if r["phase"] == runs.FINAL]
    assert summary["eval_in_loop"] and summary["evaluation_periods"] == 5
    assert [r["eval_valid"] for r in train[::2]] == [0.0, 1.0, 1.0, 1.0, 1.0]
    assert all(np.isnan(r["eval_return"]) for r in train[:2])
    # a cohort begins at the start of period c - 1 and reports at the end of period c
    assert [r["eval_env_steps"] for r in train[2::2]] == [warmup + c * period for c in range(4)]
    assert [r["env_steps"] for r in train[::2]] == [warmup + (c + 1) * period for c in range(5)]
    assert len(final) == 2 and all(r["env_steps"] == r["eval_env_steps"] == t2 for r in final)
    assert all(np.isnan(r["critic_loss"]) for r in final)  # no training metrics in the final rows
    assert summary["curve_env_steps"] == [warmup + c * period for c in range(4)] + [t2]
    assert summary["final_eval_return"] == [r["eval_return"] for r in final]
    assert len(summary["curve_wall_s"]) == len(summary["curve_env_steps"])
    curves = runs.read_curves(full)
    assert curves["env_steps"] == summary["curve_env_steps"]
    np.testing.assert_array_equal(curves["eval_return"], summary["curve_eval_return"])


def test_stop_at_return_ends_the_run_at_the_first_evaluation_that_reaches_it(tmp_path, resumed):
    """The same cheap SAC programs as the resume test (compiled once): a target every policy already
    beats stops after one evaluation; one no policy can reach leaves the run to its step count."""
    t1, t2 = TOTALS["sac"]
    hook_ends = []

    def on_compiled():  # called once, compiled: the training clock starts after it returns
        time.sleep(0.5)
        hook_ends.append(time.perf_counter())

    low = runner.run(algo="sac", preset="cheap", num_seeds=2, total_env_steps=t2, run_dir=str(tmp_path / "low"),
                     eval_every=EXTRA["sac"]["eval_every"], quiet=True, stop_at_return=-1e9, checkpoint=False,
                     on_compiled=on_compiled)
    returned = time.perf_counter()
    assert low["stopped_by"] == "return" and len(low["curve_env_steps"]) == 1 and low["stop_at_return"] == -1e9
    assert len(hook_ends) == 1 and low["wall_s_after_compile"] <= returned - hook_ends[0]
    full = resumed["sac"][2]  # no stop rule: the whole schedule
    assert full["stopped_by"] == "total_env_steps" and len(full["curve_env_steps"]) == 2
    assert full["curve_eval_return"][0] == low["curve_eval_return"][0]  # the stop changes nothing before it
    for bad in (float("nan"), float("inf"), True, "4500"):
        with pytest.raises(ValueError, match=r"stop_at_return=.* is invalid; allowed: a finite number or None"):
            runner.run(algo="sac", preset="cheap", run_dir=str(tmp_path / "bad"), quiet=True, stop_at_return=bad)
    for bad in (0, -1.0, float("nan"), float("inf"), True, "600"):
        with pytest.raises(ValueError, match=r"stop_at_wall_s=.* is invalid; allowed: a positive finite number of seconds"):
            runner.run(algo="sac", preset="cheap", run_dir=str(tmp_path / "bad"), quiet=True, stop_at_wall_s=bad)
        with pytest.raises(ValueError, match=r"time_budget_s=.* is invalid; allowed: a positive finite number of seconds"):
            runner.run(algo="sac", preset="cheap", run_dir=str(tmp_path / "bad"), quiet=True, time_budget_s=bad)


def test_nan_stops_the_run_naming_step_and_component_and_keeps_last_checkpoint(tmp_path, monkeypatch):
    real_update = sac.update

    def poisoned(state, batch, key, config):  # NaN critic loss once the first period (200 updates) is done
        state, metrics = real_update(state, batch, key, config)
        metrics["critic_loss"] = jnp.where(state.step > 200, jnp.nan, metrics["critic_loss"])
        return state, metrics

    monkeypatch.setattr(sac, "update", poisoned)
    run_dir = str(tmp_path / "nan")
    with pytest.raises(loops.NonFiniteError, match=r"non-finite critic_loss at env step 656 in seed=0"):
        runner.run(algo="sac", preset="cheap", total_env_steps=856, eval_every=200, run_dir=run_dir, quiet=True,
                   checkpoint_every=1)
    meta = checkpoint.load_meta(os.path.join(run_dir, "checkpoint"))
    assert meta["chunks_done"] == 1  # the good state after the first period, not the poisoned one


def test_restore_into_another_architecture_names_the_leaf(tmp_path):
    from jaxrl_cc.envs.point_mass import PointMass
    from jaxrl_cc.training.train import OffPolicyTrainConfig, make_train

    tc = OffPolicyTrainConfig(total_env_steps=400, num_envs=2, updates_per_step=1, batch_size=8, buffer_size=64,
                     learning_starts=16, eval_every=64, num_eval_episodes=1, eval_steps=5)
    tr = make_train(sac, PointMass())
    small = tr.init(jax.random.PRNGKey(0), sac.Config(hidden_sizes=(8,)), tc)
    big = tr.init(jax.random.PRNGKey(0), sac.Config(hidden_sizes=(16,)), tc)
    checkpoint.save(str(tmp_path / "ck"), small)
    with pytest.raises(checkpoint.CheckpointError, match=r"leaf .*actor_params.* has shape \(8,\) but the target expects \(16,\)"):
        checkpoint.restore(str(tmp_path / "ck"), big)
    restored = checkpoint.restore(str(tmp_path / "ck"), small)
    for a, b in zip(jax.tree.leaves(restored), jax.tree.leaves(small)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
