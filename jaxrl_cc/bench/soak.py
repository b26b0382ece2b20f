"""Soak run: one long training run at a large batch and buffer, watching memory and throughput.

    python experiments/soak.py --budget-s 540 --num-seeds 8 --num-envs 1024 --batch-size 4096 \
        --buffer-size 20000000 --out /tmp/soak_h100.json               # one GPU, 540 s of training
    python experiments/soak.py --resume --budget-s 400 --out /tmp/soak_h100_part2.json       # then more
    python experiments/soak.py --resume --budget-s 400 --until-wall-s 600 --no-checkpoint ...  # 10 minutes in all, then stop
    python experiments/soak.py --preset tiny --num-seeds 2 --num-envs None --batch-size None \
        --buffer-size None --eval-every None --budget-s 5                          # CPU smoke run (the preset's sizes)
    python -m jaxrl_cc.bench soak --budget-s 540 ...                             # the same, by name

Trains with `jaxrl_cc.runs.runner.run` (checkpointing at the end unless --no-checkpoint, the numerical guards on) for
`budget_s` seconds after compilation, while a background thread samples the device's
`memory_stats()` every `sample_s` seconds. Writes one JSON with the command, device, package
versions, the resolved config, memory samples over time (bytes in use, peak, limit), the
throughput of every training chunk (env steps / s over all programs, from `metrics.csv`), and
a slowdown figure: median throughput of the last third of the chunks over that of the first
third (1.0 = no slowdown), and the last minute of training against the first: resident memory
(the host's, which is the device's on a CPU) and throughput. A failure of the run (non-finite value, out of memory, retrace warning)
is a measured outcome: it is recorded in the JSON with its message instead of being lost
(`status: failed`), and the command exits with status 1 naming it. Bad input is no measurement: the
options and the run's spec are checked before the run starts (one line, exit status 2, no JSON).
The JSON (`--out`, default runs/bench/soak-TIMESTAMP.json; `--commit`: benchmarks/soak.json) is
rewritten while the run goes (`status: running`), so one killed from outside keeps what it measured.
"""

from __future__ import annotations

import csv
import json
import os
import threading
import time
import traceback
from dataclasses import dataclass, field

import numpy as np
import tyro

from jaxrl_cc import cli
from jaxrl_cc.runs import provenance, runner
from jaxrl_cc.bench.common import Output, device_memory, failure, write_json, xla_env
from jaxrl_cc.runs.spec import RunSpec
from jaxrl_cc.envs.walker2d import DEFAULT_PHYSICS_PRECISION


@dataclass
class Args(Output):
    algo: str = "sac"
    preset: str = "default"
    num_seeds: int = 8
    num_envs: int | None = 1024
    batch_size: int | None = 4096
    buffer_size: int | None = 20_000_000
    """transitions per seed: 8 x 20M is 27.6 GB of replay on the device (measured peak 28.0 GB of
    the 63.8 GB jax may use on an H100). What bounds it is the final checkpoint of the whole state,
    which must fit the device machine's 64 GiB disk and be written inside the 10-minute command
    (~40 s for 27.6 GB): twice the buffer would fit the GPU but not the disk"""
    updates_per_step: int | None = None
    eval_every: int | None = 102_400
    """transitions per program between evaluations: one chunk each (100 steps of 1024 envs, each
    with 256 updates of batch 4096 x 8 seeds: ~46 s on an H100, plus ~15 s of evaluation), so the
    throughput over time has several points in a 10-minute soak."""
    total_env_steps: int = 1_000_000_000
    """env-step cap per program (the time budget stops the run first)"""
    budget_s: float = 540.0
    """wall-clock budget after compilation"""
    until_wall_s: float | None = None
    """stop after the first chunk that ends at least this many seconds into the soak's training
    clock, which a resumed part carries on (`wall_s` of the chunks): with --resume, 600 makes the
    two parts 10 minutes of training and the second command no longer than that needs"""
    sample_s: float = 5.0
    """seconds between memory samples"""
    write_every: int = 6
    """rewrite the JSON (status "running") every this many memory samples"""
    set: tyro.conf.UseAppendAction[list[str]] = field(default_factory=list)
    run_dir: str = "/tmp/soak_run"
    resume: bool = False
    """continue the soak in `run_dir` from its last checkpoint (its saved config; the size options
    are then ignored), e.g. in a second device command on the same machine: one command may run
    10 minutes, compile and checkpoint included, so a longer soak is two commands. The JSON's
    chunks then cover both parts, and `resumed_after_chunks` says where the second one starts"""
    checkpoint: bool = True
    """save the whole state at the end of the part (27.5 GB at the default size, ~40 s on an H100).
    A first part needs it for the resume; a last part (--no-checkpoint) can leave it out, so the
    device time goes to training, and the run's checkpoint stays the first part's"""

    COMMITTED = "benchmarks/soak.json"
    KINDS = {"num_seeds": "count", "num_envs": "count", "batch_size": "count", "buffer_size": "count",
             "updates_per_step": "count", "eval_every": "count", "total_env_steps": "count", "budget_s": "seconds",
             "until_wall_s": "seconds", "sample_s": "seconds", "write_every": "count"}


