"""TD3's three fixes, one at a time, on MJX Walker2d-v5: TD3, TD3 without each fix, and DDPG.

    python experiments/ablation_td3.py --num-seeds 5 --budget-s 90 --out benchmarks/td3_ablation
    python experiments/ablation_td3.py --num-seeds 5 --total-env-steps 500000 --parallel   # one GPU, 5 processes
    python -m jaxrl_cc.bench ablation --num-seeds 5 --budget-s 90                          # the same, by name

Each variant trains `num_seeds` vmapped seeds for the same wall-clock budget (after
compilation) and the same env-step cap. The variants differ in structure (one or two critics,
a static policy delay), so each is its own compiled program. With `--parallel` each variant is
its own process, all started at once: they compile one after another (host-bound, ~70 s each
for Walker2d) and train one after another, in the order of `--variants`, so that variant k+1
compiles while variant k trains. Training one at a time is the point: five TD3 processes
training at once on one H100 reached 270k env steps per seed in ~210 s each, ~32k env steps/s
together, while one alone makes 57k (benchmarks/td3_ablation_h100_270k.json,
td3_walker2d_8min_h100.json). `--concurrent` lets them compile and train all at once instead.
The variants are compared at equal env steps, not equal wall-clock. TD3 and TD3 without target
smoothing differ only in a numeric leaf (the noise scale), so by default (`--fuse`) they train as
one vmapped program, a sweep over `target_noise` with the same seeds: one compile fewer and a
better-filled GPU. (Every variant uses the same seed numbers, fused or not: variants of the same
network shapes start from the same parameters.)
`--merge A.json B.json` puts the variants of separate runs (a split over device commands, each of
which gets 10 minutes) into one table and plot.
Writes OUT.json (curves, final returns, bootstrap 95% CIs over seeds, and the return of each
variant at the env-step count all variants reached), OUT.md (the table) and OUT.png (mean curves
with CI bands).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from dataclasses import dataclass, field

import numpy as np

from jaxrl_cc import checkpoint, presets, provenance, runner, stats
from jaxrl_cc.bench.common import bench_command, child_env
from jaxrl_cc.bench.processes import Turns, wait_all  # noqa: F401  (part of this module's API)
from jaxrl_cc.envs.walker2d import DEFAULT_PHYSICS_PRECISION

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
    """vmapped seeds per variant"""
    budget_s: float = 90.0
    """wall-clock budget of each variant after compilation"""
    eval_every: int | None = None
    total_env_steps: int = 1_000_000
    """env-step cap per seed"""
    preset: str = "default"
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
    concurrent: bool = False
    """with --parallel: compile and train all variants at once instead of one after another"""
    turn_dir: str | None = None
    """set by --parallel for its children: the folder of the `Turns` files that order their
    compiling and training"""
    turn: int = 0
    """set by --parallel for its children: this process's place in that order"""
    deadline_s: float | None = None
    """with --parallel: seconds from the start after which variants still running are stopped and
    the finished ones merged (a command's time limit then keeps them instead of losing all)"""
    fuse: bool = True
    """train variants that differ only in numeric leaves (TD3 and TD3 without target smoothing: the
    noise scale) as one vmapped program, a sweep over target_noise with the same seeds; the others
    differ in structure (one or two critics, a static delay) and stay programs of their own"""
    merge: list[str] | None = None
    """merge these OUT.json files of earlier runs (e.g. the variants split over two device commands,
    each of which gets 10 minutes) into OUT.json/.md/.png; nothing is trained"""


