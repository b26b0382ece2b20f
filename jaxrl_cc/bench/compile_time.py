"""Where a run's start-up goes: each program's trace and XLA compile, cold and with a warm cache.

    python -m jaxrl_cc.bench compile_time --algos sac td3 ppo --num-seeds 5 --commit  # benchmarks/compile_time.json

For each algorithm, in fresh processes (`python -m jaxrl_cc.bench compile_time --child ...`):

* `cold`: the runner's start-up (`programs.compile_programs`, the warm-up, the chunk and evaluation
  compiles it overlaps on an accelerator), what `summary.json` reports as `compile_and_warmup_s`,
  with an empty persistent compilation cache;
* `warm`: the same in a second process that finds the cache the first one filled (a user's second
  run of the same configuration);
* `programs`: one program after the other with another empty cache, each timed apart: `lower_s`
  (tracing to StableHLO, MJX's step included) and `compile_s` (XLA) of `init`, `warmup`, the
  training `chunk` and the `evaluation`, and of the bare batched env step at the training batch
  (`env_step`) and at the evaluation batch (`env_step_eval`): how much of a program is the physics.

The RunSpec is the CLI's (`--preset`, `--num-seeds`, the algorithm's defaults); the record has one
schema with the other benchmarks (`jaxrl_cc.runs.provenance`).
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
import time
from dataclasses import dataclass, field

import jax

from jaxrl_cc.runs import provenance
from jaxrl_cc.bench.common import Output, bench_command, check_algos, check_child, check_parts, child_env, write_json

PARTS = ("cold", "warm", "programs")


@dataclass
class Args(Output):
    algos: list[str] = field(default_factory=lambda: ["sac", "td3", "ppo"])
    preset: str = "default"
    num_seeds: int = 5
    parts: list[str] = field(default_factory=lambda: list(PARTS))
    """which measurements to make, in this order: cold, warm (needs cold), programs"""
    child: str | None = None
    """internal: `ALGO:PART:CACHE_DIR:OUT_JSON`, one measurement in this process"""

    COMMITTED = "benchmarks/compile_time.json"
    KINDS = {"num_seeds": "count"}

    def check(self) -> None:
        """Known algorithms and parts, before any process starts."""
        check_algos(self.algos)
        check_parts(self.parts, PARTS)


def _spec(algo: str, args: Args):
    from jaxrl_cc.runs.spec import RunSpec

    return RunSpec(algo=algo, preset=args.preset, num_seeds=args.num_seeds, quiet=True, checkpoint=False).validate()


def runner_start(spec) -> dict:
    """The runner's start-up, as a run spends it: seconds and the cache's hits and misses."""
    from rich.console import Console

    from jaxrl_cc.runs import compile_cache, runner

    plan = runner.resolve(spec)
    stats = compile_cache.CacheStats(jax.config.jax_compilation_cache_dir).listen()
    try:
        *_, compile_s = runner._start(plan, Console(quiet=True))
    finally:
        stats.stop()
    return {"compile_and_warmup_s": round(compile_s, 2), **stats.record()}


def _timed(jitted, *args) -> tuple[object, dict]:
    t0 = time.perf_counter()
    lowered = jitted.lower(*args)
    t1 = time.perf_counter()
    exe = lowered.compile()
    return exe, {"lower_s": round(t1 - t0, 2), "compile_s": round(time.perf_counter() - t1, 2)}


def programs(spec) -> dict:
    """Each program's lower and compile seconds, one after the other (see the module docstring)."""
    from jaxrl_cc.runs import programs as run_programs
    from jaxrl_cc.runs import runner

    plan = runner.resolve(spec)
    init, warm, chunk, evaluate, _, _ = run_programs._jitted(plan)
    out = {}
    exe, out["init"] = _timed(init, plan.keys, plan.configs)
    ts = jax.block_until_ready(exe(plan.keys, plan.configs))
    exe, out["warmup"] = _timed(warm, ts, plan.configs)
    ts = jax.block_until_ready(exe(ts, plan.configs))
    _, out["chunk"] = _timed(chunk, ts, plan.configs, plan.keys)
    _, out["evaluation"] = _timed(evaluate, ts, plan.keys, plan.configs)
    env, tc = plan.env, plan.tc
    for name, batch in (("env_step", tc.num_envs), ("env_step_eval", tc.num_eval_episodes)):
        states = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), batch))
        actions = jax.numpy.zeros((batch, env.action_size))
        _, out[name] = _timed(jax.jit(jax.vmap(env.step)), states, actions)
    return out


def child(args: Args) -> None:
    algo, part, cache_dir, out = args.child.split(":")
    jax.config.update("jax_compilation_cache_dir", cache_dir)
    spec = _spec(algo, args)
    from jaxrl_cc.runs import checkpoint

    result = runner_start(spec) if part in ("cold", "warm") else programs(spec)
    result["device"] = checkpoint.device_label()
    write_json(out, result)


def measure(algo: str, args: Args, argv: list[str], work: str) -> dict:
    """The three parts for `algo`, each in a fresh process."""
    caches = {"cold": os.path.join(work, f"{algo}-cache"), "programs": os.path.join(work, f"{algo}-programs-cache")}
    caches["warm"] = caches["cold"]
    result = {}
    for part in args.parts:
        out = os.path.join(work, f"{algo}-{part}.json")
        os.makedirs(caches[part], exist_ok=True)
        cmd = [*bench_command("compile_time"), *argv, "--child", f"{algo}:{part}:{caches[part]}:{out}"]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, env=child_env(), capture_output=True, text=True)
        check_child(proc, f"compile_time {algo} {part}")
        with open(out) as f:
            result[part] = {**json.load(f), "process_s": round(time.perf_counter() - t0, 2)}
    return result


def main(args: Args, argv: list[str]) -> dict:
    if args.child is not None:
        child(args)
        return {}
    # the parent starts no backend (its children need the whole device); the device is the children's
    record = {**provenance.record(device=False), "preset": args.preset, "num_seeds": args.num_seeds, "algos": {}}
    with tempfile.TemporaryDirectory(prefix="jaxrl_cc_compile_time_") as work:
        for algo in args.algos:
            record["algos"][algo] = measure(algo, args, argv, work)
            record["device"] = next(iter(record["algos"][algo].values()))["device"]
            write_json(args.out, record)
    return record
