"""Turn what a `gpu_stages.sh train_*` command handed back into a benchmark record.

    python experiments/collect_train.py --files DIR --algo sac --dest sac_walker2d_8min_h200 \
        --command "OUT=$OUT bash experiments/gpu_stages.sh train_sac" --device-note "kind nvidia-h200, 2026-12-16"
    python experiments/collect_train.py ... --commit                            # into benchmarks/DEST.json, benchmarks/DEST/
    python -m jaxrl_cc.bench collect_train --files DIR --algo sac --dest ...   # the same, by name

DIR holds the command's files (`gpu.txt`, `train_ALGO.log`, `train_ALGO_summary.json`, `study.tgz`).
Writes `OUT.json` (the goal, the first evaluation whose mean reached it, the return at 1M env steps
per seed, and the mean with a 95% bootstrap CI over seeds at every evaluation) and `OUT/` (the run's
summary, metrics, config, learning curve, the log and `gpu.txt`). OUT is `--out`, by default
runs/bench/collect_train-TIMESTAMP; `--commit` makes it `benchmarks/DEST`. Host-side only; nothing
here runs JAX.
"""

from __future__ import annotations

import shutil
import tarfile
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jaxrl_cc.runs import folder as runs
from jaxrl_cc.bench.common import Output, write_json
from jaxrl_cc.common.stats import iqm, mean_ci

GOALS = {"sac": 4500.0, "td3": 4500.0, "ppo": 4000.0, "ddpg": 4500.0, "a2c": 4000.0}
GOAL_WITHIN_S = 480  # the issues' 8 minutes, compilation included
RUN_FILES = ("summary.json", "metrics.csv", "config.json", "learning_curve.png", "policy.msgpack")


@dataclass
class Args(Output):
    files: Path
    """the folder of the command's files (gpu.txt, train_ALGO.log, train_ALGO_summary.json, study.tgz)"""
    algo: str
    """the algorithm the command trained"""
    dest: str
    """the record's name under benchmarks/ (with --commit: benchmarks/DEST.json and benchmarks/DEST/)"""
    command: str
    """the command that ran on the device, for the record"""
    device_note: str = ""
    """what the record says of the device beyond the summary's name (kind, date)"""
    git_commit: str | None = None
    """the commit the GPU command ran"""

    SUFFIXES = (".json", "")  # OUT.json and the folder OUT/

    @property
    def COMMITTED(self) -> str:  # noqa: N802 - Output's name for the committed record
        return f"benchmarks/{self.dest}"

    def check(self) -> None:
        """A known algorithm, the command's files, and a plain record name."""
        check_algo(self.algo)
        missing = [n for n in ("gpu.txt", f"train_{self.algo}.log", f"train_{self.algo}_summary.json", "study.tgz")
                   if not (Path(self.files) / n).is_file()]
        if missing:
            raise ValueError(f"files={str(self.files)!r} is invalid: it lacks {', '.join(missing)}; allowed: the "
                             "folder of a gpu_stages.sh train_* command's files")
        if not self.dest or "/" in self.dest or self.dest.startswith("."):
            raise ValueError(f"dest={self.dest!r} is invalid; allowed: a file name without folders")


def check_algo(algo: str) -> None:
    """Raise ValueError unless `algo` has a goal (`GOALS`)."""
    if algo not in GOALS:
        raise ValueError(f"--algo must be one of {sorted(GOALS)}, got {algo!r}")


def at_steps(steps: np.ndarray, returns: np.ndarray, target: int) -> dict:
    """The evaluation nearest to `target` env steps: `returns` is [E, S] (evaluations x seeds).

    The result says when no evaluation was within 10% of the target (PPO's first one, at 2.05M, is
    the nearest to 1M), so the record never passes a far evaluation off as the target's."""
    i = int(np.argmin(np.abs(steps - target)))
    m, lo, hi = mean_ci(returns[i])
    out = {"env_steps": int(steps[i]), "per_seed": returns[i].tolist(), "mean": m, "ci95": [lo, hi]}
    if abs(int(steps[i]) - target) > 0.1 * target:
        out["note"] = f"no evaluation within 10% of {target:,} env steps; this is the nearest, at {int(steps[i]):,}"
    return out