def chunk_throughput(rows: list[dict], n_programs: int) -> list[dict]:
    """Per-chunk env steps/s over all programs, from the runner's metrics.csv rows (one row per program per chunk)."""
    firsts = rows[::n_programs]
    steps_of = [int(float(r["env_steps"])) for r in firsts]
    # every chunk has the same size, so the first one's env steps are the second one's
    prev_steps = steps_of[0] - (steps_of[1] - steps_of[0]) if len(firsts) > 1 else None
    out, prev_train = [], 0.0
    for r, steps in zip(firsts, steps_of):
        train_s = float(r["train_s"])
        if prev_steps is not None and train_s > prev_train:
            out.append({"env_steps": steps, "wall_s": float(r["wall_s"]),
                        "env_steps_per_s": (steps - prev_steps) * n_programs / (train_s - prev_train)})
        prev_steps, prev_train = steps, train_s
    return out


def slowdown(chunks: list[dict]) -> float | None:
    """Median throughput of the last third of chunks / median of the first third (None if < 3 chunks)."""
    if len(chunks) < 3:
        return None
    k = len(chunks) // 3
    first = np.median([c["env_steps_per_s"] for c in chunks[:k]])
    last = np.median([c["env_steps_per_s"] for c in chunks[-k:]])
    return float(last / first)


def first_last_window(points: list[tuple[float, float]], start_s: float, window_s: float = 60.0) -> float | None:
    """Median of the values `(t, v)` in the last `window_s` over their median in the first `window_s` after
    `start_s` (None unless both windows hold points and are apart): e.g. resident memory, or a chunk's
    throughput, of the last minute of training against its first."""
    pts = [(t, v) for t, v in points if t >= start_s]
    if not pts or pts[-1][0] - pts[0][0] < 2 * window_s:
        return None
    first = [v for t, v in pts if t <= pts[0][0] + window_s]
    last = [v for t, v in pts if t >= pts[-1][0] - window_s]
    return float(np.median(last) / np.median(first))


def read_run(run_dir: str, num_seeds: int) -> tuple[dict | None, list[dict], int]:
    """The run folder's config.json (None before it is written), its metrics.csv rows (one per
    program per chunk) and the number of programs (from the config, else `num_seeds`)."""
    config, rows = None, []
    if os.path.exists(os.path.join(run_dir, "config.json")):
        with open(os.path.join(run_dir, "config.json")) as f:
            config = json.load(f)
    if os.path.exists(os.path.join(run_dir, "metrics.csv")):
        with open(os.path.join(run_dir, "metrics.csv")) as f:
            rows = list(csv.DictReader(f))
    return config, rows, len((config or {}).get("labels", [])) or num_seeds


def fill(result: dict, args: Args, samples: list[dict], summary: dict | None) -> dict:
    """`result` completed from what is on disk and in memory now: config, chunks, summary, peaks."""
    config, rows, n = read_run(args.run_dir, args.num_seeds)
    if config is not None:
        result["config"] = config
    if rows:
        result["chunks"] = chunk_throughput(rows, n)
        result["throughput_last_over_first_third"] = slowdown(result["chunks"])
    if summary is not None:
        result["summary"] = {k: summary[k] for k in ("final_eval_return_mean", "env_steps_per_program",
                                                      "compile_and_warmup_s", "train_s", "env_steps_per_s_total",
                                                      "updates_per_s_per_program", "traces", "compiles_per_loop_pass",
                                                      "stopped_by")}
    snapshot = list(samples)
    result["memory_samples"] = snapshot
    if summary is not None:  # the first and last minutes of training (the samples' clock starts before compiling)
        start = summary["compile_and_warmup_s"]
        result["rss_last_over_first_minute"] = first_last_window(
            [(m["t_s"], m["rss_bytes"]) for m in snapshot if "rss_bytes" in m], start)
        result["throughput_last_over_first_minute"] = first_last_window(
            [(c["wall_s"], c["env_steps_per_s"]) for c in result.get("chunks", [])], 0.0)
    peaks = [m["peak_bytes_in_use"] for m in snapshot if "peak_bytes_in_use" in m]
    result["peak_bytes_in_use"] = max(peaks) if peaks else None
    limits = [m["bytes_limit"] for m in snapshot if "bytes_limit" in m]
    result["bytes_limit"] = limits[-1] if limits else None
    return result


