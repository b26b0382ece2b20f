"""jaxrl_cc.bench.compile_time on the cheap task: the runner's start-up and each program's trace and
compile, timed apart (the fresh processes it starts on a GPU are the same calls)."""

import pytest

from jaxrl_cc.bench import compile_time


def test_start_up_and_per_program_times_on_point_mass(tmp_path):
    args = compile_time.Args(algos=["sac"], preset="cheap", num_seeds=2)
    spec = compile_time._spec("sac", args)
    start = compile_time.runner_start(spec)
    assert start["compile_and_warmup_s"] > 0 and start["hits"] + start["misses"] >= 2  # chunk and evaluation at least
    programs = compile_time.programs(spec)
    assert set(programs) == {"init", "warmup", "chunk", "evaluation", "env_step", "env_step_eval"}
    for name, t in programs.items():
        assert t["lower_s"] > 0 and t["compile_s"] > 0, name


def test_an_unknown_algorithm_fails_before_any_process_starts(tmp_path):
    with pytest.raises(ValueError, match="nope"):
        compile_time.main(compile_time.Args(algos=["nope"], out=str(tmp_path / "x.json")), [])
