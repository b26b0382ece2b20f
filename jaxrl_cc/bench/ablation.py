"""Ingredients switched off one at a time, on MJX Walker2d-v5 (`--study`):

* `td3` (the default): TD3's three fixes: TD3, TD3 without each fix, and DDPG;
* `td3_fast`, `sac_fast`: the `fast` preset's recipe (FastTD3 / FastSAC): the preset, then the preset
  with each ingredient switched back to the classic algorithm's (a scalar critic, no observation
  normalization, one exploration noise, the actor's widths for the critic, no weight decay, slow
  targets, small batches, ...), so the report says which ingredient buys what.

    python experiments/ablation_td3.py --num-seeds 5 --budget-s 90            # runs/bench/ablation-TIMESTAMP.{json,md,png}
    python experiments/ablation_td3.py --num-seeds 5 --budget-s 90 --commit   # benchmarks/td3_ablation.{json,md,png}
    python experiments/ablation_td3.py --study sac_fast --num-seeds 5 --budget-s 120 --eval-in-loop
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

import dataclasses
import json
import os
import shutil
import subprocess
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from jaxrl_cc.common import stats
from jaxrl_cc.runs import checkpoint, provenance, runner
from jaxrl_cc.training import presets
from jaxrl_cc import cli
from jaxrl_cc.common.atomic import replacing as atomic
from jaxrl_cc.common.atomic import write_text as atomic_text
from jaxrl_cc.bench.common import Output, bench_command, child_env, write_json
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
RUN_FIELDS = ("batch_size", "updates_per_step")  # variant changes that size the run rather than the Config

# the fast recipes' ingredients, each switched back to the classic algorithm's (`presets._fast_config`);
# "- large batch" keeps the samples per env step (2 x 32,768 or 8 x 8,192) in 128 updates of 512
_FAST_COMMON = {
    "- categorical critic": {"num_atoms": 0},
    "- observation normalization": {"normalize_obs": False},
    "- wide critic": {"critic_hidden_sizes": (512, 256, 128)},
    "- weight decay": {"weight_decay": 0.0},
    "- fast targets": {"tau": 0.005},
    "- large batch": {"batch_size": 512, "updates_per_step": 128},
}
FAST_TD3 = {"TD3-fast": {}, **_FAST_COMMON, "- per-env noise": {"per_env_noise": False, "exploration_noise": 0.1}}
FAST_SAC = {"SAC-fast": {}, **_FAST_COMMON, "- layer norm": {"layer_norm": False}, "- low initial temperature":
            {"init_alpha": 1.0}}
_FAST_SHORT = ("fast", "no_categorical", "no_obs_norm", "no_wide_critic", "no_weight_decay", "no_fast_targets",
               "no_large_batch")


@dataclass(frozen=True)
class Study:
    """One ablation: the algorithm, the preset of its base config, and the variants (name -> changes)."""

    algo: str
    preset: str
    variants: dict
    short: dict  # short name (for --variants) -> variant name; the first is the baseline

    @property
    def baseline(self) -> str:
        return next(iter(self.variants))


STUDIES = {
    "td3": Study("td3", "default", VARIANTS, SHORT),
    "td3_fast": Study("td3", "fast", FAST_TD3, dict(zip(_FAST_SHORT + ("no_per_env_noise",), FAST_TD3))),
    "sac_fast": Study("sac", "fast", FAST_SAC,
                      dict(zip(_FAST_SHORT + ("no_layer_norm", "no_low_temperature"), FAST_SAC))),
}


@dataclass
class Args(Output):
    study: str = "td3"
    """which ablation: td3 (its three fixes), td3_fast or sac_fast (the fast preset's ingredients)"""
    num_seeds: int = 5
    """vmapped seeds per variant"""
    budget_s: float = 90.0
    """wall-clock budget of each variant after compilation"""
    eval_every: int | None = None
    total_env_steps: int = 1_000_000
    """env-step cap per seed"""
    preset: str | None = None
    """the preset of the base config and sizes (default: the study's own: default for td3, fast for the others)"""
    eval_in_loop: bool = False
    """evaluate inside the training chunks (--eval-in-loop of the runner)"""
    env: str | None = None
    """environment (default: the preset's)"""
    run_root: str = "/tmp/td3_ablation"
    variants: list[str] | None = None
    """which variants (default: all of the study's): td3 no_twin no_delay no_smoothing ddpg for td3;
    fast no_categorical no_obs_norm no_wide_critic no_weight_decay no_fast_targets no_large_batch, and
    no_per_env_noise (td3_fast) or no_layer_norm no_low_temperature (sac_fast)"""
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

    COMMITTED = "benchmarks/td3_ablation"  # a prefix: OUT.json, OUT.md and OUT.png
    SUFFIXES = (".json", ".md", ".png")
    KINDS = {"num_seeds": "count", "budget_s": "seconds", "eval_every": "count", "total_env_steps": "count",
             "memory_fraction": "fraction", "turn": "index", "deadline_s": "seconds"}

    def check(self) -> None:
        """A known study and variants of it (or files to merge), before anything trains."""
        if self.merge is not None:
            return
        if self.study not in STUDIES:
            raise ValueError(f"--study {self.study!r}: allowed: {', '.join(STUDIES)}")
        short = STUDIES[self.study].short
        variants = list(short) if self.variants is None else self.variants
        bad = [v for v in variants if v not in short]
        if bad or not variants:
            raise ValueError(f"--variants {bad or variants}: allowed: {', '.join(short)}")
        if self.memory_fraction == 0:
            raise ValueError("memory_fraction=0 is invalid; allowed: a number in (0, 1]")


def main(args: Args) -> dict:
    if args.merge:
        return merge(args.merge, args.out)
    args.check()
    study = STUDIES[args.study]
    variants = list(study.short) if args.variants is None else args.variants
    if args.parallel:
        return _parallel(args, variants)
    preset = args.preset or study.preset
    result = {**provenance.record(), "physics_precision": DEFAULT_PHYSICS_PRECISION, "study": args.study,
              "baseline": study.baseline, "variants": {}}
    base = presets.algo_config(study.algo, preset, args.env)
    turns = Turns(args.turn_dir) if args.turn_dir is not None else None
    for job, sweep in jobs(variants, args.fuse, study, base):
        names = [study.short[v] for v in job]
        changes = study.variants[names[0]]
        waited = {}

        def on_compiled():  # compiled: let the next one compile, then wait for the device
            if turns is not None:
                turns.done("compile", args.turn)
                waited["train_wait_s"] = turns.wait("train", args.turn)
            waited["train_start_unix"] = time.time()

        try:
            if turns is not None:
                waited["compile_wait_s"] = turns.wait("compile", args.turn)
            sizes = {k: changes[k] for k in RUN_FIELDS if k in changes}
            s = runner.run(algo=study.algo, preset=preset, env=args.env, num_seeds=args.num_seeds,
                           total_env_steps=args.total_env_steps, eval_every=args.eval_every,
                           eval_in_loop=args.eval_in_loop, run_dir=os.path.join(args.run_root, "+".join(job)),
                           checkpoint=False, time_budget_s=args.budget_s, algo_config=_config(base, changes),
                           sweep=sweep, on_compiled=on_compiled, **sizes)
            waited["train_end_unix"] = time.time()
        finally:  # failed or not, the next variant's turn comes
            if turns is not None:
                turns.done("compile", args.turn)
                turns.done("train", args.turn)
        for j, name in enumerate(names):
            result["variants"][name] = _variant_result(s, j, args.num_seeds, study.variants[name], waited,
                                                       [n for n in names if n != name])
        _write(args.out, result)
    return result


def _config(base: Any, changes: dict) -> Any:
    """The base Config with a variant's changes of its fields (those sizing the run are left out), validated."""
    return base.replace(**{k: v for k, v in changes.items() if k not in RUN_FIELDS}).validate()


def jobs(variants: list[str], fuse: bool, study: Study = STUDIES["td3"], base: Any = None
         ) -> list[tuple[list[str], str | None]]:
    """The variants (short names) grouped into programs, in the order given, each with its sweep (or None).

    With `fuse`, variants whose configs and run sizes differ only in ONE numeric leaf share one vmapped
    program, a sweep over that field with the same seeds (PRNGKey(seed + s), as in a separate run):
    TD3 and TD3 without target smoothing (`target_noise`), or a fast preset and the preset without
    weight decay. Without it, or where structure differs (one or two critics, a static delay, other
    widths or sizes), one program per variant.
    """
    base = presets.algo_config(study.algo, study.preset) if base is None else base
    groups: list[dict] = []  # {"names", "field" (swept), "config" (the first's), "sizes"}
    for v in variants:
        changes = study.variants[study.short[v]]
        cfg, sizes = _config(base, changes), tuple(changes.get(k) for k in RUN_FIELDS)
        for group in groups if fuse else ():
            field_ = _one_leaf_apart(group["config"], cfg, group["field"])
            if group["sizes"] == sizes and field_ is not None:
                group["names"].append(v)
                group["field"] = field_
                break
        else:
            groups.append({"names": [v], "field": None, "config": cfg, "sizes": sizes})
    out = []
    for group in groups:
        names, field_ = group["names"], group["field"]
        if len(names) == 1:
            out.append((names, None))
            continue
        values = [getattr(_config(base, study.variants[study.short[n]]), field_) for n in names]
        out.append((names, f"{field_}=" + ",".join(repr(float(x)) for x in values)))
    return out


def _one_leaf_apart(a: Any, b: Any, field_: str | None) -> str | None:
    """The one numeric field in which configs `a` and `b` differ (which must be `field_` when given), or
    None when their static fields differ, or more than one numeric field (or none) does."""
    diff = [f.name for f in dataclasses.fields(a) if getattr(a, f.name) != getattr(b, f.name)]
    numeric = {f.name for f in dataclasses.fields(a) if f.metadata.get("pytree_node", True)}
    if len(diff) != 1 or diff[0] not in numeric or (field_ is not None and diff[0] != field_):
        return None
    return diff[0]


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


def _parallel(args: Args, variants: list[str]) -> dict:
    """One process per variant, all started at once (in turn unless --concurrent); merge their JSONs into OUT.json/.md/.png."""
    t0 = time.monotonic()
    procs = []
    turns = None
    if not args.concurrent:
        turn_dir = f"{args.out}.turns"
        shutil.rmtree(turn_dir, ignore_errors=True)
        turns = Turns(turn_dir)
    study = STUDIES[args.study]
    base = presets.algo_config(study.algo, args.preset or study.preset, args.env)
    groups = [job for job, _ in jobs(variants, args.fuse, study, base)]
    job_names = ["+".join(job) for job in groups]
    for k, (job, v) in enumerate(zip(groups, job_names)):
        cmd = [*bench_command("ablation"), "--study", args.study, "--variants", *job, "--no-parallel", "--num-seeds",
               str(args.num_seeds), "--budget-s", str(args.budget_s), "--total-env-steps", str(args.total_env_steps),
               "--preset", args.preset or study.preset, "--out", f"{args.out}.part-{v}", "--overwrite", "--run-root", args.run_root]
        if args.eval_in_loop:
            cmd += ["--eval-in-loop"]
        if args.env is not None:
            cmd += ["--env", args.env]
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
              "study": args.study, "baseline": study.baseline, "mode": "parallel: one process per variant sharing the device, "
                      + ("compiling and training all at once" if args.concurrent else
                         "compiling one after another and training one after another, in this order"),
              "variants": {}}
    for v in job_names:
        part = f"{args.out}.part-{v}.json"
        if os.path.exists(part):
            got = _read_json(part)
            result["device"] = result["device"] or got["device"]
            result["variants"].update(got["variants"])
    result["device"] = result["device"] or "unknown: no variant finished"
    if failed:
        result["failed"] = failed
    if stopped:
        result["stopped_at_deadline"] = stopped
    _write(args.out, result)
    if failed or stopped:
        raise cli.Failed(f"variants {failed} failed and {stopped} were stopped at the {args.deadline_s} s deadline; "
                           f"see {args.out}.part-VARIANT.log (the others are merged in {args.out}.json)")
    return result