def main(args: Args) -> dict:
    if args.merge:
        return merge(args.merge, args.out)
    bad = [v for v in args.variants if v not in SHORT]
    if bad or not args.variants:
        raise ValueError(f"--variants {bad or args.variants}: allowed: {', '.join(SHORT)}")
    if args.parallel:
        return _parallel(args)
    result = {**provenance.record(), "physics_precision": DEFAULT_PHYSICS_PRECISION, "variants": {}}
    base = presets.algo_config("td3", args.preset)
    turns = Turns(args.turn_dir) if args.turn_dir is not None else None
    for job in jobs(args.variants, args.fuse):
        names = [SHORT[v] for v in job]
        cfgs = [base.replace(**VARIANTS[n]) for n in names]
        for cfg in cfgs:
            cfg.validate()
        # one program for the job: a sweep over target_noise when it holds several variants
        sweep = None if len(job) == 1 else "target_noise=" + ",".join(repr(float(c.target_noise)) for c in cfgs)
        waited = {}

        def on_compiled():  # compiled: let the next one compile, then wait for the device
            if turns is not None:
                turns.done("compile", args.turn)
                waited["train_wait_s"] = turns.wait("train", args.turn)
            waited["train_start_unix"] = time.time()

        try:
            if turns is not None:
                waited["compile_wait_s"] = turns.wait("compile", args.turn)
            s = runner.run(algo="td3", preset=args.preset, num_seeds=args.num_seeds,
                           total_env_steps=args.total_env_steps, eval_every=args.eval_every,
                           run_dir=os.path.join(args.run_root, "+".join(job)), checkpoint=False,
                           time_budget_s=args.budget_s, algo_config=cfgs[0], sweep=sweep, on_compiled=on_compiled)
            waited["train_end_unix"] = time.time()
        finally:  # failed or not, the next variant's turn comes
            if turns is not None:
                turns.done("compile", args.turn)
                turns.done("train", args.turn)
        for j, name in enumerate(names):
            result["variants"][name] = _variant_result(s, j, args.num_seeds, VARIANTS[name], waited,
                                                       [n for n in names if n != name])
        _write(args.out, result)
    return result


def jobs(variants: list[str], fuse: bool) -> list[list[str]]:
    """The variants (short names) grouped into programs, in the order given.

    With `fuse`, variants of the same structure (`twin_critics`, `policy_delay`) share one vmapped
    program: they then differ only in `target_noise`, a numeric leaf (TD3 and TD3 without target
    smoothing), and train as a sweep over it with the same seeds (PRNGKey(seed + s), as in a
    separate run). Without it, one program per variant.
    """
    if not fuse:
        return [[v] for v in variants]
    groups: dict[tuple, list[str]] = {}
    for v in variants:
        change = VARIANTS[SHORT[v]]
        key = (change.get("twin_critics", True), change.get("policy_delay", 2))
        groups.setdefault(key, []).append(v)
    return list(groups.values())


def _variant_result(s: dict, j: int, num_seeds: int, change: dict, waited: dict, fused_with: list[str]) -> dict:
    """Variant j's share of a run summary whose programs are [variants x seeds] (the runner's order)."""
    cut = slice(j * num_seeds, (j + 1) * num_seeds)
    final = np.asarray(s["final_eval_return"])[cut]
    m, lo, hi = stats.mean_ci(final)
    return {"change": change, "final_return_per_seed": final.tolist(), "mean": m, "ci95": [lo, hi],
            "iqm": stats.iqm(final), "env_steps": s["env_steps_per_program"], "wall_s": s["wall_s_after_compile"],
            "curve_env_steps": s["curve_env_steps"],
            "curve_eval_return": [list(row[cut]) for row in s["curve_eval_return"]],
            "compile_s": s["compile_and_warmup_s"], "programs": s["programs"][cut],
            "fused_with": fused_with, **waited}


