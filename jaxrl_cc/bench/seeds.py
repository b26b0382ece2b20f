"""Seeds per GPU: how compile time, throughput and memory scale with the number of vmapped seeds.

    python experiments/bench_seeds.py                                   # SAC on Walker2d, 1..64 seeds
    python experiments/bench_seeds.py --commit                          # ... into benchmarks/seeds_per_gpu.json
    python experiments/bench_seeds.py --algos sac ppo --num-seeds 1 2 4 8 16 32 64 128
    python experiments/bench_seeds.py --preset cheap --num-seeds 1 2 --no-isolate --out /tmp/seeds.json  # CPU smoke
    python -m jaxrl_cc.bench seeds --algos ppo                          # the same, through the registry

For every algorithm and every `--num-seeds` value (ascending) this trains that many seeds in
one vmapped program on one device (`jaxrl_cc.runs.runner.run`, no checkpoint) for a fixed number
of environment steps per seed, and records compile + warm-up time, training wall-clock,
environment steps per second summed over seeds, updates per second per seed, and the
device's peak memory (`memory_stats()["peak_bytes_in_use"]`, where the backend reports it;
the CPU does not). An out-of-memory error (XLA's RESOURCE_EXHAUSTED, or the replay buffer's
capacity check) is a measured outcome: it is recorded and ends that algorithm's sweep (larger sizes
would fail too). Any other failure of a size is recorded too and ends its sweep, and the command then
exits with status 1 naming it; bad input (a ValueError, in this process or a child's exit status 2)
is no measurement: one line, exit status 2.

With `--isolate` (the default) every size runs in a fresh subprocess, so the peak-memory
figure is that size's own (the allocator's peak cannot be reset within a process) and an
OOM cannot leave the parent in a bad state. The JSON at `--out` is rewritten after every
size, with the command, device, package versions and the XLA memory settings.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from typing import Literal

from jaxrl_cc.runs import provenance
from jaxrl_cc.bench.common import Output, bench_command, child_env, failure, is_oom, raise_failures, \
    default_total_env_steps, device_memory, write_json, xla_env
from jaxrl_cc.envs.walker2d import DEFAULT_PHYSICS_PRECISION


@dataclass
class Args(Output):
    algos: list[Literal["sac", "td3", "ddpg", "ppo", "a2c"]] = field(default_factory=lambda: ["sac"])
    """algorithms to measure, one sweep of --num-seeds each"""
    num_seeds: list[int] = field(default_factory=lambda: [1, 2, 4, 8, 16, 32, 64])
    """numbers of vmapped seeds to try, ascending; a size that runs out of memory ends the sweep"""
    preset: Literal["default", "tiny", "cheap", "fast"] = "default"
    """the runner's preset (default: Walker2d sized for one GPU; cheap: PointMass for a CPU smoke run)"""
    total_env_steps: int | None = None
    """environment steps per seed (default: warm-up + 2 evaluation periods of the preset)"""
    num_envs: int | None = None
    """override: parallel training environments per seed"""
    updates_per_step: int | None = None
    """override (off-policy): gradient updates per vectorized environment step"""
    eval_every: int | None = None
    """override: transitions between evaluations (one compiled chunk each)"""
    buffer_size: int | None = None
    """override (off-policy): replay capacity per seed. The preset's is 5M for SAC (1M for TD3/DDPG),
    so 64 SAC seeds need ~58 GB of replay; benchmarks/seeds_per_gpu_h100.json ran with 1M"""
    isolate: bool = True
    """run every size in a fresh subprocess (exact per-size peak memory, OOM-safe)"""

    COMMITTED = "benchmarks/seeds_per_gpu.json"
    KINDS = {"num_seeds": "count", "total_env_steps": "count", "num_envs": "count", "updates_per_step": "count",
             "eval_every": "count", "buffer_size": "count"}


