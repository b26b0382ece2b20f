"""TD3's three fixes, one at a time, on MJX Walker2d-v5: TD3, TD3 without each fix, and DDPG.

    python experiments/ablation_td3.py --num-seeds 5 --budget-s 90 --out benchmarks/td3_ablation
    python experiments/ablation_td3.py --num-seeds 5 --total-env-steps 500000 --parallel   # one GPU, 5 processes

Each variant trains `num_seeds` vmapped seeds for the same wall-clock budget (after
compilation) and the same env-step cap. The variants differ in structure (one or two critics,
a static policy delay), so each is its own compiled program. With `--parallel` the variants run
as concurrent processes sharing the device (compilation, which is host-bound, overlaps); they
are then compared at equal env steps, not equal wall-clock, so sharing the device is fair.
Writes OUT.json (curves, final returns, bootstrap 95% CIs over seeds, and the return of each
variant at the env-step count all variants reached), OUT.md (the table) and OUT.png (mean curves
with CI bands).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field

import jax
import numpy as np
import tyro

from jaxrl_cc import checkpoint, presets, runner, stats
from jaxrl_cc.algos import td3

VARIANTS = {
    "TD3": {},
    "TD3 - twin critics": {"twin_critics": False},
    "TD3 - policy delay": {"policy_delay": 1},
    "TD3 - target smoothing": {"target_noise": 0.0},
    "DDPG (all three off)": {"twin_critics": False, "policy_delay": 1, "target_noise": 0.0},
}
SHORT = dict(zip(("td3", "no_twin", "no_delay", "no_smoothing", "ddpg"), VARIANTS))


@dataclass
class Args:
    num_seeds: int = 5
    budget_s: float = 90.0
    total_env_steps: int = 1_000_000
    preset: str = "default"
    eval_every: int | None = None
    out: str = "benchmarks/td3_ablation"
    run_root: str = "/tmp/td3_ablation"
    variants: list[str] = field(default_factory=lambda: list(SHORT))
    """which variants: td3 no_twin no_delay no_smoothing ddpg"""
    parallel: bool = False
    """run each variant in its own process, all at once, on the same device"""
    memory_fraction: float = 0.16
    """with --parallel: XLA_PYTHON_CLIENT_MEM_FRACTION of each process, the most it may take (it
    allocates on demand; 5 x 0.16 leaves a fifth of the memory to the five CUDA contexts and what XLA
    allocates outside its pool)"""
    deadline_s: float | None = None
    """with --parallel: seconds from the start after which variants still running are stopped and
    the finished ones merged (a command's time limit then keeps them instead of losing all)"""


def main(args: Args) -> dict:
    bad = [v for v in args.variants if v not in SHORT]
    if bad or not args.variants:
        raise ValueError(f"--variants {bad or args.variants}: allowed: {', '.join(SHORT)}")
    if args.parallel:
        return _parallel(args)
    dev = jax.devices()[0]
    result = {"command": "python experiments/ablation_td3.py " + " ".join(sys.argv[1:]),
              "device": f"{dev.platform}:{dev.device_kind}", "packages": checkpoint.package_versions(), "variants": {}}
    base = presets.algo_config("td3", args.preset)
    for name, change in ((SHORT[v], VARIANTS[SHORT[v]]) for v in args.variants):
        cfg = base.replace(**change)
        td3.validate_config(cfg)
        s = runner.run(algo="td3", preset=args.preset, num_seeds=args.num_seeds, total_env_steps=args.total_env_steps,
                       eval_every=args.eval_every, run_dir=os.path.join(args.run_root, name.split()[0] + str(len(change))),
                       checkpoint=False, time_budget_s=args.budget_s, algo_config=cfg)
        final = np.asarray(s["final_eval_return"])
        m, lo, hi = stats.mean_ci(final)
        result["variants"][name] = {"change": change, "final_return_per_seed": final.tolist(), "mean": m,
                                    "ci95": [lo, hi], "iqm": stats.iqm(final), "env_steps": s["env_steps_per_program"],
                                    "wall_s": s["wall_s_after_compile"], "curve_env_steps": s["curve_env_steps"],
                                    "curve_eval_return": s["curve_eval_return"],
                                    "compile_s": s["compile_and_warmup_s"]}
        _write(args.out, result)
    return result


def _parallel(args: Args) -> dict:
    """One process per variant, concurrently; merge their JSONs into OUT.json/.md/.png."""
    t0 = time.monotonic()
    procs = []
    for v in args.variants:
        cmd = [sys.executable, os.path.abspath(__file__), "--variants", v, "--no-parallel", "--num-seeds",
               str(args.num_seeds), "--budget-s", str(args.budget_s), "--total-env-steps", str(args.total_env_steps),
               "--preset", args.preset, "--out", f"{args.out}.part-{v}", "--run-root", args.run_root]
        if args.eval_every is not None:
            cmd += ["--eval-every", str(args.eval_every)]
        # each variant allocates what it uses (a few GB), up to its fraction, instead of preallocating it
        env = dict(os.environ, XLA_PYTHON_CLIENT_MEM_FRACTION=str(args.memory_fraction),
                   XLA_PYTHON_CLIENT_PREALLOCATE="false")
        log = open(f"{args.out}.part-{v}.log", "w")
        procs.append((v, subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT), log))
    failed, stopped = wait_all([(v, p) for v, p, _ in procs], args.deadline_s, t0)
    for _, _, log in procs:
        log.close()
    # this parent never starts a jax backend: on a GPU that would preallocate most of the memory its
    # children need (the device is read from their JSONs)
    result = {"command": "python experiments/ablation_td3.py " + " ".join(sys.argv[1:]), "device": None,
              "packages": checkpoint.package_versions(),
              "mode": "parallel: one process per variant sharing the device", "variants": {}}
    for v in args.variants:
        part = f"{args.out}.part-{v}.json"
        if os.path.exists(part):
            with open(part) as f:
                got = json.load(f)
            result["device"] = result["device"] or got["device"]
            result["variants"].update(got["variants"])
    result["device"] = result["device"] or "unknown: no variant finished"
    if failed:
        result["failed"] = failed
    if stopped:
        result["stopped_at_deadline"] = stopped
    _write(args.out, result)
    if failed or stopped:
        raise RuntimeError(f"variants {failed} failed and {stopped} were stopped at the {args.deadline_s} s deadline; "
                           f"see {args.out}.part-VARIANT.log (the others are merged in {args.out}.json)")
    return result


