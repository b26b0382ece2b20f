"""Time to a goal from process start, as a user meets it: `experiments/run.py` in a fresh process.

    python -m jaxrl_cc.bench to_goal --algos sac ppo --parts cold warm --commit  # benchmarks/to_goal.json

For each algorithm and part, a child process runs
`python experiments/run.py --algo ALGO --num-seeds 5 --eval-in-loop --stop-at-return GOAL ...`:

* `cold`: with an empty persistent compilation cache (a user's first run);
* `warm`: with the cache the cold run filled (the same configuration run again).

The clock starts when the child is launched (interpreter start and imports included) and stops at
the first evaluation whose mean over seeds reaches the goal: `from_start_s` is the child's time to
the training clock's zero (`summary.json`'s `train_clock_start_unix`) plus that evaluation's
training clock (`curve_wall_s`). The record keeps each run's summary (compile, training and
evaluation seconds, cache hits) and is rewritten after every run, so a cut-off command keeps the
runs it finished.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field

import numpy as np

from jaxrl_cc.runs import folder as runs, provenance
from jaxrl_cc.bench.common import Output, check_algos, check_child, check_parts, child_env, write_json

PARTS = ("cold", "warm")
GOALS = {"sac": 4500.0, "td3": 4500.0, "ppo": 4000.0, "a2c": 4000.0}  # Walker2d-v5 goals of the issues
RUN_PY = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "experiments", "run.py")


@dataclass
class Args(Output):
    algos: list[str] = field(default_factory=lambda: ["sac", "td3", "ppo"])
    parts: list[str] = field(default_factory=lambda: list(PARTS))
    """cold, warm (warm needs cold first, for the same algorithm)"""
    num_seeds: int = 5
    goal: float | None = None
    """the mean deterministic return to reach (default per algorithm: SAC, TD3 4,500; PPO, A2C 4,000)"""
    stop_at_wall_s: float = 400.0
    """stop a run that has not reached the goal after this many seconds of its training clock"""
    warm_stop_at_wall_s: float | None = None
    """a shorter cap for the warm runs (e.g. 1: the start-up and one evaluation period only)"""
    run_args: str = ""
    """more options for run.py, e.g. "--preset fast --buffer-size 5000000" """

    COMMITTED = "benchmarks/to_goal.json"
    KINDS = {"num_seeds": "count", "goal": "finite", "stop_at_wall_s": "seconds", "warm_stop_at_wall_s": "seconds"}

    def check(self) -> None:
        """Known algorithms and parts, before any process starts."""
        check_algos(self.algos)
        check_parts(self.parts, PARTS)


def first_hit(summary: dict, goal: float) -> int | None:
    """Index of the first evaluation whose mean over programs is >= goal (None: never)."""
    for i, returns in enumerate(summary["curve_eval_return"]):
        if float(np.mean(returns)) >= goal:
            return i
    return None


def timings(summary: dict, launched_unix: float, ended_unix: float, goal: float) -> dict:
    """The run's time to `goal` from its launch, and where the rest of the time went (seconds)."""
    to_train = summary["train_clock_start_unix"] - launched_unix
    hit = first_hit(summary, goal)
    out = {
        "goal": goal, "reached": hit is not None,
        "from_start_s": None if hit is None else round(to_train + summary["curve_wall_s"][hit], 2),
        "env_steps_at_goal": None if hit is None else summary["curve_env_steps"][hit],
        "mean_at_goal": None if hit is None else float(np.mean(summary["curve_eval_return"][hit])),
        "launch_to_training_s": round(to_train, 2),
        "compile_and_warmup_s": summary["compile_and_warmup_s"],
        "process_s": round(ended_unix - launched_unix, 2),
        "final_eval_return_mean": summary["final_eval_return_mean"],
    }
    return out


def _command(algo: str, args: Args, goal: float, cap: float, run_dir: str) -> list[str]:
    return [sys.executable, RUN_PY, "--algo", algo, "--num-seeds", str(args.num_seeds), "--eval-in-loop",
            "--stop-at-return", f"{goal:g}", "--stop-at-wall-s", f"{cap:g}", "--no-checkpoint",
            "--run-dir", run_dir, *args.run_args.split()]


def one_run(algo: str, part: str, args: Args, cache: str, work: str) -> dict:
    goal = args.goal if args.goal is not None else GOALS.get(algo, 4500.0)
    cap = args.warm_stop_at_wall_s if part == "warm" and args.warm_stop_at_wall_s is not None else args.stop_at_wall_s
    run_dir = os.path.join(work, f"{algo}-{part}")
    cmd = _command(algo, args, goal, cap, run_dir)
    env = child_env(JAXRL_CC_COMPILE_CACHE=cache)
    env.pop("JAX_COMPILATION_CACHE_DIR", None)  # the runner's own cache setting decides
    launched = time.time()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    ended = time.time()
    check_child(proc, f"to_goal {algo} {part}")  # run.py's bad input (from --run-args): exit 2
    summary = runs.read_summary(run_dir)
    return {"command": " ".join(cmd[1:]), **timings(summary, launched, ended, goal), "summary": summary,
            "log_tail": proc.stdout[-2000:]}


def main(args: Args) -> dict:
    record = {**provenance.record(device=False), "num_seeds": args.num_seeds, "algos": {}}
    with tempfile.TemporaryDirectory(prefix="jaxrl_cc_to_goal_") as work:
        for algo in args.algos:
            cache = os.path.join(work, f"{algo}-cache")
            os.makedirs(cache)
            record["algos"][algo] = {}
            for part in args.parts:
                result = one_run(algo, part, args, cache, work)
                record["algos"][algo][part] = result
                record["device"] = result["summary"]["device"]
                write_json(args.out, record)
    return record
