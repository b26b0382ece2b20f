"""jaxrl_cc.bench.env_throughput (experiments/bench_env.py)'s per-batch step count (pure bookkeeping, nothing compiled)."""

from jaxrl_cc.bench import env_throughput as bench_env


def test_steps_per_call_cap_batch_times_steps():
    args = bench_env.Args(steps=100, transitions_per_call=409_600, min_steps=10)
    assert [bench_env.steps_for(args, b) for b in (1024, 4096, 16384, 65536)] == [100, 100, 25, 10]
    assert bench_env.steps_for(bench_env.Args(steps=5, min_steps=1), 8) == 5
    assert bench_env.steps_for(bench_env.Args(steps=3, min_steps=10), 4) == 3  # --steps is the upper bound