def _parallel(args: Args) -> dict:
    """One process per variant, all started at once (in turn unless --concurrent); merge their JSONs into OUT.json/.md/.png."""
    t0 = time.monotonic()
    procs = []
    turns = None
    if not args.concurrent:
        turn_dir = f"{args.out}.turns"
        shutil.rmtree(turn_dir, ignore_errors=True)
        turns = Turns(turn_dir)
    groups = jobs(args.variants, args.fuse)
    job_names = ["+".join(job) for job in groups]
    for k, (job, v) in enumerate(zip(groups, job_names)):
        cmd = [*bench_command("ablation"), "--variants", *job, "--no-parallel", "--num-seeds",
               str(args.num_seeds), "--budget-s", str(args.budget_s), "--total-env-steps", str(args.total_env_steps),
               "--preset", args.preset, "--out", f"{args.out}.part-{v}", "--run-root", args.run_root]
        if turns is not None:
            cmd += ["--turn-dir", turns.path, "--turn", str(k)]
        if args.eval_every is not None:
            cmd += ["--eval-every", str(args.eval_every)]
        # each variant allocates what it uses (a few GB), up to its fraction, instead of preallocating it
        env = child_env(XLA_PYTHON_CLIENT_MEM_FRACTION=str(args.memory_fraction), XLA_PYTHON_CLIENT_PREALLOCATE="false")
        log = open(f"{args.out}.part-{v}.log", "w")
        procs.append((v, subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT), log))
    # a child that dies without passing its turns on (killed, crashed in C) must not hold up the rest
    on_exit = None if turns is None else (lambda name: turns.done_all(job_names.index(name)))
    failed, stopped = wait_all([(v, p) for v, p, _ in procs], args.deadline_s, t0, on_exit=on_exit)
    for _, _, log in procs:
        log.close()
    # this parent never starts a jax backend: on a GPU that would preallocate most of the memory its
    # children need (the device is read from their JSONs)
    result = {**provenance.record(device=False), "physics_precision": DEFAULT_PHYSICS_PRECISION,
              "mode": "parallel: one process per variant sharing the device, "
                      + ("compiling and training all at once" if args.concurrent else
                         "compiling one after another and training one after another, in this order"),
              "variants": {}}
    for v in job_names:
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


