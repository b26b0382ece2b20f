"""jaxrl_cc.bench.compile_time on the cheap task: the runner's start-up and each program's trace and
compile, timed apart (the fresh processes it starts on a GPU are the same calls)."""

import jax
import pytest

from jaxrl_cc.bench import compile_time


def test_start_up_and_per_program_times_on_point_mass(tmp_path):
    args = compile_time.Args(algos=["sac"], preset="cheap", num_seeds=2)
    spec = compile_time._spec("sac", args)
    # jax counts a miss only for a program it writes to the cache, and the suite writes only those that
    # compile in 0.5 s or more (conftest.py); here every program is written, however fast it compiles
    before = jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    try:
        start = compile_time.runner_start(spec)
    finally:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", before)
    assert start["compile_and_warmup_s"] > 0 and start["hits"] + start["misses"] >= 2  # chunk and evaluation at least
    programs = compile_time.programs(spec)
    assert set(programs) == {"init", "warmup", "chunk", "evaluation", "env_step", "env_step_eval"}
    for name, t in programs.items():
        assert t["lower_s"] > 0 and t["compile_s"] > 0, name


def test_an_unknown_algorithm_fails_before_any_process_starts(tmp_path):
    with pytest.raises(ValueError, match="nope"):
        compile_time.Args(algos=["nope"], out=str(tmp_path / "x.json")).validate()  # before it runs (cli.parse)


def test_to_goal_counts_from_the_launch_to_the_first_evaluation_at_the_goal():
    from jaxrl_cc.bench import to_goal

    summary = {"train_clock_start_unix": 1000.0 + 42.5, "curve_wall_s": [10.0, 60.0, 110.0],
               "curve_env_steps": [1, 2, 3], "curve_eval_return": [[100, 200], [4400, 4700], [4600, 4500]],
               "compile_and_warmup_s": 30.0, "final_eval_return_mean": 4550.0}
    t = to_goal.timings(summary, launched_unix=1000.0, ended_unix=1200.0, goal=4500.0)
    # the second evaluation's mean (4,550) is the first at the goal: 42.5 s to the training clock's zero + 60 s
    assert t["reached"] and t["from_start_s"] == 102.5 and t["env_steps_at_goal"] == 2 and t["mean_at_goal"] == 4550.0
    assert t["launch_to_training_s"] == 42.5 and t["process_s"] == 200.0
    missed = to_goal.timings(summary, 1000.0, 1200.0, goal=5000.0)
    assert not missed["reached"] and missed["from_start_s"] is None
    with pytest.raises(ValueError, match="--parts warm: allowed: some of cold, warm, warm only after cold"):
        to_goal.Args(parts=["warm"], out="/nonexistent/x.json").validate()