def _sampler(args: Args, result: dict, samples: list[dict], stop: threading.Event, t0: float) -> threading.Thread:
    """A started thread appending `device_memory()` to `samples` every `sample_s` until `stop` is set.

    The JSON is rewritten every `write_every` samples, so a run killed from outside (a command's
    time limit) still leaves its memory samples and the chunks finished so far."""

    def sample():
        k = 0
        while not stop.is_set():
            samples.append({"t_s": round(time.perf_counter() - t0, 2), **device_memory()})
            k += 1
            if k % args.write_every == 0:
                try:
                    write_json(args.out, fill(dict(result), args, samples, None))
                except (OSError, ValueError):  # metrics.csv mid-write: the next round gets it
                    pass
            stop.wait(args.sample_s)

    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    return thread


def _run_options(args: Args, result: dict) -> dict:
    """The runner's options of this part: a fresh run's sizes, or the folder to resume."""
    if args.resume:
        # the resumed part's first chunk is chunks[this]. Every metrics row is in the checkpoint: a
        # soak checkpoints only at the end of a part, so a part cut off before that leaves no checkpoint
        _, rows, n = read_run(args.run_dir, args.num_seeds)
        result["resumed_after_chunks"] = len(rows) // n
        return {"resume": args.run_dir}
    return dict(algo=args.algo, preset=args.preset, num_seeds=args.num_seeds, num_envs=args.num_envs,
                batch_size=args.batch_size, buffer_size=args.buffer_size, updates_per_step=args.updates_per_step,
                eval_every=args.eval_every, set=args.set, run_dir=args.run_dir)


def main(args: Args) -> dict:
    result = {**provenance.record(), "physics_precision": DEFAULT_PHYSICS_PRECISION,
              "xla_env": xla_env(), "args": vars(args), "status": "running", "memory_samples": [],
              "failure": None}
    size = _run_options(args, result)
    fields = dict(**size, total_env_steps=args.total_env_steps, checkpoint=args.checkpoint, checkpoint_every=10**9,
                  time_budget_s=args.budget_s, stop_at_wall_s=args.until_wall_s)
    # bad input fails here, before the sampler writes anything
    runner.resolve(RunSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()}).validate())
    samples, stop = [], threading.Event()
    t0 = time.perf_counter()
    thread = _sampler(args, result, samples, stop, t0)
    summary = None
    try:
        summary = runner.run(**fields)
    except Exception as e:  # recorded, not lost: the soak's job is to report failures (bad input is raised: failure)
        failure(e)  # bad input is raised again: it is no measurement
        result["failure"] = {"type": type(e).__name__, "message": str(e)[:4000],
                             "traceback": traceback.format_exc()[-4000:]}
    finally:
        stop.set()
        thread.join()
        samples.append({"t_s": round(time.perf_counter() - t0, 2), **device_memory()})
    result["status"] = "failed" if result["failure"] else "finished"
    # the runner's wall time includes the final checkpoint of the whole state, buffer included
    result["wall_s_total"] = round(time.perf_counter() - t0, 2)
    fill(result, args, samples, summary)
    write_json(args.out, result)
    print(json.dumps({k: result.get(k) for k in ("status", "failure", "peak_bytes_in_use", "bytes_limit",
                                                  "throughput_last_over_first_third", "rss_last_over_first_minute",
                                                  "throughput_last_over_first_minute")}, default=str))
    if result["failure"]:
        raise cli.Failed(f"the soak failed ({failure_line(result['failure'])}); recorded in {args.out}")
    return result


def failure_line(failure_: dict) -> str:
    """`Type: first line of the message` of a recorded failure."""
    return f"{failure_['type']}: {(failure_['message'].splitlines() or [''])[0][:300]}"