def merge(paths: list[str], out: str) -> dict:
    """The variants of several ablation JSONs in one table and plot (OUT.json/.md/.png).

    For an ablation split over device commands. Every variant must have the same number of seeds
    and appear in one file only; they are listed in the order of `VARIANTS`, and compared at the
    env-step count all of them reached, as in one run. Each file's command, device and package
    versions are kept; the record's `packages` are the runs' own when every file has the same ones
    (else None: see `merged_from`), and `merge_packages` those of the process that merged them.
    """
    parts, variants, seeds = [], {}, {}
    for p in paths:
        if not os.path.exists(p):
            raise FileNotFoundError(f"--merge: {p!r} does not exist")
        with open(p) as f:
            got = json.load(f)
        parts.append({"file": p, "command": got.get("command"), "device": got.get("device"),
                      "packages": got.get("packages"), "variants": list(got.get("variants", {})), "stopped_at_deadline": got.get("stopped_at_deadline", []),
                      "failed": got.get("failed", [])})
        for name, v in got.get("variants", {}).items():
            if name in variants:
                raise ValueError(f"--merge: variant {name!r} is in both {variants[name][0]!r} and {p!r}")
            variants[name] = (p, v)
            seeds[name] = len(v["final_return_per_seed"])
    if not variants:
        raise ValueError(f"--merge: no variants in {paths}")
    if len(set(seeds.values())) > 1:
        raise ValueError(f"--merge: the variants have different numbers of seeds ({seeds}); compare like with like")
    devices = sorted({str(p["device"]) for p in parts})
    packages = [p["packages"] for p in parts]
    order = [n for n in VARIANTS if n in variants] + [n for n in variants if n not in VARIANTS]
    result = {"command": "python experiments/ablation_td3.py --merge " + " ".join(paths) + f" --out {out}",
              "device": devices[0] if len(devices) == 1 else "several: " + ", ".join(devices),
              "packages": packages[0] if all(x == packages[0] for x in packages) else None,
              "merge_packages": checkpoint.package_versions(), "mode": "merged from separate runs", "merged_from": parts,
              "variants": {n: variants[n][1] for n in order}}
    _write(out, result)
    return result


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
    # each variant against TD3 at the common steps: the difference of means and P(variant > TD3),
    # each with a bootstrap CI resampling the two groups of seeds independently (left out, and the
    # table's cells blank, when TD3 is not among the variants)
    td3_at = result["variants"].get("TD3", {}).get("at_common_steps", {}).get("per_seed")
    for name, v in result["variants"].items() if common is not None and td3_at is not None else ():
        if name == "TD3":
            continue
        d, dlo, dhi = stats.difference_ci(v["at_common_steps"]["per_seed"], td3_at)
        p, plo, phi = stats.probability_of_improvement_ci(v["at_common_steps"]["per_seed"], td3_at)
        v["at_common_steps"]["vs_td3"] = {"difference": d, "ci95": [dlo, dhi], "p_better": p, "p_ci95": [plo, phi]}
    with open(out + ".json", "w") as f:
        json.dump(result, f, indent=2)
    if common is None:
        return
    lines = [f"Device: {result['device']}. Command: `{result['command']}`", "",
             f"Deterministic eval return at {common} env steps per seed (the count every variant reached), "
             "mean over seeds with a 95% bootstrap CI. 'vs TD3' is the difference of means with its 95% bootstrap CI, "
             "and P(> TD3) the probability that a seed of the variant beats a seed of TD3 (rliable), with its CI; both "
             "resample the two groups of seeds independently. The last columns are each variant's own final "
             "evaluation.", "",
             f"| variant | return at {common} steps | 95% CI | IQM | vs TD3 [95% CI] | P(> TD3) [95% CI] | final return "
             "| final env steps/seed | train wall s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, v in result["variants"].items():
        a = v["at_common_steps"]
        vs = a.get("vs_td3")
        delta = f"{vs['difference']:+.0f} [{vs['ci95'][0]:+.0f}, {vs['ci95'][1]:+.0f}]" if vs else ""
        better = f"{vs['p_better']:.2f} [{vs['p_ci95'][0]:.2f}, {vs['p_ci95'][1]:.2f}]" if vs else ""
        lines.append(f"| {name} | {a['mean']:.0f} | [{a['ci95'][0]:.0f}, {a['ci95'][1]:.0f}] | {a['iqm']:.0f} | {delta} "
                     f"| {better} | {v['mean']:.0f} | {v['env_steps']} | {v['wall_s']:.0f} |")
    groups = []  # the variants that shared a program, each group once, in table order
    for name, v in result["variants"].items():
        group = [name] + list(v.get("fused_with", []))
        if len(group) > 1 and not any(name in g for g in groups):
            groups.append(group)
    if groups:
        lines += ["", "Trained as one vmapped program each (a sweep over target_noise with the same seeds; their "
                  "train wall s is that program's): " + "; ".join(" and ".join(g) for g in groups) + "."]
    with open(out + ".md", "w") as f:
        f.write("\n".join(lines) + "\n")
    _plot(result, common, out)


def _plot(result: dict, common: int, out: str) -> None:
    """OUT.png: the variants' mean curves with CI bands, and their returns at the common env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # left: mean curves with CI bands (markers, so a variant evaluated once still shows); right: the
    # return at the common env-step count, mean with its CI and every seed as a dot. With at most one
    # evaluation per variant the curves say nothing the right panel does not, so only it is drawn.
    names = list(result["variants"])
    curves = any(len(v["curve_env_steps"]) > 1 for v in result["variants"].values())
    if curves:
        fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4.5), gridspec_kw={"width_ratios": [3, 2]})
    else:
        fig, bx = plt.subplots(figsize=(7, 4.5))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (name, v) in enumerate(result["variants"].items()):
        color = colors[i % len(colors)]
        if curves:
            steps = np.asarray(v["curve_env_steps"])
            r = np.asarray(v["curve_eval_return"])  # [evals, seeds]
            ci = np.array([stats.mean_ci(row)[1:] for row in r])
            ax.plot(steps, r.mean(axis=1), "o-", label=name, color=color)
            if r.shape[1] > 1:
                ax.fill_between(steps, ci[:, 0], ci[:, 1], alpha=0.15, color=color)
        a = v["at_common_steps"]
        bx.errorbar([a["mean"]], [i], xerr=[[a["mean"] - a["ci95"][0]], [a["ci95"][1] - a["mean"]]], fmt="o",
                    color=color, capsize=4)
        bx.scatter(a["per_seed"], [i] * len(a["per_seed"]), color=color, alpha=0.4, s=14)
    title = "TD3 ablation on MJX Walker2d-v5 (mean, 95% bootstrap CI)"
    if curves:
        ax.set_xlabel("environment steps per seed")
        ax.set_ylabel("deterministic eval return")
        ax.set_title(title)
        ax.legend(fontsize=8)
    else:
        bx.set_title(title, fontsize=10)
    bx.set_yticks(range(len(names)), names, fontsize=8)
    bx.invert_yaxis()
    bx.set_xlabel(f"return at {common} env steps per seed (dots: seeds)")
    fig.tight_layout()
    fig.savefig(out + ".png", dpi=120)
    plt.close(fig)