def merge(paths: list[str], out: str) -> dict:
    """The variants of several ablation JSONs in one table and plot (OUT.json/.md/.png).

    For an ablation split over device commands. Every variant must have the same number of seeds
    and appear in one file only, and all files must be of one study; they are listed in the study's order, and compared at the
    env-step count all of them reached, as in one run. Each file's command, device and package
    versions are kept; the record's `packages` are the runs' own when every file has the same ones
    (else None: see `merged_from`), and `merge_packages` those of the process that merged them.
    """
    parts, variants, seeds = [], {}, {}
    for p in paths:
        if not os.path.exists(p):
            raise FileNotFoundError(f"--merge: {p!r} does not exist")
        got = _read_json(p)
        parts.append({"file": p, "study": got.get("study", "td3"), "command": got.get("command"), "device": got.get("device"),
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
    names = sorted({p["study"] for p in parts})
    if len(names) > 1:
        raise ValueError(f"--merge: the files are of different studies ({', '.join(names)}); merge one study at a time")
    study = STUDIES[names[0]]
    order = [n for n in study.variants if n in variants] + [n for n in variants if n not in study.variants]
    result = {"command": "python experiments/ablation_td3.py --merge " + " ".join(paths) + f" --out {out}",
              "study": names[0], "baseline": study.baseline,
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


def _read_json(path: str) -> dict:
    """An ablation JSON; a ValueError naming the file when it is not valid JSON (cut off while written)."""
    try:
        with open(path) as f:
            return json.load(f)
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} is not valid JSON ({err}): it was cut off while being written") from None


def _write(out: str, result: dict) -> None:
    common = at_common_steps(result)
    result["common_env_steps"] = common
    for v in result["variants"].values() if common is not None else ():
        at = return_at(v, common)
        m, lo, hi = stats.mean_ci(at)
        v["at_common_steps"] = {"env_steps": common, "per_seed": at.tolist(), "mean": m, "ci95": [lo, hi],
                                "iqm": stats.iqm(at)}
    # each variant against the baseline (the study's first variant: TD3, or the fast preset) at the
    # common steps: the difference of means and P(variant > baseline), each with a bootstrap CI
    # resampling the two groups of seeds independently (left out, and the table's cells blank, when
    # the baseline is not among the variants)
    baseline = result.setdefault("baseline", "TD3")
    base_at = result["variants"].get(baseline, {}).get("at_common_steps", {}).get("per_seed")
    for name, v in result["variants"].items() if common is not None and base_at is not None else ():
        if name == baseline:
            continue
        d, dlo, dhi = stats.difference_ci(v["at_common_steps"]["per_seed"], base_at)
        p, plo, phi = stats.probability_of_improvement_ci(v["at_common_steps"]["per_seed"], base_at)
        v["at_common_steps"]["vs_baseline"] = {"difference": d, "ci95": [dlo, dhi], "p_better": p,
                                               "p_ci95": [plo, phi]}
    write_json(out + ".json", result)
    if common is None:
        return
    lines = [f"Device: {result['device']}. Command: `{result['command']}`", "",
             f"Deterministic eval return at {common} env steps per seed (the count every variant reached), "
             f"mean over seeds with a 95% bootstrap CI. 'vs {baseline}' is the difference of means with its 95% "
             f"bootstrap CI, and P(> {baseline}) the probability that a seed of the variant beats a seed of {baseline} "
             "(rliable), with its CI; both resample the two groups of seeds independently. The last columns are each "
             "variant's own final evaluation.", "",
             f"| variant | return at {common} steps | 95% CI | IQM | vs {baseline} [95% CI] | P(> {baseline}) [95% CI] "
             "| final return "
             "| final env steps/seed | train wall s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, v in result["variants"].items():
        a = v["at_common_steps"]
        vs = a.get("vs_baseline")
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
        lines += ["", "Trained as one vmapped program each (a sweep over one numeric field with the same seeds; their "
                  "train wall s is that program's): " + "; ".join(" and ".join(g) for g in groups) + "."]
    atomic_text(out + ".md", "\n".join(lines) + "\n")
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
    title = f"{result.get('study', 'td3')} ablation on MJX Walker2d-v5 (mean, 95% bootstrap CI)"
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
    with atomic(out + ".png") as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)
