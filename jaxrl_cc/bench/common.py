"""What the benchmarks share: where their records go and how they are written (`Output`, `write_json`),
compiling several programs at once, timing them, a batched env loop, the device's memory, and starting
a benchmark again in a child process.

Every benchmark's options dataclass mixes in `Output` (`--out`, `--commit`, `--overwrite`) and declares
its numeric fields' kinds in `KINDS` (`jaxrl_cc.common.checks`); `Output.validate` checks both before anything
compiles (`jaxrl_cc.cli.parse` calls it):

    python -m jaxrl_cc.bench random_scores                    # runs/bench/random_scores-YYYYmmdd-HHMMSS.json
    python -m jaxrl_cc.bench random_scores --out r.json       # r.json (refused if it exists, unless --overwrite)
    python -m jaxrl_cc.bench random_scores --commit           # the committed record benchmarks/random_scores_cpu.json
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, ClassVar

import jax
import numpy as np

from jaxrl_cc.common import checks
from jaxrl_cc.common.atomic import write_json  # noqa: F401  (the benchmarks write their records with it)

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository
RUNS_BENCH = os.path.join("runs", "bench")  # default records, under the ignored runs/ tree (relative to the cwd)


@dataclass(kw_only=True)
class Output:
    """Where a benchmark writes its record: mixed into every benchmark's options dataclass.

    A subclass sets `COMMITTED` (its committed record, relative to the repository, or None when it has
    none), `SUFFIXES` (the files written: `out` itself, or `out + suffix` for each where `out` is a
    prefix) and `KINDS` (its numeric fields' kinds, `jaxrl_cc.common.checks`), and may add its own checks in
    `check()`.
    """

    out: str | None = None
    """where to write the record (default runs/bench/NAME-TIMESTAMP); an existing file is kept: refused
    unless --overwrite"""
    commit: bool = False
    """write the committed record under benchmarks/ instead (replacing it)"""
    overwrite: bool = False
    """replace an existing --out"""

    COMMITTED: ClassVar[str | None] = None
    SUFFIXES: ClassVar[tuple[str, ...]] = ("",)
    KINDS: ClassVar[dict[str, str]] = {}

    def check(self) -> None:
        """The benchmark's own checks of its options, beyond `KINDS` (ValueError, one line)."""

    def validate(self) -> Output:
        """These options checked (ValueError naming the option, its value and what is allowed), with
        `out` resolved to the path the record goes to (`out_path`); a child process of the benchmark
        (its `child` field set) writes no record of its own, and keeps `out` as given."""
        checks.check_fields(self, self.KINDS)
        check_names(self)
        self.check()
        if getattr(self, "child", None) is not None:
            return self
        return dataclasses.replace(self, out=out_path(self))

    @contextlib.contextmanager
    def refused_leaves_nothing(self) -> Iterator[None]:
        """Run the benchmark inside: bad input found while it runs (a ValueError or TypeError, exit status 2,
        e.g. a child process's) removes the record files it wrote that were not there before, so a refused
        command leaves nothing (`jaxrl_cc.cli.script` and `python -m jaxrl_cc.bench` run every benchmark so)."""
        paths = [self.out + s for s in self.SUFFIXES] if self.out and getattr(self, "child", None) is None else []
        before = {p for p in paths if os.path.exists(p)}
        try:
            yield
        except (ValueError, TypeError):
            for p in paths:
                if p not in before and os.path.isfile(p):
                    os.remove(p)
            raise


def check_names(options: Any) -> None:
    """Raise ValueError for a benchmark option naming no algorithm (`algo`, `algos`), training preset
    (`preset`) or env (`env`) of the registries; an option set to None takes the benchmark's default."""
    from jaxrl_cc.training import presets
    from jaxrl_cc.envs.base import env_factory

    if getattr(options, "algo", None) is not None:
        check_algos([options.algo])
    if getattr(options, "algos", None) is not None:
        check_algos(list(options.algos))
    preset = getattr(options, "preset", None)
    if preset is not None and preset not in presets.PRESETS:
        raise ValueError(f"preset={preset!r} is invalid; allowed: {', '.join(presets.PRESETS)}")
    if getattr(options, "env", None) is not None:
        env_factory(options.env)  # the registry's error for an unknown name


def out_path(options: Output) -> str:
    """The path (or prefix) `options`' record is written to: the committed record with `commit`, `out`
    (refused where it exists, unless `overwrite`), or a new timestamped name under runs/bench/."""
    name = type(options).__module__.rsplit(".", 1)[-1]
    if options.commit:
        if options.COMMITTED is None:
            raise ValueError(f"--commit is invalid for {name}; allowed: --out PATH (it has no committed record)")
        if options.out is not None:
            raise ValueError(f"--commit with --out {options.out!r} is invalid; allowed: one of them (--commit "
                             f"writes {options.COMMITTED})")
        return os.path.join(ROOT, options.COMMITTED)
    if options.out is not None:
        taken = [options.out + s for s in options.SUFFIXES if os.path.exists(options.out + s)]
        if taken and not options.overwrite:
            raise ValueError(f"--out {options.out!r} is invalid: {taken[0]!r} exists; allowed: a new path, or "
                             "--overwrite to replace it")
        check_writable(options.out)
        return options.out
    ext = "" if options.SUFFIXES != ("",) else os.path.splitext(options.COMMITTED or ".json")[1] or ".json"
    base = os.path.join(RUNS_BENCH, f"{name}-{time.strftime('%Y%m%d-%H%M%S')}")
    path, n = base + ext, 1
    while any(os.path.exists(path + s) for s in options.SUFFIXES):
        n += 1
        path = f"{base}-{n}{ext}"
    return path


def check_writable(path: str) -> None:
    """Raise ValueError unless `path`'s folder exists and is writable, or can be made."""
    folder = os.path.dirname(os.path.abspath(path))
    while not os.path.exists(folder):
        folder = os.path.dirname(folder)
    if not os.path.isdir(folder) or not os.access(folder, os.W_OK):
        why = "Not a directory" if not os.path.isdir(folder) else "Permission denied"
        raise ValueError(f"--out {path!r} cannot be written ({why}: {folder})")


def is_oom(err: BaseException) -> bool:
    """`err` says the device or the host ran out of memory (XLA's RESOURCE_EXHAUSTED, a MemoryError)."""
    text = f"{type(err).__name__}: {err}"
    return isinstance(err, MemoryError) or any(s in text for s in ("RESOURCE_EXHAUSTED", "Out of memory",
                                                                   "out of memory", "OOM"))


def failure(err: BaseException) -> str:
    """A measured case's failure as its record says it (`Type: first line`, 500 characters at most).
    Bad input (a ValueError or TypeError that is no out-of-memory error) is raised again instead: it is
    no measurement, and its command exits 2 (`jaxrl_cc.cli`)."""
    if isinstance(err, (ValueError, TypeError)) and not is_oom(err):
        raise err
    lines = str(err).splitlines()
    return f"{type(err).__name__}: {lines[0] if lines else ''}"[:500]


def raise_failures(out: str, failures: list[str]) -> None:
    """Raise `jaxrl_cc.cli.Failed` (exit status 1) naming the first of `failures` and the record `out`
    that holds them all, if there are any: a benchmark whose measured case failed does not pass for one
    that succeeded."""
    from jaxrl_cc import cli

    if failures:
        raise cli.Failed(f"{len(failures)} measured case(s) failed, the first: {failures[0]}; recorded in {out}")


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


def xla_env() -> dict:
    """The XLA settings from the environment that change how much device memory a run may take."""
    return {k: os.environ.get(k) for k in ("XLA_PYTHON_CLIENT_PREALLOCATE", "XLA_PYTHON_CLIENT_MEM_FRACTION",
                                           "XLA_PYTHON_CLIENT_ALLOCATOR", "XLA_FLAGS")}


def device_memory() -> dict:
    """The first device's bytes in use, peak and limit, where the backend reports them (not the CPU), and
    this process's resident memory (`rss_bytes`, where /proc tells it: the CPU's memory in use)."""
    stats = jax.devices()[0].memory_stats() if hasattr(jax.devices()[0], "memory_stats") else None
    stats = stats or {}
    out = {k: int(stats[k]) for k in ("peak_bytes_in_use", "bytes_in_use", "bytes_limit") if k in stats}
    try:
        with open("/proc/self/statm") as f:
            out["rss_bytes"] = int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        pass
    return out


def default_total_env_steps(algo: str, preset: str, eval_every: int | None = None) -> int:
    """Warm-up (off-policy) + two evaluation periods (of `eval_every` transitions, default the
    preset's): compile once, then two timed chunks."""
    from jaxrl_cc import algos
    from jaxrl_cc.training import presets

    tc = presets.train_config(algo, preset)
    if eval_every is not None:
        tc = tc.replace(eval_every=eval_every)
    if algos.get(algo).on_policy:
        return 2 * tc.iters_per_eval * tc.steps_per_iter
    return tc.warmup_iters * tc.num_envs + 2 * tc.iters_per_eval * tc.num_envs


def check_algos(names: list[str]) -> None:
    """Raise ValueError naming the first of `names` that is no algorithm of the registry (`jaxrl_cc.algos`)."""
    from jaxrl_cc import algos

    if not names:
        raise ValueError("algos=[] is invalid; allowed: one or more of the jaxrl_cc.algos registry")
    for name in names:
        algos.get(name)


def check_parts(parts: list[str], allowed: tuple[str, ...]) -> None:
    """Raise ValueError unless `parts` (a benchmark's `--parts`) are some of `allowed`, "warm" only after "cold"
    (a warm-cache measurement reads the cache its cold one filled)."""
    if not parts or any(p not in allowed for p in parts) or ("warm" in parts and "cold" not in parts):
        raise ValueError(f"--parts {' '.join(parts)}: allowed: some of {', '.join(allowed)}, warm only after cold")


def raise_bad_input(proc: Any) -> None:
    """Raise the bad input of a finished child process `proc` (a `subprocess.CompletedProcess` with its
    stderr captured as text): exit status 2 and an `error:` line (`jaxrl_cc.cli`), as that ValueError."""
    last = ((proc.stderr or "").strip().splitlines() or [""])[-1]
    if proc.returncode == 2 and last.startswith("error: "):
        raise ValueError(last.removeprefix("error: "))


def check_child(proc: Any, what: str) -> None:
    """Raise for a finished child process `proc` that failed: its bad input as a ValueError
    (`raise_bad_input`), any other failure as `jaxrl_cc.cli.Failed` naming `what`, the exit status and
    its last line."""
    from jaxrl_cc import cli

    raise_bad_input(proc)
    if proc.returncode != 0:
        last = ((proc.stderr or "").strip().splitlines() or [""])[-1]
        raise cli.Failed(f"{what} failed (exit status {proc.returncode}): {last[-500:]}")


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
