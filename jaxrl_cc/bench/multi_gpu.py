"""Scaling of the sharded seed sweep over the GPUs of one host, against the one-GPU baseline.

    python experiments/bench_multi_gpu.py --num-seeds 16 --commit   # D = 1, 2, 4, 8 (<= host): benchmarks/multi_gpu.json
    python experiments/bench_multi_gpu.py --device-counts 1 --out /tmp/multi_gpu_1.json  # the baseline alone
    python -m jaxrl_cc.bench multi_gpu --num-seeds 16                                       # the same, by name
    XLA_FLAGS=--xla_force_host_platform_device_count=4 python experiments/bench_multi_gpu.py \
        --preset cheap --num-seeds 4 --eval-every 64 --out /tmp/multi.json                  # CPU smoke run

For each device count D, trains the same `num_seeds` seeds (a multiple of every D) for the same
env steps with `jaxrl_cc.runs.runner.run(devices=D)`, which shards the seed axis over the first D
devices (`jaxrl_cc.runs.sharding`; seeds never exchange anything). Records per D: compile time,
training wall-clock (after compilation, evaluation included), env steps/s summed over seeds,
seeds per second (seed-runs of `total_env_steps` finished per second of that wall-clock), the scaling
efficiency `throughput(D) / (D * throughput(1))`, the devices the state lived on, and how far
D's evaluation returns are from those of the one-device run of the same seeds (max abs
difference over every evaluation and seed: differently partitioned programs round differently,
see tests/test_sharding.py, and on a GPU runs may also differ from run to run).
"""

from __future__ import annotations

import os
import sys
import tempfile
from dataclasses import dataclass

import numpy as np

from jaxrl_cc.runs import provenance
from jaxrl_cc.bench.common import Output, default_total_env_steps, device_memory, write_json
from jaxrl_cc.envs.walker2d import DEFAULT_PHYSICS_PRECISION


@dataclass
class Args(Output):
    algo: str = "sac"
    env: str | None = None
    """the task (`jaxrl_cc.envs.make_env`'s names; default the preset's: PointMass for cheap, else Walker2d)"""
    preset: str = "default"
    num_seeds: int = 8
    """seeds trained at every device count (a multiple of each)"""
    device_counts: list[int] | None = None
    """device counts to measure (default: 1, 2, 4, 8 up to the host's devices)"""
    total_env_steps: int | None = None
    """env steps per seed (default: the preset's warm-up + 2 evaluation periods of --eval-every)"""
    eval_every: int | None = 102_400
    """transitions per seed between evaluations (None: the preset's)"""
    num_envs: int | None = None
    """parallel environments per seed (None: the preset's)"""
    updates_per_step: int | None = None
    """gradient updates per vectorized environment step (None: the preset's)"""
    batch_size: int | None = None
    """minibatch size (None: the preset's)"""
    buffer_size: int | None = None
    """replay capacity per seed (None: the preset's)"""
    run_root: str | None = None

    COMMITTED = "benchmarks/multi_gpu.json"
    KINDS = {"num_seeds": "count", "device_counts": "count", "total_env_steps": "count", "eval_every": "count",
             "num_envs": "count", "updates_per_step": "count", "batch_size": "count", "buffer_size": "count"}


def device_counts(requested: list[int] | None, available: int, num_seeds: int) -> list[int]:
    """The counts to run: `requested` checked against the host and the seeds, or 1, 2, 4, ... <= available."""
    counts = requested or [d for d in (1, 2, 4, 8, 16) if d <= available]
    for d in counts:
        if d < 1 or d > available:
            raise ValueError(f"--device-counts {d}: this host has {available} device(s); allowed: 1..{available}")
        if num_seeds % d:
            raise ValueError(f"--num-seeds {num_seeds} is not a multiple of the device count {d}: "
                             f"pick a multiple of {int(np.lcm.reduce(counts))}")
    return counts


def scaling(entries: list[dict]) -> list[dict]:
    """Add efficiency and the eval-return difference against the one-device entry (if measured)."""
    base = next((e for e in entries if e["devices"] == 1), None)
    for e in entries:
        if base is None:
            e["scaling_efficiency"] = e["max_abs_eval_return_diff_vs_1"] = e["max_rel_eval_return_diff_vs_1"] = None
            continue
        e["speedup_vs_1"] = e["env_steps_per_s_total"] / base["env_steps_per_s_total"]
        e["scaling_efficiency"] = e["speedup_vs_1"] / e["devices"]
        a, b = np.asarray(e["curve_eval_return"]), np.asarray(base["curve_eval_return"])
        same = a.shape == b.shape
        e["max_abs_eval_return_diff_vs_1"] = float(np.max(np.abs(a - b))) if same else None
        e["max_rel_eval_return_diff_vs_1"] = float(np.max(np.abs(a - b) / (1 + np.abs(b)))) if same else None
    return entries


def _entry(args: Args, d: int, s: dict) -> dict:
    """The record of device count `d` from the runner's summary `s`."""
    return {
        "devices": d, "num_devices_used": s["num_devices"], "state_devices": s["state_devices"],
        "compile_and_warmup_s": s["compile_and_warmup_s"], "train_s": s["train_s"],
        "wall_s_after_compile": s["wall_s_after_compile"], "env_steps_per_program": s["env_steps_per_program"],
        "env_steps_per_s_total": s["env_steps_per_s_total"],
        "seeds_per_s": args.num_seeds / s["wall_s_after_compile"],
        "updates_per_s_per_program": s["updates_per_s_per_program"],
        "curve_env_steps": s["curve_env_steps"], "curve_eval_return": s["curve_eval_return"],
        "memory_device0": device_memory(),
    }


def main(args: Args, argv: list[str] | None = None) -> dict:
    """Train at every device count; `argv` (default this process's) is the command's arguments."""
    import jax

    from jaxrl_cc.runs import runner

    devs = jax.devices()
    counts = device_counts(args.device_counts, len(devs), args.num_seeds)
    total = args.total_env_steps or default_total_env_steps(args.algo, args.preset, args.eval_every)
    root = args.run_root or tempfile.mkdtemp(prefix="bench_multi_gpu_")
    result = {**provenance.record(None if argv is None else [sys.argv[0], *argv]), "devices_on_host": len(devs),
              "physics_precision": DEFAULT_PHYSICS_PRECISION, "xla_flags": os.environ.get("XLA_FLAGS"),
              "args": vars(args), "total_env_steps_per_seed": total, "entries": []}
    for d in counts:
        s = runner.run(algo=args.algo, env=args.env, preset=args.preset, num_seeds=args.num_seeds, total_env_steps=total,
                       eval_every=args.eval_every, num_envs=args.num_envs, updates_per_step=args.updates_per_step,
                       batch_size=args.batch_size, buffer_size=args.buffer_size, devices=d,
                       run_dir=os.path.join(root, f"d{d}"), checkpoint=False, quiet=True)
        result["entries"].append(_entry(args, d, s))
        scaling(result["entries"])
        write_json(args.out, result)
        e = result["entries"][-1]
        print(f"{d} device(s): {e['env_steps_per_s_total']:,.0f} env steps/s, {e['seeds_per_s']:.3f} seeds/s, "
              f"efficiency {e['scaling_efficiency'] if e['scaling_efficiency'] is None else round(e['scaling_efficiency'], 3)}",
              flush=True)
    return result
