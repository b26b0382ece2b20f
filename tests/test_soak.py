"""experiments/soak.py's throughput bookkeeping against hand-computed values."""

import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "experiments"))
import soak  # noqa: E402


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