def measure(args: Args, algo: str, num_seeds: int) -> dict:
    """One size in this process: a short run of `num_seeds` vmapped seeds; status ok / oom / error."""
    from jaxrl_cc import algos
    from jaxrl_cc.runs import folder as runs, runner
    from jaxrl_cc.training import presets

    total = args.total_env_steps or default_total_env_steps(algo, args.preset)
    entry = {"algo": algo, "num_seeds": num_seeds, "total_env_steps_per_seed": total}
    run_dir = tempfile.mkdtemp(prefix=f"bench_seeds_{algo}_{num_seeds}_")
    t0 = time.perf_counter()
    try:
        s = runner.run(algo=algo, preset=args.preset, num_seeds=num_seeds, total_env_steps=total,
                       num_envs=args.num_envs, updates_per_step=args.updates_per_step, eval_every=args.eval_every,
                       buffer_size=None if algos.get(algo).on_policy else args.buffer_size,
                       run_dir=run_dir, checkpoint=False, quiet=True)
    except Exception as err:  # noqa: BLE001 - an OOM (or any failure) is a result; bad input is raised (failure)
        entry.update(status="oom" if is_oom(err) else "error", wall_s=round(time.perf_counter() - t0, 2),
                     error=failure(err), memory=device_memory())
        return entry
    rows = runs.read_metrics(run_dir)
    last = None
    if len(rows) >= 2 * num_seeds:  # the last chunk alone: steady state, no first-call effects
        a, b = rows[-2 * num_seeds], rows[-num_seeds]
        steps = (b["env_steps"] - a["env_steps"]) * num_seeds
        last = steps / (b["train_s"] - a["train_s"]) if b["train_s"] > a["train_s"] else None
    entry.update(
        status="ok", compile_and_warmup_s=s["compile_and_warmup_s"], train_s=s["train_s"],
        wall_s=round(time.perf_counter() - t0, 2), env_steps_per_program=s["env_steps_per_program"],
        env_steps_per_s_total=s["env_steps_per_s_total"], env_steps_per_s_total_last_chunk=last,
        env_steps_per_s_per_seed=s["env_steps_per_s_total"] / num_seeds,
        updates_per_s_per_program=s["updates_per_s_per_program"],
        final_eval_return_mean=s["final_eval_return_mean"], memory=device_memory(),
    )
    return entry


def _measure_isolated(args: Args, algo: str, num_seeds: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "one.json")
        argv = [*bench_command("seeds"), "--algos", algo, "--num-seeds", str(num_seeds),
                "--preset", args.preset, "--no-isolate", "--out", out]
        for name in ("total_env_steps", "num_envs", "updates_per_step", "eval_every", "buffer_size"):
            if getattr(args, name) is not None:
                argv += [f"--{name.replace('_', '-')}", str(getattr(args, name))]
        proc = subprocess.run(argv, capture_output=True, text=True, env=child_env())
        if os.path.isfile(out):
            with open(out) as f:
                child = json.load(f)
            if child["results"]:
                return {**child["results"][0], "device": child["device"]}
        tail = (proc.stderr or proc.stdout)[-1500:]
        if proc.returncode == 2 and tail.startswith("error: "):  # the child's bad input (jaxrl_cc.cli)
            raise ValueError(tail.removeprefix("error: ").strip())
        status = "oom" if any(s in tail for s in ("RESOURCE_EXHAUSTED", "out of memory", "Out of memory")) else "crashed"
        return {"algo": algo, "num_seeds": num_seeds, "status": status, "returncode": proc.returncode, "error": tail}


def main(args: Args) -> dict:
    # isolated, the device is read from the children: a parent that started a backend would hold the memory they measure
    result = {
        **provenance.record(device=not args.isolate), "num_devices_used": 1,
        "physics_precision": DEFAULT_PHYSICS_PRECISION, "xla_env": xla_env(),
        "args": dataclasses.asdict(args), "results": [],
    }
    write_json(args.out, result)
    failures = []
    for algo in args.algos:
        for n in sorted(args.num_seeds):
            entry = _measure_isolated(args, algo, n) if args.isolate else measure(args, algo, n)
            child_device = entry.pop("device", None)  # isolated: the child's device
            result["device"] = result["device"] or child_device
            result["results"].append(entry)
            write_json(args.out, result)
            if entry["status"] == "ok":
                peak = entry["memory"].get("peak_bytes_in_use")
                print(f"{algo} {n:4d} seeds: compile {entry['compile_and_warmup_s']:7.1f} s, "
                      f"{entry['env_steps_per_s_total']:12,.0f} env steps/s total, "
                      f"{entry['updates_per_s_per_program']:8,.0f} updates/s per seed"
                      + (f", peak {peak / 2**30:.2f} GiB" if peak else ""), flush=True)
            else:
                print(f"{algo} {n:4d} seeds: {entry['status']} ({str(entry.get('error', ''))[:200]}); "
                      f"stopping the {algo} sweep", flush=True)
                if entry["status"] != "oom":
                    failures.append(f"{algo} at {n} seeds: {str(entry.get('error', ''))[-300:].strip()}")
                break
    raise_failures(args.out, failures)
    return result
