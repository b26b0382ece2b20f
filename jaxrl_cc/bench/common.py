"""What the benchmarks share: compiling several programs at once, timing them, a batched env loop."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import jax
import numpy as np


def compile_all(jobs: dict, workers: int) -> dict:
    """Compile `{name: (fn, arg_specs)}` in `workers` threads (XLA compiles outside the GIL).

    Returns `{name: (executable, compile_s)}`; with several workers each compile_s is that
    program's wall-clock while sharing the host's cores with the others.
    """

    def one(item):
        name, (fn, specs) = item
        t0 = time.perf_counter()
        exe = jax.jit(fn).lower(*specs).compile()
        return name, (exe, time.perf_counter() - t0)

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        return dict(pool.map(one, jobs.items()))


def median_time(exe: Callable, *args: Any, repeats: int) -> float:
    """Median wall-clock seconds of `exe(*args)` over `repeats` calls, after one untimed call."""
    jax.block_until_ready(exe(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(exe(*args))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def env_program(env: Any, steps: int, act_dim: int) -> Callable:
    """`run(state [B], key) -> obs`: `steps` batched env steps in one `lax.scan`, random actions drawn inside."""

    def run(state, key):
        def body(carry, _):
            state, key = carry
            key, k = jax.random.split(key)
            action = jax.random.uniform(k, (state.obs.shape[0], act_dim), minval=-1, maxval=1)
            state = jax.vmap(env.step)(state, action)
            return (state, key), None

        (state, _), _ = jax.lax.scan(body, (state, key), None, length=steps)
        return state.obs

    return run


def write_json(path: str, result: dict) -> None:
    """`result` as indented JSON at `path` (folders made), replaced atomically."""
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    with open(path + ".tmp", "w") as f:
        json.dump(result, f, indent=2)
    os.replace(path + ".tmp", path)
