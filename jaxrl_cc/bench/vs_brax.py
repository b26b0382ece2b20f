"""Benchmark on MJX Walker2d-v5: ours (N vmapped seeds, wall-clock budget) vs Brax's own trainer.

    python experiments/bench_vs_brax.py --algo sac --num-seeds 5 --budget-s 240 --brax-budget-s 240
    python experiments/bench_vs_brax.py --algo ppo --num-seeds 5 --budget-s 240 --brax-budget-s 240
    python experiments/bench_vs_brax.py --algo td3 --num-seeds 5 --budget-s 240   # Brax has no TD3
    python -m jaxrl_cc.bench vs_brax --algo sac --num-seeds 5 --budget-s 240 --brax-budget-s 240

Writes one JSON (curves of eval return against env steps and wall-clock, compile time,
throughput, device, package versions, the command). Brax's trainer runs on the *same*
environment through `jaxrl_cc.envs.brax_adapter.BraxWalker2d`: SAC with the settings of
Brax's training notebook for walker2d; PPO with the settings stated in `BRAX_PPO`.

Wall-clock: ours is reported after compilation (`curve_wall_s`) and from the start including
compilation (`curve_wall_s_total`). Brax compiles its training step inside the first training
epoch, so its curve is only available from the start of `train()` (`wall_s_total`, compilation
included) and from its first evaluation (`wall_s`, training compilation still included). The
time-to-return comparison uses the totals for both: the fair one-number comparison.

Brax 0.14 calls `jax.device_put_replicated`, removed from JAX's namespace in 0.10: it is
restored from `jax._src.api` here, for the comparison run only (never in the library).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass, field

import jax
import numpy as np
import tyro

from jaxrl_cc.runs import folder as runs, outputs, provenance, runner
from jaxrl_cc.common.atomic import replacing as atomic
from jaxrl_cc.bench.common import Output, write_json
from jaxrl_cc.envs.walker2d import DEFAULT_PHYSICS_PRECISION


@dataclass
class Args(Output):
    algo: str = "sac"
    """our algorithm (Brax's trainer exists for sac and ppo)"""
    preset: str = "default"
    num_seeds: int = 5
    """our vmapped seeds"""
    seed: int = 0
    """first seed, ours and Brax's"""
    budget_s: float = 240.0
    """wall-clock budget of our run after compilation"""
    brax_budget_s: float = 0.0
    """wall-clock budget of Brax's trainer (0 skips it)"""
    brax_seeds: int = 1
    """Brax's trainers train one seed per call: seeds run one after the other, each with the budget"""
    total_env_steps: int | None = None
    """env-step cap per seed (default: 5M off-policy, 200M on-policy; the budget stops it first)"""
    set: tyro.conf.UseAppendAction[list[str]] = field(default_factory=list)
    """overrides of our algorithm's settings, KEY=VALUE; and of our preset:"""
    num_envs: int | None = None
    updates_per_step: int | None = None
    batch_size: int | None = None
    eval_every: int | None = None
    brax_set: tyro.conf.UseAppendAction[list[str]] = field(default_factory=list)
    """overrides of Brax's settings, KEY=VALUE (ints/floats), e.g. num_envs=8 for a CPU smoke run"""
    repeats: int = 1
    """the whole comparison this many times (seeds advanced by num_seeds each time), in one command: the
    record adds each repeat's comparison and `peer`, their ratios and the interval they allow"""
    run_dir: str = "/tmp/bench_run"

    COMMITTED = "benchmarks/sac_walker2d.json"
    KINDS = {"num_seeds": "count", "seed": "index", "budget_s": "seconds", "brax_budget_s": "nonnegative",
             "brax_seeds": "count", "total_env_steps": "count", "num_envs": "count", "updates_per_step": "count",
             "batch_size": "count", "eval_every": "count", "repeats": "count"}

    def check(self) -> None:
        """Brax's trainer exists for sac and ppo only, and its overrides parse."""
        if self.brax_budget_s > 0 and self.algo not in ("sac", "ppo"):
            raise ValueError(f"--brax-budget-s: Brax has no {self.algo} trainer; allowed with --algo sac or ppo, "
                             "or pass --brax-budget-s 0")
        if self.brax_budget_s > 0:
            parse_brax_set(self.brax_set, self.algo)


class _Stop(Exception):
    pass


# Brax's training notebook, walker2d (SAC). Evaluations every 250k steps (num_evals over
# num_timesteps): an evaluation (128 episodes x 1000 steps, ~14 s on an H100, latency-bound)
# then costs Brax about the share of wall-clock that ours cost us, and the budget, checked at
# evaluations, still gets a few points.
BRAX_SAC = dict(num_timesteps=20_000_000, episode_length=1000, num_envs=128, batch_size=128,
                grad_updates_per_step=32, reward_scaling=5.0, discounting=0.997, learning_rate=6e-4,
                normalize_observations=True, num_evals=80, min_replay_size=8192, max_replay_size=1_048_576,
                num_eval_envs=128, deterministic_eval=True)
# PPO: Brax publishes no walker2d settings that reproduce on MJX; these are the notebook's
# walker2d PPO values (2048 envs, unroll 20, 32 minibatches of 512, 8 epochs, reward scaling 5,
# discount 0.997, lr 6e-4, entropy 1e-2) with an evaluation every 1M steps (on an H100 Brax
# took 130 s for its first 2.3M steps, compilation included: one evaluation per ~50 s) and
# gradient clipping at 1; truncation at 1000 steps is handled by Brax's own `truncation` mask.
BRAX_PPO = dict(num_timesteps=200_000_000, episode_length=1000, num_envs=2048, batch_size=512, unroll_length=20,
                num_minibatches=32, num_updates_per_batch=8, reward_scaling=5.0, discounting=0.997, learning_rate=6e-4,
                entropy_cost=1e-2, normalize_observations=True, num_evals=200, num_eval_envs=128,
                deterministic_eval=True, max_grad_norm=1.0)


def parse_brax_set(items: list[str], algo: str) -> dict:
    base = BRAX_SAC if algo == "sac" else BRAX_PPO
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or key not in base:
            raise ValueError(f"--brax-set {item!r}: expected KEY=VALUE with KEY one of {', '.join(base)}")
        out[key] = type(base[key])(float(value)) if not isinstance(base[key], bool) else value.lower() == "true"
    return out


def brax_train(algo: str, budget_s: float, seed: int, overrides: dict | None = None, on_eval=None) -> dict:
    """Brax's own trainer for `algo` ("sac" or "ppo") on our env; `budget_s` counts from its first evaluation
    (before training) and it stops before an evaluation period that would end past the budget.
    `on_eval(curve)`, if given, is called after each evaluation (to save a run that gets cut off)."""
    if not hasattr(jax, "device_put_replicated"):  # Brax 0.14 with JAX >= 0.10: comparison run only
        from jax._src import api

        jax.device_put_replicated = api.device_put_replicated
    if algo == "sac":
        from brax.training.agents.sac import train as trainer
        settings = dict(BRAX_SAC, **(overrides or {}), seed=seed)
    else:
        from brax.training.agents.ppo import train as trainer
        settings = dict(BRAX_PPO, **(overrides or {}), seed=seed)

    from jaxrl_cc.envs.brax_adapter import BraxWalker2d

    curve = {"env_steps": [], "eval_return": [], "wall_s": [], "wall_s_total": []}
    t0 = [None]
    start = time.perf_counter()

    def progress(step, metrics):
        now = time.perf_counter()
        if t0[0] is None:  # first call: the evaluation before training (training step not compiled yet)
            t0[0] = now
        curve["env_steps"].append(int(step))
        curve["eval_return"].append(float(metrics["eval/episode_reward"]))
        curve["wall_s"].append(now - t0[0])
        curve["wall_s_total"].append(now - start)
        print(f"brax {algo} seed {seed}: step {step} return {curve['eval_return'][-1]:.1f} "
              f"at {curve['wall_s_total'][-1]:.0f} s", flush=True)
        if on_eval is not None:
            on_eval(curve)
        # stop before an evaluation period that would end past the budget (as the runner does)
        last_period = curve["wall_s"][-1] - curve["wall_s"][-2] if len(curve["wall_s"]) > 1 else 0.0
        if outputs.budget_exhausted(now - t0[0], last_period, budget_s):
            raise _Stop

    try:
        trainer.train(environment=BraxWalker2d(), progress_fn=progress, **settings)
    except _Stop:
        pass
    curve["first_eval_s"] = (t0[0] - start) if t0[0] else None
    curve["settings"] = settings
    return curve


def time_bracket(curve_wall, curve_ret, target, start_s):
    """(earliest, latest) wall-clock at which the return can have first reached `target`.

    Evaluations are the only observations: the crossing lies after the last evaluation below
    `target` before the first one at or above it (or after `start_s`, when training began, if
    the first evaluation already is), and no later than that first one. None if never reached.
    """
    prev = start_s
    for w, r in zip(curve_wall, curve_ret):
        if r >= target:
            return (float(prev), float(w))
        prev = w
    return None


def compare(summary: dict, mean_curve: np.ndarray, brax: list[dict]) -> dict:
    """Equal-wall-clock returns and time to a common return (90% of the lower of the two best means).

    Both sides are timed from the start including compilation (`*_total`). Brax's curve is the
    mean over its seeds, cut to the shortest seed; Brax's trainer runs one seed per call, so its
    seeds run one after the other, as a user has to run them: Brax's time at evaluation k is the
    sum over its seeds of each seed's time at its evaluation k (equal work against our seeds,
    trained together in one program). With one seed each, both are one run's times.
    """
    n = min(len(b["eval_return"]) for b in brax)
    b_ret = np.mean([b["eval_return"][:n] for b in brax], axis=0)
    b_wall = np.sum([b["wall_s_total"][:n] for b in brax], axis=0)
    ours_wall = np.asarray(summary["curve_wall_s_total"])
    common = 0.9 * min(float(np.max(mean_curve)), float(np.max(b_ret)))
    horizon = min(float(ours_wall[-1]), float(b_wall[-1]))
    # what the evaluation points allow: each side's crossing lies in a bracket, so the ratio does too
    # (ours starts training after compiling; Brax's curve starts with an evaluation at step 0); the
    # time to the common return is the bracket's end, the first evaluation at or above it
    b_ours = time_bracket(ours_wall, mean_curve, common, summary["compile_and_warmup_s"])
    b_brax = time_bracket(b_wall, b_ret, common, b_wall[0])
    t_ours, t_brax = (b_ours[1] if b_ours else None), (b_brax[1] if b_brax else None)
    bounds = (b_brax[0] / b_ours[1], b_brax[1] / b_ours[0]) if (b_ours and b_brax) else None
    return {
        "timing": "wall-clock from the start of training including compilation, both sides; Brax's seeds "
                  "one after the other (its times summed over seeds)",
        "common_return": common, "ours_wall_s_to_common": t_ours, "brax_wall_s_to_common": t_brax,
        "brax_over_ours_time_ratio": (t_brax / t_ours) if (t_ours and t_brax) else None,
        "ours_crossing_bracket_s": b_ours, "brax_crossing_bracket_s": b_brax,
        "time_ratio_bounds_from_eval_points": bounds,
        "equal_wall_s": horizon,
        "ours_mean_return_at_equal_wall": float(np.interp(horizon, ours_wall, mean_curve)),
        "brax_mean_return_at_equal_wall": float(np.interp(horizon, b_wall, b_ret)),
        "ours_final_mean_return": float(mean_curve[-1]), "brax_final_mean_return": float(b_ret[-1]),
        "brax_seeds": len(brax),
    }


def summarize_repeats(comparisons: list[dict]) -> dict:
    """The time ratio (Brax / ours) to the common return over repeated comparisons, and the interval it lies in.

    Each repeat's ratio is only known to lie within the bounds its evaluation points allow
    (`time_ratio_bounds_from_eval_points`); the interval is the hull of those bounds over the repeats
    (the lowest lower bound, the highest upper bound), so it also covers run-to-run spread. A repeat in
    which a side never reached the common return has no bounds and leaves the interval undetermined.
    """
    ratios = [c.get("brax_over_ours_time_ratio") for c in comparisons]
    bounds = [c.get("time_ratio_bounds_from_eval_points") for c in comparisons]
    if not comparisons or any(b is None for b in bounds):
        return {"ratios": ratios, "bounds": bounds, "interval": None, "contains_one": None}
    lo, hi = min(b[0] for b in bounds), max(b[1] for b in bounds)
    return {"ratios": ratios, "bounds": bounds, "interval": (lo, hi), "contains_one": bool(lo <= 1.0 <= hi),
            "median_ratio": float(np.median(ratios))}


def main(args: Args) -> None:
    repeats = []
    for r in range(args.repeats):
        one = args if args.repeats == 1 else dataclasses.replace(args, seed=args.seed + r * args.num_seeds,
                                                                 run_dir=f"{args.run_dir}-repeat{r}")
        result = one_comparison(one)
        if args.repeats > 1:  # every repeat's curves and comparison, and what they allow together
            repeats.append({"seed": one.seed, "comparison": result.get("comparison"),
                            "ours": {k: result["ours"][k] for k in ("curve_wall_s_total", "curve_eval_return",
                                                                    "compile_and_warmup_s")},
                            "brax": result.get("brax")})
            result["repeats"] = repeats
            result["peer"] = summarize_repeats([x["comparison"] or {} for x in repeats])
            write_json(args.out, result)
    if args.repeats > 1:
        print(json.dumps(result["peer"], indent=1))


def one_comparison(args: Args) -> dict:
    """Ours, then Brax's seeds one after the other, and the comparison (`compare`); written to `args.out`."""
    args.check()
    brax_overrides = parse_brax_set(args.brax_set, args.algo) if args.brax_budget_s > 0 else {}
    result = {**provenance.record(), "physics_precision": DEFAULT_PHYSICS_PRECISION,
              "jax_compilation_cache_dir": os.environ.get("JAX_COMPILATION_CACHE_DIR"),
              "jax_cache_entries_before": _cache_entries(os.environ.get("JAX_COMPILATION_CACHE_DIR"))}
    total = args.total_env_steps or (200_000_000 if args.algo in ("ppo", "a2c") else 5_000_000)
    summary = runner.run(algo=args.algo, preset=args.preset, num_seeds=args.num_seeds, seed=args.seed,
                         total_env_steps=total, num_envs=args.num_envs,
                         updates_per_step=args.updates_per_step, batch_size=args.batch_size,
                         eval_every=args.eval_every, set=args.set, run_dir=args.run_dir, checkpoint=False,
                         time_budget_s=args.budget_s)
    summary["curve_wall_s_total"] = [summary["compile_and_warmup_s"] + w for w in summary["curve_wall_s"]]
    result["config"] = runs.read_config(args.run_dir)
    result["ours"] = summary
    mean_curve = np.mean(np.asarray(summary["curve_eval_return"]), axis=1)
    steps = np.asarray(summary["curve_env_steps"])
    at_1m = [i for i, s in enumerate(steps) if s >= 1_000_000]
    result["ours_return_at_1M"] = summary["curve_eval_return"][at_1m[0]] if at_1m else None
    result["ours_steps_at_1M"] = int(steps[at_1m[0]]) if at_1m else None
    write_json(args.out, result)
    if args.brax_budget_s > 0:
        result["brax"] = []
        def save_partial(curve):  # a seed in progress, in case the command is cut off
            write_json(args.out, {**result, "brax_in_progress": curve})

        for s in range(args.brax_seeds):
            result["brax"].append(brax_train(args.algo, args.brax_budget_s, args.seed + s, brax_overrides,
                                             on_eval=save_partial))
            write_json(args.out, result)
        result["comparison"] = compare(summary, mean_curve, result["brax"])
        write_json(args.out, result)
        plot_vs_brax(result, os.path.splitext(args.out)[0] + ".png")
    print(json.dumps({k: v for k, v in result.items() if k in ("comparison", "ours_return_at_1M")}, indent=1))
    return result


def plot_vs_brax(result: dict, path: str) -> None:
    """Both learning curves against wall-clock from the start (compilation included): ours as the
    mean over its seeds with each seed faint, Brax's per seed; the common return dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ours = result["ours"]
    wall = np.asarray(ours["curve_wall_s_total"])
    rets = np.asarray(ours["curve_eval_return"])  # [evals, seeds]
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot(wall, rets, color="C0", alpha=0.25, lw=1)
    ax.plot(wall, rets.mean(axis=1), "o-", color="C0", lw=2,
            label=f"jaxrl_cc {ours['algo']} (mean of {rets.shape[1]} vmapped seeds)")
    for i, b in enumerate(result.get("brax", [])):
        ax.plot(b["wall_s_total"], b["eval_return"], "s-", color="C3", lw=2,
                label=f"Brax {ours['algo']} (one seed per run)" if i == 0 else None)
    cmp = result.get("comparison")
    if cmp:
        ax.axhline(cmp["common_return"], ls="--", color="gray", lw=1,
                   label=f"common return {cmp['common_return']:.0f}")
    ax.axvline(ours["compile_and_warmup_s"], ls=":", color="C0", lw=1, label="ours: compiled, training starts")
    ax.set_xlabel("wall-clock from the start, compilation included [s]")
    ax.set_ylabel("deterministic eval return")
    ax.set_title(f"Walker2d-v5 on MJX, {result['device'].split(':')[-1]}")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    with atomic(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


def _cache_entries(path: str | None) -> int:
    """Compiled programs in the persistent compilation cache before this run (>0: compile times may be
    cache hits). Counts JAX's `*-cache` entry files only, not its `*-atime` stamps or lock file."""
    if not path or not os.path.isdir(path):
        return 0
    return sum(name.endswith("-cache") for name in os.listdir(path))
