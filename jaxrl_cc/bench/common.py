"""What the benchmarks share: compiling several programs at once, timing them, a batched env loop,
writing their records, the device's memory, and starting a benchmark again in a child process."""

from __future__ import annotations

import json
import os
import sys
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


def steps_per_call(batch: int, transitions_per_call: int, min_steps: int, max_steps: int | None = None) -> int:
    """Env steps per timed call at `batch`: about `transitions_per_call` transitions, at least `min_steps`
    (and at most `max_steps`), so large batches stay within a device command."""
    steps = max(min_steps, transitions_per_call // batch)
    return steps if max_steps is None else min(max_steps, steps)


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
    """`result` as indented JSON at `path` (folders made), replaced atomically: a cut-off run keeps
    the previous file. Values JSON has no type for are written as their `str`."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path + ".tmp", "w") as f:
        json.dump(result, f, indent=2, default=str)
    os.replace(path + ".tmp", path)


def xla_env() -> dict:
    """The XLA settings from the environment that change how much device memory a run may take."""
    return {k: os.environ.get(k) for k in ("XLA_PYTHON_CLIENT_PREALLOCATE", "XLA_PYTHON_CLIENT_MEM_FRACTION",
                                           "XLA_PYTHON_CLIENT_ALLOCATOR", "XLA_FLAGS")}


def device_memory() -> dict:
    """The first device's bytes in use, peak and limit, where the backend reports them (not the CPU)."""
    stats = jax.devices()[0].memory_stats() if hasattr(jax.devices()[0], "memory_stats") else None
    stats = stats or {}
    return {k: int(stats[k]) for k in ("peak_bytes_in_use", "bytes_in_use", "bytes_limit") if k in stats}


def default_total_env_steps(algo: str, preset: str, eval_every: int | None = None) -> int:
    """Warm-up (off-policy) + two evaluation periods (of `eval_every` transitions, default the
    preset's): compile once, then two timed chunks."""
    from jaxrl_cc import presets

    tc = presets.train_config(algo, preset)
    if eval_every is not None:
        tc = tc.replace(eval_every=eval_every)
    if algo in presets.ON_POLICY:
        return 2 * tc.iters_per_eval * tc.steps_per_iter
    return tc.warmup_iters * tc.num_envs + 2 * tc.iters_per_eval * tc.num_envs


def check_parts(parts: list[str], allowed: tuple[str, ...]) -> None:
    """Raise ValueError unless `parts` (a benchmark's `--parts`) are some of `allowed`, "warm" only after "cold"
    (a warm-cache measurement reads the cache its cold one filled)."""
    if not parts or any(p not in allowed for p in parts) or ("warm" in parts and "cold" not in parts):
        raise ValueError(f"--parts {' '.join(parts)}: allowed: some of {', '.join(allowed)}, warm only after cold")


def bench_command(name: str) -> list[str]:
    """The command line that runs benchmark `name` of `jaxrl_cc.bench.__main__` in a fresh process."""
    return [sys.executable, "-m", "jaxrl_cc.bench", name]


def child_env(base: dict | None = None, **extra: str) -> dict[str, str]:
    """`base` (default this process's environment) and `extra`, with this copy of jaxrl_cc first on
    PYTHONPATH: a child started by `bench_command` runs the same code as its parent."""
    env = dict(os.environ if base is None else base, **extra)
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH")) if p)
    return env