def collect(files: Path, algo: str, dest: str, command: str, device_note: str, out: Path,
            git_commit: str | None = None) -> dict:
    """The record of the command's `files`, written to `out`.json with the run's files in `out`/."""
    check_algo(algo)
    summary = runs.read_json(str(files / f"train_{algo}_summary.json"))
    gpu = (files / "gpu.txt").read_text()
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp, tarfile.open(files / "study.tgz") as tar:
        tar.extractall(tmp, filter="data")
        run = Path(tmp) / "runs" / "compare" / algo
        config = runs.read_json(str(run / "config.json"))
        for name in RUN_FILES:
            if (run / name).exists():
                shutil.copy(run / name, out_dir / name)
    shutil.copy(files / f"train_{algo}.log", out_dir / "train.log")
    shutil.copy(files / "gpu.txt", out_dir / "gpu.txt")

    steps = np.asarray(summary["curve_env_steps"])
    rets = np.asarray(summary["curve_eval_return"], np.float64)  # [E, S]
    wall = np.asarray(summary["curve_wall_s"])
    compile_s = float(summary["compile_and_warmup_s"])
    goal = GOALS[algo]
    by_eval = []
    for e in range(len(steps)):
        m, lo, hi = mean_ci(rets[e])
        by_eval.append({"env_steps": int(steps[e]), "wall_s_after_compile": float(wall[e]),
                        "wall_s_with_compile": round(float(wall[e]) + compile_s, 1),
                        "mean": m, "ci95": [lo, hi], "iqm": iqm(rets[e]), "per_seed": rets[e].tolist()})
    reached = [b for b in by_eval if b["mean"] >= goal]
    record = {
        "command": command,
        "device": f"{summary['device']} ({device_note})",
        "gpu_txt": gpu,
        "packages": config.get("packages"),
        "physics_precision": runs.saved_env_options(config).get("physics_precision"),
        "git_commit": git_commit,
        "config": config,
        "goal": {"mean_deterministic_eval_return": goal, "within_s_with_compile": GOAL_WITHIN_S,
                 "first_eval_reaching_it": reached[0] if reached else None,
                 "met": bool(reached) and reached[0]["wall_s_with_compile"] <= GOAL_WITHIN_S},
        "final": by_eval[-1],
        "at_1M_env_steps": at_steps(steps, rets, 1_000_000),
        "best_mean_eval": max(by_eval, key=lambda b: b["mean"]),
        "compile_and_warmup_s": compile_s,
        "env_steps_per_s_total": summary.get("env_steps_per_s_total"),
        "updates_per_s_per_program": summary.get("updates_per_s_per_program"),
        "stopped_by": summary.get("stopped_by"),
        "by_eval": by_eval,
        "files": sorted(p.name for p in out_dir.iterdir()),
        "how_to_read": "Returns are deterministic (mean-action) evaluation returns, 10 episodes per seed, "
                       "on separate eval envs; mean and 95% percentile-bootstrap CI over the 5 seeds.",
    }
    write_json(f"{out_dir}.json", record)
    return record


def main(a: Args) -> None:
    """The record of `a.files`, written to `a.out` (resolved by `Output.validate`), and its summary line."""
    r = collect(a.files, a.algo, a.dest, a.command, a.device_note, Path(a.out), a.git_commit)
    f = r["final"]
    print(f"final {f['mean']:.0f} [{f['ci95'][0]:.0f}, {f['ci95'][1]:.0f}] at {f['env_steps']} steps; "
          f"goal met: {r['goal']['met']}; at 1M: {r['at_1M_env_steps']['mean']:.0f}"
          f" (evaluation at {r['at_1M_env_steps']['env_steps']:,} env steps)")