def wait_all(procs: list[tuple[str, subprocess.Popen]], deadline_s: float | None, t0: float,
             grace_s: float = 10.0) -> tuple[list[str], list[str]]:
    """Wait for every process; past `deadline_s` seconds from `t0` terminate the rest (kill after `grace_s`).

    Returns `(failed, stopped)`: the names that exited non-zero on their own, and those stopped.
    """
    failed, stopped = [], []
    for name, p in procs:
        left = None if deadline_s is None else max(0.0, deadline_s - (time.monotonic() - t0))
        try:
            rc = p.wait(timeout=left)
        except subprocess.TimeoutExpired:
            p.terminate()
            try:
                p.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            stopped.append(name)
            continue
        if rc != 0:
            failed.append(name)
    return failed, stopped


def at_common_steps(result: dict) -> int | None:
    """The env-step count every variant reached (per seed), or None without variants."""
    steps = [v["curve_env_steps"][-1] for v in result["variants"].values() if v["curve_env_steps"]]
    return min(steps) if steps else None


def return_at(v: dict, step: int) -> np.ndarray:
    """Per-seed eval return at `step` env steps, linearly interpolated along the curve: [seeds]."""
    steps = np.asarray(v["curve_env_steps"], float)
    r = np.asarray(v["curve_eval_return"], float)  # [evals, seeds]
    return np.array([np.interp(step, steps, r[:, j]) for j in range(r.shape[1])])


def _write(out: str, result: dict) -> None:
    os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
    common = at_common_steps(result)
    result["common_env_steps"] = common
    for v in result["variants"].values() if common is not None else ():
        at = return_at(v, common)
        m, lo, hi = stats.mean_ci(at)
        v["at_common_steps"] = {"env_steps": common, "per_seed": at.tolist(), "mean": m, "ci95": [lo, hi],
                                "iqm": stats.iqm(at)}
    with open(out + ".json", "w") as f:
        json.dump(result, f, indent=2)
    if common is None:
        return
    ref = result["variants"].get("TD3", {}).get("at_common_steps", {}).get("mean")
    lines = [f"Device: {result['device']}. Command: `{result['command']}`", "",
             f"Deterministic eval return at {common} env steps per seed (the count every variant reached), "
             "mean over seeds with a 95% bootstrap CI; the last columns are each variant's own final evaluation.", "",
             f"| variant | return at {common} steps | 95% CI | IQM | vs TD3 | final return | final env steps/seed | train wall s |",
             "|---|---|---|---|---|---|---|---|"]
    for name, v in result["variants"].items():
        a = v["at_common_steps"]
        delta = f"{a['mean'] - ref:+.0f}" if ref is not None else ""
        lines.append(f"| {name} | {a['mean']:.0f} | [{a['ci95'][0]:.0f}, {a['ci95'][1]:.0f}] | {a['iqm']:.0f} | {delta} "
                     f"| {v['mean']:.0f} | {v['env_steps']} | {v['wall_s']:.0f} |")
    with open(out + ".md", "w") as f:
        f.write("\n".join(lines) + "\n")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, v in result["variants"].items():
        steps = np.asarray(v["curve_env_steps"])
        r = np.asarray(v["curve_eval_return"])  # [evals, seeds]
        mean = r.mean(axis=1)
        ci = np.array([stats.mean_ci(row)[1:] for row in r])
        ax.plot(steps, mean, label=name)
        if r.shape[1] > 1:
            ax.fill_between(steps, ci[:, 0], ci[:, 1], alpha=0.15)
    ax.set_xlabel("environment steps per seed")
    ax.set_ylabel("deterministic eval return")
    ax.set_title("TD3 ablation on MJX Walker2d-v5 (mean, 95% bootstrap CI)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out + ".png", dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main(tyro.cli(Args))
