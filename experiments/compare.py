"""The comparative study of the seed paper: TD3, SAC, PPO (and DDPG/A2C) on MJX Walker2d-v5, one command.

    python experiments/compare.py                                   # GPU: 5 seeds each, default presets
    python experiments/compare.py --budget-s 100 --out benchmarks/compare
    python experiments/compare.py --quick                           # PointMass, tiny budgets: CPU minutes
    python experiments/compare.py --runs runs/td3-x runs/sac-y       # evaluate finished runs, no training

1. Train: each algorithm's N seeds in one vmapped program (`jaxrl_cc.runner.run`) into
   RUN_ROOT/ALGO, checkpointed every few evaluations. The same command run again reuses a
   finished run (summary.json) and resumes an interrupted one from its last checkpoint
   (`runner.run(resume=...)`, the training budget counting the time already spent), so a study
   longer than one device command is finished by repeating the command.
2. Evaluate: every trained seed, nominally and under every perturbation x severity of
   `jaxrl_cc.robustness` (mass, friction, actuator, obs/action noise, pushes, initial noise), in
   ONE compiled call per algorithm (`jaxrl_cc.evaluate.run_grid`, vmapped over seeds,
   perturbations and episodes; same initial states in every cell). Cached in RUN_DIR/robustness.npz.
3. Report (OUT/, rewritten after each algorithm so a cut-off run still leaves one):
   report.md (the paper's table with 95% bootstrap CIs over seeds, IQM, probability of
   improvement, sample efficiency at fixed step budgets, stability, wall-clock, robustness by
   severity, our numbers beside the paper's, every definition), report.json (every number, the
   configs, versions, device, command), learning_curves.png (return vs env steps and vs
   training wall-clock, mean and 95% CI band), robustness.png (return vs severity per perturbation).
4. Cross-simulator check (`--gym-episodes G`, Walker2d only): every trained seed's deterministic
   policy also runs in Gymnasium's CPU `Walker2d-v5` (float64 MuJoCo, `jaxrl_cc.gym_eval`) from
   the initial states of its first G nominal MJX episodes; the report puts the MJX and the
   Gymnasium return side by side. Cached in RUN_DIR/gymnasium.npz.
5. Hyperparameter sensitivity (`--sweep lr`, or `--sweep FIELD=V1,V2,...`): for each algorithm,
   seeds x values of one numeric hyperparameter trained in ONE vmapped program
   (`runner.run(sweep=...)`) into RUN_ROOT/sweep-NAME/ALGO; the report gets the final return
   against the value (sweep.png, log x axis, mean and 95% CI over seeds) and a table.
   See `resolve_sweep` for the `lr` alias.

    python experiments/compare.py --sweep lr                    # 5 learning rates around each default
    python experiments/compare.py --quick --sweep lr            # 3 values, PointMass, CPU minutes
    python experiments/compare.py --sweep actor_lr=1e-4,3e-4,1e-3   # one field (algorithms without it skipped)
"""

from __future__ import annotations

import csv
import json
import math
import os
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Any, NamedTuple

import numpy as np

# Metric definitions, quoted in the report (the paper leaves most of them undefined).
DEFINITIONS = {
    "average_return": "mean undiscounted return of the final policy (deterministic) over E nominal evaluation "
                      "episodes of at most T steps; one value per seed",
    "std_return": "standard deviation (ddof 0) of the return over the same E nominal episodes, per seed",
    "variance_return": "variance (ddof 0) of the return over the same E nominal episodes, per seed",
    "return_under_perturbation": "mean return over every perturbation x nonzero severity cell of the grid and "
                                 "its E episodes (each cell weighted equally), per seed",
    "std_under_perturbation": "standard deviation (ddof 0) of the return over all perturbed episodes pooled, per seed",
    "early_performance": "mean of the training-time deterministic eval return (metrics.csv) over the first "
                         "EARLY fraction of the algorithm's evaluations (at least one), per seed",
    "late_variance": "variance (ddof 0) of the training-time eval return over the last LATE fraction of the "
                     "evaluations (at least two), per seed",
    "max_drop": "largest fall of the training-time eval return below its running maximum, per seed",
    "std_across_seeds": "standard deviation (ddof 1) of average_return across seeds",
    "total_training_time_s": "wall-clock of the training chunks of all N seeds trained together in one vmapped "
                             "program, excluding compilation and warm-up (summary.json train_s)",
    "time_per_episode_s": "total_training_time_s per 1000 environment steps of each seed (one full-length "
                          "episode), i.e. train_s / (env_steps_per_seed / 1000); all N seeds advance in that time",
    "time_per_episode_per_seed_s": "time_per_episode_s / N (amortized over the vmapped seeds)",
    "return_at_budget": "training-time eval return at the last evaluation at or before the env-step budget "
                        "(NaN if the algorithm had no evaluation by then)",
    "iqm": "interquartile mean over seeds (Agarwal et al. 2021), with a 95% percentile-bootstrap CI",
    "probability_of_improvement": "P(X > Y) = mean over seed pairs of 1[x_i > y_j] + 0.5 * 1[x_i = y_j] "
                                  "(rliable), with a 95% bootstrap CI resampling the seeds of both",
    "ci": "95% percentile-bootstrap CI of the mean over seeds (10,000 resamples; jaxrl_cc.stats.mean_ci)",
    "gymnasium_return": "mean return over G episodes of the same deterministic policy in Gymnasium's CPU "
                        "Walker2d-v5 (float64 MuJoCo, solver 100/50), started from the initial states of the first G "
                        "nominal MJX evaluation episodes, at most T steps; one value per seed. Beside it, the MJX "
                        "return over those same G episodes, and the paired difference Gymnasium - MJX",
    "sweep_final_return": "final training-time deterministic eval return of each (seed, value) program of the "
                          "sweep run (the runner's last evaluation, metrics.csv / summary.json); mean over seeds "
                          "per value with a 95% bootstrap CI",
}

# `--sweep lr`: every learning-rate field of each algorithm, set to the same value (see resolve_sweep).
LR_FIELDS = {"sac": ("actor_lr", "critic_lr", "alpha_lr"), "td3": ("actor_lr", "critic_lr"),
             "ddpg": ("actor_lr", "critic_lr"), "ppo": ("lr",), "a2c": ("lr",)}
# default grid: multiples of the algorithm's default, log-spaced (half a decade apart)
LR_FACTORS = (0.1, 10 ** -0.5, 1.0, 10 ** 0.5, 10.0)
LR_FACTORS_QUICK = (10 ** -0.5, 1.0, 10 ** 0.5)

# The seed paper's table (Walker2d-v2, Gym, one seed each; its definitions are not given).
PAPER = {
    "td3": {"average_return": 3813.95, "std_return": 576.61, "variance_return": 332480.03,
            "return_under_perturbation": 3647.41, "std_under_perturbation": 733.57, "early_performance": 124.91,
            "late_variance": 1349864.11, "total_training_time_s": 1068.33, "time_per_episode_s": 1.06},
    "sac": {"average_return": 3116.83, "std_return": 664.44, "variance_return": 441478.84,
            "return_under_perturbation": 3134.54, "std_under_perturbation": 698.14, "early_performance": 58.94,
            "late_variance": 255100.31, "total_training_time_s": 2688.49, "time_per_episode_s": 2.06},
    "ppo": {"average_return": 1202.52, "std_return": 674.11, "variance_return": 454425.07,
            "return_under_perturbation": 329.49, "std_under_perturbation": 597.66, "early_performance": 360.79,
            "late_variance": 666714.38, "total_training_time_s": 1809.78, "time_per_episode_s": 1.81},
}

PER_SEED_METRICS = ("average_return", "std_return", "variance_return", "return_under_perturbation",
                    "std_under_perturbation", "early_performance", "late_variance", "max_drop")
PAPER_ROWS = (("average_return", "Average Return"), ("std_return", "Standard Deviation of Return"),
              ("variance_return", "Variance of Return"), ("return_under_perturbation", "Average Return under Perturbation"),
              ("std_under_perturbation", "Standard Deviation under Perturbation"),
              ("early_performance", "Early Performance"), ("late_variance", "Variance of Late Performance"),
              ("total_training_time_s", "Total Training Time (seconds)"),
              ("time_per_episode_s", "Average Time per Episode (seconds)"))


@dataclass
class Args:
    algos: tuple[str, ...] = ("td3", "sac", "ppo")
    """algorithms to train and compare (any of sac, td3, ddpg, ppo, a2c)"""
    num_seeds: int = 5
    """seeds per algorithm, trained together in one vmapped program"""
    seed: int = 0
    """first seed; seeds are seed, seed+1, ..."""
    preset: str = "default"
    """training preset of jaxrl_cc.presets: default (Walker2d, GPU), tiny, cheap (PointMass)"""
    quick: bool = False
    """the whole pipeline on a CPU in minutes: preset cheap (PointMass), <= 2 seeds, short evaluation"""
    budget_s: float | None = None
    """training wall-clock budget per algorithm, after compilation (the run stops before an evaluation
    period that would end past it)"""
    total_env_steps: list[str] = field(default_factory=list)
    """per-algorithm env-step caps, ALGO=N ..., e.g. --total-env-steps ppo=20000000 td3=500000"""
    eval_every: list[str] = field(default_factory=list)
    """per-algorithm evaluation periods in env steps, ALGO=N ..., e.g. --eval-every ppo=1000000"""
    stop_at_return: list[str] = field(default_factory=list)
    """per-algorithm target returns, ALGO=R ...: training stops after the first evaluation whose mean over
    seeds reaches R (e.g. --stop-at-return sac=4500 td3=4500 ppo=4000, the goals of their issues)"""
    buffer_size: list[str] = field(default_factory=list)
    """per-algorithm replay capacities (transitions per seed) of off-policy algorithms, ALGO=N ...,
    e.g. --buffer-size sac=5000000 (default: the preset's; a run already in RUN_ROOT with another
    capacity is an error, not silently reused)"""
    physics_precision: str = "highest"
    """precision of the matrix products in Walker2d's physics: highest (true float32, Gymnasium's error on
    every backend) or default (the backend's, TF32 on tensor-core GPUs); runs found in RUN_ROOT must match"""
    train_only: bool = False
    """train (and --slim) the runs, then stop: no evaluation, no report (a later command without it
    reuses the finished runs and evaluates them)"""
    runs: list[str] = field(default_factory=list)
    """finished run folders to compare instead of training (the algorithm is read from config.json)"""
    run_root: str = "runs/compare"
    """where the runs are trained (RUN_ROOT/ALGO) and found again on a rerun"""
    out: str | None = None
    """report folder (default RUN_ROOT/report)"""
    eval_episodes: int = 10
    """evaluation episodes per seed and perturbation cell"""
    eval_steps: int = 1000
    """maximum steps of an evaluation episode"""
    perturbations: tuple[str, ...] = ("mass", "friction", "actuator", "obs_noise", "action_noise", "push", "init_noise")
    """perturbations of the grid (each at its default severities, jaxrl_cc.robustness.SUITE)"""
    step_budgets: tuple[int, ...] = ()
    """env-step budgets for sample efficiency (default: 10, 25, 50, 100% of the shortest run)"""
    early_fraction: float = 0.1
    """early performance: the first this fraction of the training-time evaluations"""
    late_fraction: float = 0.25
    """variance of late performance: the last this fraction of the training-time evaluations"""
    checkpoint_every: int = 5
    """save the whole training state every this many evaluations (what a rerun resumes from)"""
    retrain: bool = False
    """train again from scratch even where RUN_ROOT/ALGO holds a finished or interrupted run"""
    reevaluate: bool = False
    """evaluate again even where RUN_DIR/robustness.npz or gymnasium.npz matches the evaluation settings"""
    gym_episodes: int = 3
    """cross-simulator check: episodes per seed in Gymnasium's CPU Walker2d-v5 (0 disables; at most eval_episodes)"""
    filmstrips: bool = True
    """Walker2d runs: render each algorithm's median seed, nominal and under a push, into OUT/filmstrips"""
    filmstrip_push: float = 10.0
    """push impulse (N s, one shove per second) of the perturbed filmstrip"""
    slim: bool = False
    """after training, keep only the policy of each run (policy.msgpack) and delete its checkpoint (see `slim`):
    the run folder shrinks to a few MB, to carry the study to another machine; it can no longer be resumed"""
    sweep: str | None = None
    """hyperparameter sensitivity: 'lr' (every learning rate of each algorithm, 5 values around its default;
    3 with --quick), 'lr=V1,V2,...', or 'FIELD=V1,V2,...' / 'FIELD1+FIELD2=V1,...' (algorithms without the field
    are skipped); trained into RUN_ROOT/sweep-NAME/ALGO"""
    sweep_seeds: int | None = None
    """seeds per value of the sweep (default: num_seeds); seeds x values train in one vmapped program"""


# ------------------------------------------------------------------ metrics (numpy, host side)
def _head(n: int, fraction: float, minimum: int = 1) -> int:
    return min(n, max(minimum, int(math.ceil(fraction * n))))


def max_drop(curve) -> np.ndarray:
    """Largest fall below the running maximum along axis 0: `curve [K, S] -> [S]`."""
    c = np.asarray(curve, np.float64)
    return np.max(np.maximum.accumulate(c, axis=0) - c, axis=0)


def return_at_budgets(steps, curve, budgets) -> np.ndarray:
    """Eval return at the last evaluation at or before each budget: `steps [K], curve [K, S] -> [B, S]` (NaN if none)."""
    steps, curve = np.asarray(steps), np.asarray(curve, np.float64)
    out = np.full((len(budgets), curve.shape[1]), np.nan)
    for b, budget in enumerate(budgets):
        idx = np.flatnonzero(steps <= budget)
        if idx.size:
            out[b] = curve[idx[-1]]
    return out


def per_seed_metrics(returns, cells, curve, early_fraction: float = 0.1, late_fraction: float = 0.25) -> dict[str, np.ndarray]:
    """The per-seed metrics of `DEFINITIONS`: `returns [S, P, E]` (cell 0 nominal), `curve [K, S]` -> {name: [S]}."""
    r = np.asarray(returns, np.float64)
    curve = np.asarray(curve, np.float64)
    if cells[0][0] != "none":
        raise ValueError("the first cell of the grid must be the nominal one ('none', 0)")
    nominal = r[:, 0]
    perturbed = r[:, 1:].reshape(r.shape[0], -1) if r.shape[1] > 1 else np.full_like(nominal, np.nan)
    k = curve.shape[0]
    return {
        "average_return": nominal.mean(-1),
        "std_return": nominal.std(-1),
        "variance_return": nominal.var(-1),
        "return_under_perturbation": r[:, 1:].mean(axis=(1, 2)) if r.shape[1] > 1 else perturbed[:, 0],
        "std_under_perturbation": perturbed.std(-1),
        "early_performance": curve[: _head(k, early_fraction)].mean(0),
        "late_variance": curve[k - _head(k, late_fraction, minimum=min(2, k)):].var(0),
        "max_drop": max_drop(curve),
    }


def bootstrap_ci(x, stat=np.mean, confidence: float = 0.95, num_boot: int = 10_000, seed: int = 0) -> tuple[float, float, float]:
    """`(stat(x), low, high)`: percentile bootstrap over the entries of `x [n]`; (nan, nan) CI for n < 2."""
    from jaxrl_cc import stats

    stats.check_confidence(confidence)
    x = np.asarray(x, np.float64).reshape(-1)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan"), float("nan"), float("nan")
    if stat is np.mean:
        return stats.mean_ci(x, confidence, num_boot, seed)
    value = float(stat(x))
    if x.size < 2:
        return value, float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, (num_boot, x.size))
    if stat is iqm or stat is stats.iqm:  # vectorized: the same values as stats.iqm on each resample
        boots = stats.iqm_rows(x[idx])
    else:
        boots = np.array([stat(x[i]) for i in idx])
    return (value, *stats.percentile_interval(boots, confidence))


def probability_of_improvement(x, y) -> float:
    """P(X > Y) over all pairs of seeds (`jaxrl_cc.stats.probability_of_improvement`)."""
    from jaxrl_cc import stats

    return stats.probability_of_improvement(x, y)


def probability_of_improvement_ci(x, y, num_boot: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """P(X > Y) and its 95% bootstrap CI (`jaxrl_cc.stats.probability_of_improvement_ci`)."""
    from jaxrl_cc import stats

    return stats.probability_of_improvement_ci(x, y, num_boot=num_boot, seed=seed)


def iqm(x) -> float:
    from jaxrl_cc import stats

    return stats.iqm(x)


# ------------------------------------------------------------------ run folders
def read_curves(run_dir: str) -> dict[str, Any]:
    """Learning curves of a run from metrics.csv: env_steps [K], train_s [K], wall_s [K], eval_return [K, S]."""
    from jaxrl_cc import policy_io

    labels = policy_io.read_config(run_dir)["labels"]
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        rows = list(csv.DictReader(f))
    by_step: dict[int, dict[str, dict]] = {}
    for row in rows:
        by_step.setdefault(int(float(row["env_steps"])), {})[row["program"]] = row
    steps = sorted(by_step)
    complete = [s for s in steps if all(lab in by_step[s] for lab in labels)]
    return {
        "env_steps": complete,
        "train_s": [float(by_step[s][labels[0]]["train_s"]) for s in complete],
        "wall_s": [float(by_step[s][labels[0]]["wall_s"]) for s in complete],
        "eval_return": [[float(by_step[s][lab]["eval_return"]) for lab in labels] for s in complete],
    }


def finished(run_dir: str) -> bool:
    """summary.json, metrics.csv, and the policy: the checkpoint, or policy.msgpack of a slimmed run."""
    return (all(os.path.exists(os.path.join(run_dir, p)) for p in ("summary.json", "metrics.csv"))
            and any(os.path.exists(os.path.join(run_dir, p)) for p in ("checkpoint", "policy.msgpack")))


def slim(run_dir: str) -> int:
    """Export the policy of a finished run (policy.msgpack), then delete its checkpoint; returns bytes freed.

    A slimmed run keeps everything the study reads (config, metrics, summary, evaluation
    caches, the actor parameters) in a few megabytes, so a study can be carried between
    machines run by run; it can no longer be resumed or extended.
    """
    import shutil

    from jaxrl_cc import policy_io

    if not finished(run_dir):
        raise FileNotFoundError(f"{run_dir!r} is not a finished run: nothing to slim")
    if not os.path.exists(os.path.join(run_dir, policy_io.POLICY_FILE)):
        policy_io.export_policy(run_dir)
    freed = 0
    for name in ("checkpoint", "checkpoint.old"):
        path = os.path.join(run_dir, name)
        if os.path.isdir(path):
            freed += sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(path) for f in fs)
            shutil.rmtree(path)
    return freed


def resumable(run_dir: str) -> bool:
    """An interrupted run: config.json and a complete checkpoint, but no summary.json."""
    from jaxrl_cc import checkpoint

    if finished(run_dir) or not os.path.isfile(os.path.join(run_dir, "config.json")):
        return False
    try:
        checkpoint.load_meta(os.path.join(run_dir, "checkpoint"))
    except (checkpoint.CheckpointError, FileNotFoundError):
        return False
    return True


def train(algo: str, run_dir: str, preset: str, num_seeds: int, seed: int, budget_s: float | None,
          total_env_steps: int | None, eval_every: int | None, checkpoint_every: int, retrain: bool,
          sweep: str | None = None, stop_at_return: float | None = None, buffer_size: int | None = None,
          physics_precision: str = "highest") -> str:
    """Make RUN_DIR a finished run of `algo`: "reused", "resumed" or "trained" (see the module docstring).

    `sweep` ("FIELD=V1,V2,..." as `runner.run` takes it) trains seeds x values in one program;
    a run found in RUN_DIR must have been trained with the same sweep (else a ValueError).
    """
    import shutil

    from jaxrl_cc import checkpoint, policy_io, runner

    if retrain:
        shutil.rmtree(run_dir, ignore_errors=True)
    if os.path.isfile(os.path.join(run_dir, "config.json")) and (finished(run_dir) or resumable(run_dir)):
        saved_config = policy_io.read_config(run_dir)
        saved = saved_config.get("args", {}).get("sweep")
        if (saved or None) != (sweep or None):
            raise ValueError(f"{run_dir!r} was trained with sweep={saved!r}, not {sweep!r}: pass --retrain or "
                             "another --run-root")
        kept = saved_config.get("train_config", {}).get("buffer_size")
        if buffer_size is not None and kept != buffer_size:
            raise ValueError(f"{run_dir!r} was trained with buffer_size={kept!r}, not {buffer_size!r}: pass "
                             "--retrain or another --run-root")
        kept = policy_io.run_env_options(saved_config).get("physics_precision", physics_precision)
        if kept != physics_precision:
            raise ValueError(f"{run_dir!r} was trained with physics_precision={kept!r}, not {physics_precision!r}: "
                             "pass --retrain, --physics-precision " + kept + " or another --run-root")
    if finished(run_dir):
        return "reused"
    common = dict(total_env_steps=total_env_steps, checkpoint_every=checkpoint_every, stop_at_return=stop_at_return)
    if resumable(run_dir):
        spent = checkpoint.load_meta(os.path.join(run_dir, "checkpoint")).get("wall_s", 0.0)
        left = None if budget_s is None else max(1.0, budget_s - spent)
        runner.run(resume=run_dir, time_budget_s=left, **common)
        return "resumed"
    runner.run(algo=algo, preset=preset, num_seeds=num_seeds, seed=seed, run_dir=run_dir, time_budget_s=budget_s,
               eval_every=eval_every, sweep=sweep, buffer_size=buffer_size, physics_precision=physics_precision,
               **common)
    return "trained"


# ------------------------------------------------------------------ hyperparameter sensitivity
def resolve_sweep(spec: str, algo: str, preset: str, quick: bool = False) -> tuple[tuple[str, ...], list[float]] | None:
    """`(fields, values)` of `--sweep SPEC` for one algorithm; None where the algorithm lacks the field.

    * `lr`: the alias for every learning rate of the algorithm (`LR_FIELDS`: SAC's actor,
      critic and temperature; TD3/DDPG's actor and critic; PPO/A2C's single `lr`), with the
      default grid `LR_FACTORS` (5 values, half a decade apart; `LR_FACTORS_QUICK`, 3, with
      --quick) times the preset's learning rate, to 2 significant digits.
    * `lr=V1,V2,...`: the same fields, at these values.
    * `FIELD=V1,...` or `FIELD1+FIELD2=V1,...`: those numeric config fields.

    Why the fields are *set to each value* rather than scaled by a multiplier: `runner.run`'s
    sweep vmaps over config leaves, and a tied sweep (`actor_lr+critic_lr=...`) is the
    smallest extension of it that needs no new config field in the algorithms. Every preset
    gives an algorithm's learning rates one common value, so setting them together to v is
    scaling them together by v / default; where they differ (a hand-made config) the alias
    raises instead of silently changing their ratio.
    """
    from jaxrl_cc import presets, runner

    name, _, values_text = spec.partition("=")
    name = name.strip()
    if not name:
        raise ValueError(f"--sweep {spec!r}: expected lr, lr=V1,V2,... or FIELD=V1,V2,...")
    config = presets.algo_config(algo, preset)
    if name == "lr":
        fields = LR_FIELDS[algo]
    else:
        fields = tuple(name.split("+"))
        if any(f not in runner.numeric_fields(config) for f in fields):
            return None
    if values_text:
        values = [runner.parse_value(v) for v in values_text.split(",") if v.strip()]
    elif name == "lr":
        base = {float(getattr(config, f)) for f in fields}
        if len(base) != 1:
            raise ValueError(f"--sweep lr: {algo}'s learning rates {dict((f, getattr(config, f)) for f in fields)} "
                             "differ; sweep one field explicitly (FIELD=V1,V2,...)")
        b = base.pop()
        values = [float(f"{b * f:.2g}") for f in (LR_FACTORS_QUICK if quick else LR_FACTORS)]
    else:
        raise ValueError(f"--sweep {name}: give the values ({name}=V1,V2,...); only the alias lr has a default grid")
    if len(values) < 2 or len(set(values)) != len(values):
        raise ValueError(f"--sweep {spec!r}: needs at least two distinct values, got {values}")
    if any(v <= 0 for v in values) and (name == "lr" or any(f.endswith("lr") for f in fields)):
        raise ValueError(f"--sweep {spec!r}: learning rates must be > 0, got {values}")
    return fields, values


def sweep_name(spec: str) -> str:
    """Folder-safe name of a sweep: `lr`, `actor_lr`, `actor_lr+critic_lr`."""
    return spec.partition("=")[0].strip()


def collect_sweep(run_dir: str) -> dict[str, Any]:
    """A finished sweep run's final returns by value: values [V], final_return [V, S] (rows follow the labels)."""
    from jaxrl_cc import policy_io

    cfg = policy_io.read_config(run_dir)
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    values = [float(v) for v in cfg["sweep_values"]]
    final = np.asarray(summary["final_eval_return"], np.float64)
    seeds = len(final) // len(values)  # runner order: value-major, then seeds (see runner.run's labels)
    return {"algo": cfg["algo"], "run_dir": run_dir, "fields": cfg["sweep_field"].split("+"), "values": values,
            "labels": cfg["labels"], "final_return": final.reshape(len(values), seeds).tolist(),
            "default": float(cfg["algo_config"][cfg["sweep_field"].split("+")[0]]),
            "env_steps_per_program": summary["env_steps_per_program"], "train_s": summary["train_s"],
            "compile_s": summary["compile_and_warmup_s"]}


# ------------------------------------------------------------------ evaluation caches
def _run_fingerprint(run_dir: str) -> list[Any]:
    """What ties a cached evaluation to one training run: its env steps, training time and final returns."""
    with open(os.path.join(run_dir, "summary.json")) as f:
        trained = json.load(f)
    return [trained.get("env_steps_per_program"), trained.get("train_s"), trained.get("final_eval_return")]


def _read_cache(path: str, settings: dict[str, Any], time_key: str) -> dict[str, Any] | None:
    """returns/lengths/terminated and `time_key` of the npz at `path` if it was written with `settings`, else None."""
    if not os.path.exists(path):
        return None
    with np.load(path, allow_pickle=False) as z:
        if json.loads(str(z["settings"])) != settings:
            return None
        # the device that computed it (caches written before it was recorded say None)
        device = str(z["device"]) if "device" in z.files else None
        return {"returns": z["returns"], "lengths": z["lengths"], "terminated": z["terminated"],
                time_key: float(z[time_key]), "cached": True, "device": device}


# ------------------------------------------------------------------ cross-simulator check
def gym_evaluate_run(run_dir: str, num_episodes: int, num_steps: int, seed: int, eval_episodes: int,
                     reevaluate: bool = False) -> dict[str, Any]:
    """Every program's policy in Gymnasium's Walker2d-v5 from the first `num_episodes` MJX initial states.

    The MJX evaluation (`evaluate_run`, `eval_episodes` E episodes) resets episode e with
    `split(PRNGKey(20_000 + seed), E)[e]`; the same keys give the same (qpos, qvel) here,
    loaded into Gymnasium (`num_episodes` <= E). Returns returns/lengths/terminated `[S, G]`;
    cached in RUN_DIR/gymnasium.npz.
    """
    if not 1 <= num_episodes <= eval_episodes:
        raise ValueError(f"gym episodes must be in 1..eval_episodes={eval_episodes}, got {num_episodes}")
    import jax

    from jaxrl_cc import gym_eval, policy_io

    cfg = policy_io.read_config(run_dir)
    if cfg["env"] != "walker2d":
        raise ValueError(f"{run_dir!r}: the Gymnasium check needs a Walker2d run")
    settings = {"num_episodes": num_episodes, "num_steps": num_steps, "seed": seed, "env": "Walker2d-v5",
                "eval_episodes": eval_episodes, "run": _run_fingerprint(run_dir)}
    cache = os.path.join(run_dir, "gymnasium.npz")
    hit = None if reevaluate else _read_cache(cache, settings, "gym_s")
    if hit is not None:
        return hit
    algo, config, env, actor_params = policy_io.load_actor_params(run_dir)
    t0 = time.perf_counter()
    keys = jax.random.split(jax.random.PRNGKey(20_000 + seed), eval_episodes)[:num_episodes]
    start = jax.jit(jax.vmap(env.reset))(keys)  # the initial states of evaluate.evaluate's first G episodes
    qpos, qvel = np.asarray(start.data.qpos), np.asarray(start.data.qvel)
    policy = jax.tree_util.Partial(policy_io.deterministic_act, config)
    n = len(cfg["labels"])
    results = []
    for program in range(n):
        params = jax.tree.map(lambda x: np.asarray(x[program]), actor_params)
        results.append(gym_eval.evaluate_on_gymnasium(policy, params, num_episodes, seed, num_steps,
                                                      initial_states=(qpos, qvel)))
    out = {k: np.stack([getattr(r, k) for r in results]) for k in ("returns", "lengths", "terminated")}
    gym_s = time.perf_counter() - t0
    np.savez(cache, **out, settings=json.dumps(settings), gym_s=gym_s)
    return {**out, "gym_s": gym_s, "cached": False}


def _parse_per_algo(items: list[str], what: str, cast=lambda v: int(float(v))) -> dict[str, Any]:
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--{what} expects ALGO=N, got {item!r}")
        algo, value = item.split("=", 1)
        try:
            out[algo] = cast(value)
        except ValueError:
            raise ValueError(f"--{what} {item!r}: N must be a number") from None
        if not math.isfinite(out[algo]):
            raise ValueError(f"--{what} {item!r}: N must be finite")
    return out


def _cached_evaluation(run_dir: str, cells: list, num_episodes: int, num_steps: int, seed: int,
                       reevaluate: bool) -> tuple[dict, str, dict[str, Any] | None]:
    """`(settings, cache path, cached result or None)` of a grid evaluation of `run_dir` in RUN_DIR/robustness.npz."""
    settings = {"cells": [list(c) for c in cells], "num_episodes": num_episodes, "num_steps": num_steps, "seed": seed,
                "run": _run_fingerprint(run_dir)}
    cache = os.path.join(run_dir, "robustness.npz")
    return settings, cache, None if reevaluate else _read_cache(cache, settings, "eval_s")


class GridInputs(NamedTuple):
    """What a run's grid evaluation runs on: loaded once (a run's checkpoint can hold gigabytes)."""
    env: Any
    policy: Any  # jax.tree_util.Partial of policy_io.deterministic_act
    actor_params: Any  # leaves [S, ...]
    key: Any
    compiled: Any = None  # the grid's program compiled ahead of time (precompile_evaluations), or None


def _grid_inputs(run_dir: str, seed: int) -> GridInputs:
    import jax

    from jaxrl_cc import policy_io

    _, config, env, actor_params = policy_io.load_actor_params(run_dir)
    policy = jax.tree_util.Partial(policy_io.deterministic_act, config)
    return GridInputs(env, policy, actor_params, jax.random.PRNGKey(20_000 + seed))


def precompile_evaluations(run_dirs: list[str], cells_names: tuple[str, ...], num_episodes: int, num_steps: int,
                           seed: int, reevaluate: bool = False) -> dict[str, GridInputs]:
    """On an accelerator, compile the grid of every finished run still to evaluate, all at once.

    Each run's grid is its own program (its own network shapes), and an MJX grid compiles for
    about a minute on the host while the device waits; traced here one after another, they
    compile in threads (XLA compiles outside the GIL), so their compiles overlap. Returns
    `{run_dir: GridInputs}` with the compiled program, for `evaluate_run(inputs=...)`; `{}` on
    the CPU, where the host's cores also run the programs and overlapping compiles only slows
    them (as in the runner).
    """
    import jax

    if jax.default_backend() == "cpu":
        return {}
    from concurrent.futures import ThreadPoolExecutor

    from jaxrl_cc import evaluate, robustness

    perts, cells = robustness.grid(cells_names)
    inputs, lowered = {}, {}
    for run_dir in run_dirs:
        if not finished(run_dir):
            continue
        if _cached_evaluation(run_dir, cells, num_episodes, num_steps, seed, reevaluate)[2] is not None:
            continue
        inputs[run_dir] = g = _grid_inputs(run_dir, seed)
        lowered[run_dir] = evaluate.lower_grid(g.env, g.policy, g.actor_params, g.key, perts, num_episodes, num_steps)
    if not lowered:
        return {}
    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=len(lowered)) as pool:
        futures = {d: pool.submit(low.compile) for d, low in lowered.items()}
        compiled = {d: inputs[d]._replace(compiled=f.result()) for d, f in futures.items()}
    print(f"compiled the evaluation grids of {len(compiled)} runs at once in {time.perf_counter() - t0:.1f} s",
          flush=True)
    return compiled


def evaluate_run(run_dir: str, cells_names: tuple[str, ...], num_episodes: int, num_steps: int, seed: int,
                 reevaluate: bool = False, inputs: GridInputs | None = None) -> dict[str, Any]:
    """Every program of the run, nominal and under the grid, in one compiled call; cached in RUN_DIR/robustness.npz.

    `inputs` (from `precompile_evaluations`) holds the run's loaded policy and its grid's program,
    compiled ahead of time; None loads the policy here and compiles the grid in `run_grid`.
    """
    import jax

    from jaxrl_cc import checkpoint, evaluate, policy_io, robustness

    perts, cells = robustness.grid(cells_names)
    settings, cache, hit = _cached_evaluation(run_dir, cells, num_episodes, num_steps, seed, reevaluate)
    if hit is not None:
        return {**hit, "cells": cells}
    g = inputs or _grid_inputs(run_dir, seed)
    s = jax.tree_util.tree_leaves(g.actor_params)[0].shape[0]
    name = policy_io.read_config(run_dir)["algo"]  # not algo.__name__: ddpg runs td3's module, a2c ppo's
    device = checkpoint.device_label()
    print(f"[{name}] evaluating {s} seeds x {len(cells)} cells x {num_episodes} episodes x {num_steps} steps "
          f"({s * len(cells) * num_episodes * num_steps:,} env steps) in one compiled call on "
          f"{device.split(':')[0]} (no progress is shown until it returns)", flush=True)
    t0 = time.perf_counter()
    result = evaluate.run_grid(g.env, g.policy, g.actor_params, g.key, perts, num_episodes, num_steps,
                               compiled=g.compiled)
    eval_s = time.perf_counter() - t0
    np.savez(cache, returns=result.returns, lengths=result.lengths, terminated=result.terminated,
             settings=json.dumps(settings), eval_s=eval_s, device=device)
    return {"returns": result.returns, "lengths": result.lengths, "terminated": result.terminated, "cells": cells,
            "eval_s": eval_s, "cached": False, "device": device}


def collect(run_dir: str, evaluation: dict[str, Any]) -> dict[str, Any]:
    """The raw inputs of the report for one algorithm: evaluation arrays, curves, timings, configs."""
    from jaxrl_cc import policy_io

    cfg = policy_io.read_config(run_dir)
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    return {"algo": cfg["algo"], "run_dir": run_dir, "labels": cfg["labels"], "env": cfg["env"],
            "preset": cfg["preset"], "device": cfg.get("device"), "algo_config": cfg["algo_config"],
            "train_config": cfg["train_config"], "curves": read_curves(run_dir),
            "train_s": summary["train_s"], "compile_s": summary["compile_and_warmup_s"],
            "env_steps_per_seed": summary["env_steps_per_program"],
            "env_steps_per_s_total": summary.get("env_steps_per_s_total"),
            "returns": np.asarray(evaluation["returns"]).tolist(),
            "lengths": np.asarray(evaluation["lengths"]).tolist(),
            "terminated": np.asarray(evaluation["terminated"]).tolist(),
            "cells": [list(c) for c in evaluation["cells"]], "eval_s": evaluation["eval_s"],
            "eval_device": evaluation.get("device")}


def median_program(returns) -> int:
    """The program (seed) whose mean nominal return is the median one: `returns [S, P, E]`, cell 0 nominal.

    With an even number of seeds, the lower of the two middle seeds.
    """
    per_seed = np.asarray(returns, float)[:, 0].mean(axis=-1)
    return int(np.argsort(per_seed, kind="stable")[(len(per_seed) - 1) // 2])


def render_filmstrips(run_dir: str, out: str, returns, push: float = 10.0, num_steps: int = 1000,
                      width: int = 320, height: int = 240) -> dict[str, Any]:
    """Filmstrips (and videos) of the run's median seed, nominal and under pushes, under OUT/filmstrips.

    Returns {"program", "label", "nominal": {...}, "push": {...}} with paths relative to `out`,
    or {"error": message} when no OpenGL context can be made (the report says so; nothing else fails).
    """
    from jaxrl_cc import policy_io, render

    program = median_program(returns)
    cfg = policy_io.read_config(run_dir)
    label = cfg["labels"][program]
    res: dict[str, Any] = {"program": program, "label": label}
    folder = os.path.join(out, "filmstrips")
    render.make_perturbation("push", push)  # a bad severity fails before the checkpoint is read
    algo, config, env, actor_params = policy_io.load_actor_params(run_dir)  # once, for both episodes
    policy, _ = policy_io.policy_from_params(algo, config, actor_params, program)
    try:
        for key, pert, sev in (("nominal", None, 0.0), ("push", "push", push)):
            r = render.render_policy(policy, env, folder, f"{cfg['algo']}_{label}", pert, sev, num_steps,
                                     width, height, progress=False)
            res[key] = {"filmstrip": os.path.relpath(r.filmstrip, out), "video": os.path.relpath(r.video, out),
                        "return": r.episode_return, "length": r.episode_length, "fell": r.terminated}
    except render.RenderUnavailable as err:
        return {"error": str(err)}
    return res


def render_filmstrip_section(A: dict[str, Any]) -> list[str]:
    have = {n: a["filmstrips"] for n, a in A.items() if a.get("filmstrips")}
    if not have:
        return []
    lines = ["## Watch the walkers: median seed, nominal and pushed", "",
             "Each algorithm's median seed (by mean nominal return), one deterministic episode from the same "
             "initial state, nominal and with a shove on the torso every second.", ""]
    for n, f in have.items():
        if "error" in f:
            lines += [f"**{n}**: not rendered ({f['error']})", ""]
            continue
        for key in ("nominal", "push"):
            r = f[key]
            lines += [f"**{n}**, {f['label']}, {key}: return {r['return']:.0f}, {r['length']} steps"
                      f"{' (fell)' if r['fell'] else ''} ([video]({r['video']}))", "",
                      f"![{n} {key}]({r['filmstrip']})", ""]
    return lines


# ------------------------------------------------------------------ the report
def analyse(study: dict[str, Any], early_fraction: float = 0.1, late_fraction: float = 0.25,
            step_budgets: tuple[int, ...] = ()) -> dict[str, Any]:
    """Every number of the report from the raw `study` ({"meta": ..., "algos": {name: collect(...)}})."""
    from jaxrl_cc import robustness

    algos = study["algos"]
    shortest = min(a["curves"]["env_steps"][-1] for a in algos.values())
    budgets = list(step_budgets) or sorted({int(shortest * f) for f in (0.1, 0.25, 0.5, 1.0)})
    out: dict[str, Any] = {"step_budgets": budgets, "algos": {}, "probability_of_improvement": {}}
    per_seed = {}
    for name, a in algos.items():
        cells = [tuple(c) for c in a["cells"]]
        curve = np.asarray(a["curves"]["eval_return"], np.float64)  # [K, S]
        m = per_seed_metrics(a["returns"], cells, curve, early_fraction, late_fraction)
        per_seed[name] = m
        n = len(a["labels"])
        res = {k: dict(zip(("mean", "low", "high"), bootstrap_ci(v)), per_seed=v.tolist()) for k, v in m.items()}
        res["iqm_average_return"] = dict(zip(("mean", "low", "high"), bootstrap_ci(m["average_return"], iqm)))
        res["iqm_return_under_perturbation"] = dict(zip(("mean", "low", "high"),
                                                        bootstrap_ci(m["return_under_perturbation"], iqm)))
        res["std_across_seeds"] = float(np.std(m["average_return"], ddof=1)) if n > 1 else float("nan")
        res["total_training_time_s"] = a["train_s"]
        res["compile_s"] = a["compile_s"]
        res["time_per_episode_s"] = a["train_s"] / max(a["env_steps_per_seed"] / 1000.0, 1e-9)
        res["time_per_episode_per_seed_s"] = res["time_per_episode_s"] / n
        res["eval_s"] = a["eval_s"]
        res["train_device"], res["eval_device"] = a.get("device"), a.get("eval_device")
        res["num_seeds"] = n
        res["env_steps_per_seed"] = a["env_steps_per_seed"]
        at = return_at_budgets(a["curves"]["env_steps"], curve, budgets)
        res["return_at_budget"] = [dict(zip(("mean", "low", "high"), bootstrap_ci(row)), budget=b,
                                        per_seed=row.tolist()) for b, row in zip(budgets, at)]
        seed_cell_means = np.asarray(a["returns"], np.float64).mean(-1)  # [S, P]
        curves = robustness.by_perturbation(seed_cell_means, cells, axis=1)
        res["robustness"] = {}
        for p, (sev, v) in curves.items():  # v [S, K]
            ci = [bootstrap_ci(v[:, i]) for i in range(len(sev))]
            res["robustness"][p] = {"severities": sev.tolist(), "mean": [c[0] for c in ci],
                                    "ci": [list(c[1:]) for c in ci], "per_seed": v.tolist()}
        res["fall_rate_nominal"] = float(np.asarray(a["terminated"], np.float64)[:, 0].mean())
        if a.get("gym") is not None:
            res["gymnasium"] = gym_analysis(a["gym"], a["returns"])
        out["algos"][name] = res
    for x in algos:
        for y in algos:
            if x != y:
                out["probability_of_improvement"][f"{x}>{y}"] = {
                    k: dict(zip(("p", "low", "high"), probability_of_improvement_ci(per_seed[x][k], per_seed[y][k])))
                    for k in ("average_return", "return_under_perturbation")}
    if study.get("sweep"):
        out["sweep"] = sweep_analysis(study["sweep"])
    return out


def _ci_dict(x) -> dict[str, float]:
    return dict(zip(("mean", "low", "high"), bootstrap_ci(x)))


def gym_analysis(gym: dict[str, Any], mjx_returns) -> dict[str, Any]:
    """Gymnasium vs MJX on the same G initial states: per-seed means, their CIs and the paired difference."""
    g = np.asarray(gym["returns"], np.float64)  # [S, G]
    m = np.asarray(mjx_returns, np.float64)[:, 0, : g.shape[1]]  # nominal cell, the same first G episodes
    return {"episodes": int(g.shape[1]), "gym_return": {**_ci_dict(g.mean(1)), "per_seed": g.mean(1).tolist()},
            "mjx_return": {**_ci_dict(m.mean(1)), "per_seed": m.mean(1).tolist()},
            "difference": {**_ci_dict((g - m).mean(1)), "per_seed": (g - m).mean(1).tolist()},
            "gym_length": float(np.asarray(gym["lengths"], np.float64).mean()),
            "gym_fall_rate": float(np.asarray(gym["terminated"], np.float64).mean()),
            "gym_s": gym.get("gym_s")}


def sweep_analysis(sweep: dict[str, Any]) -> dict[str, Any]:
    """Per algorithm and value: mean final return over seeds with a 95% bootstrap CI; best and worst value."""
    out = {"spec": sweep["spec"], "name": sweep["name"], "skipped": dict(sweep.get("skipped", {})), "algos": {}}
    for name, a in sweep["algos"].items():
        r = np.asarray(a["final_return"], np.float64)  # [V, S]
        ci = [bootstrap_ci(row) for row in r]
        means = np.array([c[0] for c in ci])
        best, worst = int(np.nanargmax(means)), int(np.nanargmin(means))
        out["algos"][name] = {"fields": a["fields"], "values": a["values"], "default": a.get("default"),
                              "mean": means.tolist(), "ci": [list(c[1:]) for c in ci], "per_seed": r.tolist(),
                              "num_seeds": int(r.shape[1]), "env_steps_per_program": a["env_steps_per_program"],
                              "best_value": a["values"][best], "best_mean": float(means[best]),
                              "worst_value": a["values"][worst], "worst_mean": float(means[worst]),
                              "spread": float(means[best] - means[worst]), "train_s": a["train_s"]}
    return out


def _fmt(v: float) -> str:
    if v is None or not np.isfinite(v):
        return "nan"
    return f"{v:.3g}" if abs(v) < 100 else f"{v:,.0f}"


def _ci(d: dict) -> str:
    lo, hi = d.get("low"), d.get("high")
    return f"{_fmt(d['mean'])} [{_fmt(lo)}, {_fmt(hi)}]" if lo is not None and np.isfinite(lo) else _fmt(d["mean"])


def render_markdown(study: dict[str, Any], an: dict[str, Any]) -> str:
    meta, names = study["meta"], list(an["algos"])
    A = an["algos"]
    head = "| metric | " + " | ".join(names) + " |\n|---|" + "---|" * len(names)
    lines = [f"# Comparative study: {', '.join(n.upper() for n in names)} on {meta.get('env', '?')}", "",
             f"Command: `{meta.get('command', '')}`  ", f"Report written on: {meta.get('device', '?')} (each run's training and evaluation device: "
             "Wall-clock table); "
             f"written {meta.get('time', '')}; packages: {meta.get('packages', {})}", "",
             f"Evaluation: {meta.get('eval_episodes')} episodes of at most {meta.get('eval_steps')} steps per seed and "
             f"cell; {meta.get('num_cells', '?')} cells (nominal + perturbations x severities), deterministic policy, "
             "the same initial states and noise draws in every cell. Every value is the mean over seeds with a 95% "
             "bootstrap CI in brackets unless stated.", "",
             "## The paper's table", "", head]
    for key, label in PAPER_ROWS:
        if key in ("total_training_time_s", "time_per_episode_s"):
            lines.append(f"| {label} | " + " | ".join(_fmt(A[n][key]) for n in names) + " |")
        else:
            lines.append(f"| {label} | " + " | ".join(_ci(A[n][key]) for n in names) + " |")
    lines += ["| IQM of Average Return | " + " | ".join(_ci(A[n]["iqm_average_return"]) for n in names) + " |",
              "| IQM of Return under Perturbation | " + " | ".join(_ci(A[n]["iqm_return_under_perturbation"]) for n in names) + " |",
              "| seeds x env steps per seed | " + " | ".join(f"{A[n]['num_seeds']} x {A[n]['env_steps_per_seed']:,}" for n in names) + " |",
              "", "## Side by side with the paper (Walker2d-v2, Gym, one seed each)", "",
              "| metric | " + " | ".join(f"{n} (ours) | {n} (paper)" for n in names) + " |",
              "|---|" + "---|---|" * len(names)]
    for key, label in PAPER_ROWS:
        cells = []
        for n in names:
            ours = A[n][key]["mean"] if isinstance(A[n][key], dict) else A[n][key]
            paper = PAPER.get(n, {}).get(key)
            cells += [_fmt(ours), _fmt(paper) if paper is not None else "-"]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "## Sample efficiency: eval return at fixed env-step budgets (per seed)", "",
              "Each cell is the training-time evaluation at or before the budget (the last one not past it); "
              "'no evaluation yet' where the run had none that early.", "",
              "| env steps | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]

    def at_budget(d: dict) -> str:
        return _ci(d) if np.isfinite(d["mean"]) else "no evaluation yet"

    for i, b in enumerate(an["step_budgets"]):
        lines.append(f"| {b:,} | " + " | ".join(at_budget(A[n]["return_at_budget"][i]) for n in names) + " |")
    lines += ["", "## Stability", "", head,
              "| std of average return across seeds | " + " | ".join(_fmt(A[n]["std_across_seeds"]) for n in names) + " |",
              "| largest drop below the running best (training curve) | " + " | ".join(_ci(A[n]["max_drop"]) for n in names) + " |",
              "| variance of late performance | " + " | ".join(_ci(A[n]["late_variance"]) for n in names) + " |",
              "| fraction of nominal episodes that fell | " + " | ".join(_fmt(A[n]["fall_rate_nominal"]) for n in names) + " |",
              "", "## Wall-clock", "", head,
              "| trained on | " + " | ".join(str(A[n]["train_device"]) for n in names) + " |",
              "| evaluated on (robustness grid) | " + " | ".join(str(A[n]["eval_device"] or "not recorded")
                                                        for n in names) + " |",
              "| compile + warm-up (s) | " + " | ".join(_fmt(A[n]["compile_s"]) for n in names) + " |",
              "| training, all seeds together (s) | " + " | ".join(_fmt(A[n]["total_training_time_s"]) for n in names) + " |",
              "| per 1000 env steps of every seed (s) | " + " | ".join(_fmt(A[n]["time_per_episode_s"]) for n in names) + " |",
              "| per 1000 env steps, amortized per seed (s) | " + " | ".join(_fmt(A[n]["time_per_episode_per_seed_s"]) for n in names) + " |",
              "| robustness evaluation, compile + run (s) | " + " | ".join(_fmt(A[n]["eval_s"]) for n in names) + " |",
              "", "## Probability of improvement (rliable), per-seed values", "",
              "| X > Y | P on average return | P on return under perturbation |", "|---|---|---|"]
    for pair, d in an["probability_of_improvement"].items():
        lines.append(f"| {pair} | " + " | ".join(
            f"{d[k]['p']:.2f} [{_fmt(d[k]['low'])}, {_fmt(d[k]['high'])}]" for k in ("average_return", "return_under_perturbation")) + " |")
    lines += ["", "## Robustness: return by perturbation and severity", ""]
    first = A[names[0]]["robustness"]
    from jaxrl_cc import robustness

    for p in first:
        unit = robustness.SUITE[p].unit if p in robustness.SUITE else ""
        lines += [f"**{p}** (severity: {unit})", "", "| severity | " + " | ".join(names) + " |",
                  "|---|" + "---|" * len(names)]
        for i, s in enumerate(first[p]["severities"]):
            row = []
            for n in names:
                r = A[n]["robustness"].get(p)
                row.append(_ci({"mean": r["mean"][i], "low": r["ci"][i][0], "high": r["ci"][i][1]}) if r else "-")
            lines.append(f"| {s:g} | " + " | ".join(row) + " |")
        lines.append("")
    lines += render_gym_section(meta, A)
    lines += render_filmstrip_section({n: study["algos"][n] for n in names})
    if an.get("sweep") and (an["sweep"]["algos"] or an["sweep"]["skipped"]):
        lines += render_sweep_section(an["sweep"])
    lines += ["## Definitions", ""]
    early, late = meta.get("early_fraction", 0.1), meta.get("late_fraction", 0.25)
    for k, v in DEFINITIONS.items():
        lines.append(f"- **{k}**: {v.replace('EARLY', f'{early:g}').replace('LATE', f'{late:g}')}")
    for note in meta.get("notes", []):
        lines += ["", f"Note: {note}"]
    return "\n".join(lines) + "\n"


def render_gym_section(meta: dict[str, Any], A: dict[str, Any]) -> list[str]:
    lines = ["## Cross-simulator check: MJX vs Gymnasium (CPU MuJoCo, float64)", ""]
    names = [n for n in A if "gymnasium" in A[n]]
    if not names:
        return lines + [f"Skipped: {meta.get('gym_note') or 'no Gymnasium evaluation in this study.'}", ""]
    if meta.get("gym_note"):
        lines += [f"Note: {meta['gym_note']}", ""]
    g0 = A[names[0]]["gymnasium"]
    lines += [f"The same deterministic policy of every seed, from the initial states of its first {g0['episodes']} "
              f"nominal MJX episodes, at most {meta.get('eval_steps')} steps, in MJX (float32, solver 8/8) and in "
              "Gymnasium's `Walker2d-v5` (float64, solver 100/50). Mean over seeds [95% bootstrap CI].", "",
              "| algorithm | MJX return | Gymnasium return | Gymnasium - MJX (paired) | Gymnasium episode length | "
              "Gymnasium falls |", "|---|---|---|---|---|---|"]
    for n in names:
        g = A[n]["gymnasium"]
        lines.append(f"| {n} | {_ci(g['mjx_return'])} | {_ci(g['gym_return'])} | {_ci(g['difference'])} | "
                     f"{_fmt(g['gym_length'])} | {_fmt(g['gym_fall_rate'])} |")
    return lines + [""]


def render_sweep_section(sw: dict[str, Any]) -> list[str]:
    lines = [f"## Hyperparameter sensitivity: final return against `{sw['name']}`", "",
             "![final return against the swept value](sweep.png)", "",
             "Per algorithm, every seed x value trained in one vmapped program; the final training-time "
             "deterministic eval return, mean over seeds [95% bootstrap CI]. Swept fields (set together to the "
             "value): " + "; ".join(f"{n}: {', '.join(a['fields'])}" for n, a in sw["algos"].items()) + ".", "",
             "| algorithm | value | x default | final return | seeds |", "|---|---|---|---|---|"]
    for n, a in sw["algos"].items():
        for i, v in enumerate(a["values"]):
            rel = f"{v / a['default']:.3g}" if a.get("default") else "-"
            mark = " (default)" if a.get("default") is not None and math.isclose(v, a["default"], rel_tol=1e-6) else ""
            lines.append(f"| {n} | {v:.3g}{mark} | {rel} | "
                         f"{_ci({'mean': a['mean'][i], 'low': a['ci'][i][0], 'high': a['ci'][i][1]})} | {a['num_seeds']} |")
    lines += ["", "| algorithm | best value | best mean | worst value | worst mean | spread (best - worst) |",
              "|---|---|---|---|---|---|"]
    for n, a in sw["algos"].items():
        lines.append(f"| {n} | {a['best_value']:.3g} | {_fmt(a['best_mean'])} | {a['worst_value']:.3g} | "
                     f"{_fmt(a['worst_mean'])} | {_fmt(a['spread'])} |")
    for n, why in sw.get("skipped", {}).items():
        lines.append(f"\n{n}: not swept ({why})")
    return lines + [""]


def plot_sweep(path: str, sw: dict[str, Any]) -> None:
    """Final return against the swept value (log x axis), one line per algorithm, 95% CI band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for n, a in sw["algos"].items():
        x, mean, ci = np.asarray(a["values"]), np.asarray(a["mean"]), np.asarray(a["ci"], np.float64)
        (line,) = ax.plot(x, mean, marker="o", label=f"{n} ({a['num_seeds']} seeds; {'+'.join(a['fields'])})")
        if np.isfinite(ci).all():
            ax.fill_between(x, ci[:, 0], ci[:, 1], color=line.get_color(), alpha=0.2)
        if a.get("default"):
            ax.axvline(a["default"], color=line.get_color(), ls=":", lw=1)
    ax.set_xscale("log")
    ax.set_xlabel(f"{sw['name']} (dotted: each algorithm's default)")
    ax.set_ylabel("final deterministic eval return")
    ax.set_title(f"Sensitivity to {sw['name']} (mean, 95% bootstrap CI over seeds)", fontsize=10)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_learning_curves(path: str, study: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for name, a in study["algos"].items():
        c = a["curves"]
        r = np.asarray(c["eval_return"], np.float64)  # [K, S]
        ci = np.array([bootstrap_ci(row, num_boot=2000)[1:] for row in r])
        for ax, x in zip(axes, (np.asarray(c["env_steps"]), np.asarray(c["train_s"]))):
            (line,) = ax.plot(x, r.mean(1), label=f"{name} ({r.shape[1]} seeds)")
            if r.shape[1] > 1:
                ax.fill_between(x, ci[:, 0], ci[:, 1], color=line.get_color(), alpha=0.2)
    axes[0].set_xlabel("environment steps per seed")
    axes[1].set_xlabel("training wall-clock, all seeds together (s)")
    for ax in axes:
        ax.set_ylabel("deterministic eval return")
        ax.legend(fontsize=8)
    fig.suptitle(f"Learning curves on {study['meta'].get('env', '?')} (mean, 95% bootstrap CI over seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_robustness(path: str, an: dict[str, Any]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxrl_cc import robustness

    names = list(an["algos"])
    perts = list(an["algos"][names[0]]["robustness"])
    cols = min(4, max(1, len(perts)))
    rows = max(1, math.ceil(len(perts) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.0 * rows), squeeze=False)
    for ax, p in zip(axes.flat, perts):
        for n in names:
            r = an["algos"][n]["robustness"].get(p)
            if r is None:
                continue
            sev, mean, ci = np.asarray(r["severities"]), np.asarray(r["mean"]), np.asarray(r["ci"], np.float64)
            (line,) = ax.plot(sev, mean, marker="o", ms=3, label=n)
            if np.isfinite(ci).all():
                ax.fill_between(sev, ci[:, 0], ci[:, 1], color=line.get_color(), alpha=0.2)
        unit = robustness.SUITE[p].unit if p in robustness.SUITE else ""
        ax.set_title(p, fontsize=9)
        ax.set_xlabel(f"severity ({unit})", fontsize=8)
        ax.set_ylabel("return", fontsize=8)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(perts):]:
        ax.axis("off")
    fig.suptitle("Return against perturbation severity (mean, 95% bootstrap CI over seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None  # JSON has no NaN
    if isinstance(x, np.integer):
        return int(x)
    return x


def write_report(out: str, study: dict[str, Any], early_fraction: float = 0.1, late_fraction: float = 0.25,
                 step_budgets: tuple[int, ...] = ()) -> dict[str, str]:
    """Write OUT/{report.md, report.json, learning_curves.png, robustness.png} (+ sweep.png with a sweep)."""
    os.makedirs(out, exist_ok=True)
    an = analyse(study, early_fraction, late_fraction, step_budgets)
    paths = {k: os.path.join(out, f) for k, f in (("md", "report.md"), ("json", "report.json"),
                                                   ("learning_curves", "learning_curves.png"),
                                                   ("robustness", "robustness.png"))}
    if an.get("sweep", {}).get("algos"):
        paths["sweep"] = os.path.join(out, "sweep.png")
        plot_sweep(paths["sweep"], an["sweep"])
    with open(paths["md"], "w") as f:
        f.write(render_markdown(study, an))
    with open(paths["json"], "w") as f:
        json.dump(_jsonable({"meta": study["meta"], "definitions": DEFINITIONS, "paper": PAPER, "results": an,
                             "raw": study["algos"], "raw_sweep": study.get("sweep")}), f, indent=1)
    plot_learning_curves(paths["learning_curves"], study)
    plot_robustness(paths["robustness"], an)
    return paths


# ------------------------------------------------------------------ the study
def main(args: Args, argv: list[str] | None = None) -> dict[str, str]:
    import jax

    from jaxrl_cc import checkpoint, presets, robustness

    preset, num_seeds, eval_episodes, eval_steps = args.preset, args.num_seeds, args.eval_episodes, args.eval_steps
    if args.quick:
        preset, num_seeds = "cheap", min(num_seeds, 2)
        eval_episodes, eval_steps = min(eval_episodes, 4), min(eval_steps, 50)
    if preset not in presets.PRESETS:
        raise ValueError(f"unknown preset {preset!r}; allowed: {', '.join(presets.PRESETS)}")
    for a in args.algos:
        presets.algo_module(a)
    for p in args.perturbations:
        robustness.spec(p)
    if isinstance(args.gym_episodes, bool) or not isinstance(args.gym_episodes, int) or args.gym_episodes < 0:
        raise ValueError(f"--gym-episodes must be an int >= 0, got {args.gym_episodes!r}")
    gym_episodes = min(args.gym_episodes, eval_episodes)
    sweeps: dict[str, tuple[tuple[str, ...], list[float]]] = {}
    skipped: dict[str, str] = {}
    if args.sweep:
        if args.runs:
            raise ValueError("--sweep trains its own runs: it cannot be combined with --runs")
        for a in args.algos:
            r = resolve_sweep(args.sweep, a, preset, args.quick)
            if r is None:
                skipped[a] = f"its config has no field {sweep_name(args.sweep)!r}"
            else:
                sweeps[a] = r
        if not sweeps:
            raise ValueError(f"--sweep {args.sweep!r}: none of {', '.join(args.algos)} has that field")
    sweep_seeds = args.sweep_seeds if args.sweep_seeds is not None else num_seeds
    if isinstance(sweep_seeds, bool) or not isinstance(sweep_seeds, int) or sweep_seeds < 1:
        raise ValueError(f"--sweep-seeds must be a positive int, got {sweep_seeds!r}")
    if args.quick:
        sweep_seeds = min(sweep_seeds, 2)
    steps_cap = _parse_per_algo(args.total_env_steps, "total-env-steps")
    eval_cap = _parse_per_algo(args.eval_every, "eval-every")
    stop_at = _parse_per_algo(args.stop_at_return, "stop-at-return", float)
    buffer_cap = _parse_per_algo(args.buffer_size, "buffer-size")
    on_policy = sorted(a for a in buffer_cap if a in presets.ON_POLICY)
    if on_policy:
        off_policy = [a for a in presets.ALGOS if a not in presets.ON_POLICY]
        raise ValueError(f"--buffer-size: {', '.join(on_policy)} has no replay buffer (off-policy algorithms: "
                         f"{', '.join(off_policy)})")
    for what, per_algo in (("total-env-steps", steps_cap), ("eval-every", eval_cap), ("stop-at-return", stop_at),
                           ("buffer-size", buffer_cap)):
        unknown = sorted(set(per_algo) - set(args.algos))
        if unknown and not args.runs:
            raise ValueError(f"--{what}: {', '.join(unknown)} not among --algos ({', '.join(args.algos)})")
    if args.train_only and (args.runs or args.sweep):
        raise ValueError("--train-only trains RUN_ROOT/ALGO: it cannot be combined with --runs (already trained) "
                         "or --sweep")
    out = args.out or os.path.join(args.run_root, "report")
    meta = {"command": "python experiments/compare.py " + " ".join(sys.argv[1:] if argv is None else argv),
            "device": checkpoint.device_label(), "physics_precision": args.physics_precision,
            "packages": checkpoint.package_versions(), "args": asdict(args), "preset": preset, "num_seeds": num_seeds, "eval_episodes": eval_episodes,
            "eval_steps": eval_steps, "early_fraction": args.early_fraction, "late_fraction": args.late_fraction,
            "time": time.strftime("%Y-%m-%d %H:%M:%S"), "notes": [], "gym_episodes": gym_episodes}
    if args.runs:
        run_dirs = list(args.runs)
    else:
        run_dirs = [os.path.join(args.run_root, a) for a in args.algos]
    study: dict[str, Any] = {"meta": meta, "algos": {}}
    paths: dict[str, str] = {}
    precompiled = {}
    if not args.train_only and (args.runs or (not args.retrain and all(finished(d) for d in run_dirs))):
        # nothing to train: compile every grid still to evaluate at once (accelerators only)
        precompiled = precompile_evaluations(run_dirs, tuple(args.perturbations), eval_episodes, eval_steps,
                                             args.seed, args.reevaluate)
    for i, run_dir in enumerate(run_dirs):
        if args.runs:
            if not finished(run_dir):
                raise FileNotFoundError(f"{run_dir!r} is not a finished run (needs summary.json, metrics.csv, and checkpoint/ "
                                        "or policy.msgpack)")
        else:
            algo = args.algos[i]
            how = train(algo, run_dir, preset, num_seeds, args.seed, args.budget_s, steps_cap.get(algo),
                        eval_cap.get(algo), args.checkpoint_every, args.retrain, stop_at_return=stop_at.get(algo),
                        buffer_size=buffer_cap.get(algo), physics_precision=args.physics_precision)
            print(f"[{algo}] {how}: {run_dir}", flush=True)
            if args.slim:
                freed = slim(run_dir)
                print(f"[{algo}] " + (f"slimmed: {freed / 2**20:.1f} MiB of checkpoint deleted" if freed
                                      else "already slim"), flush=True)
            if args.train_only:
                continue
        evaluation = evaluate_run(run_dir, tuple(args.perturbations), eval_episodes, eval_steps, args.seed,
                                  args.reevaluate, inputs=precompiled.get(run_dir))
        data = collect(run_dir, evaluation)
        if data["env"] == "walker2d" and gym_episodes > 0:
            data["gym"] = _plain(gym_evaluate_run(run_dir, gym_episodes, eval_steps, args.seed, eval_episodes,
                                                  args.reevaluate))
            if gym_episodes < args.gym_episodes:
                meta["gym_note"] = (f"--gym-episodes {args.gym_episodes} capped at the {eval_episodes} MJX "
                                    "evaluation episodes whose initial states it reuses.")
        elif gym_episodes == 0:
            meta["gym_note"] = "disabled (--gym-episodes 0)."
        else:
            meta["gym_note"] = (f"the {data['env']} task (the --quick preset) has no Gymnasium equivalent; the "
                                "check runs only for Walker2d runs.")
        if data["env"] == "walker2d" and args.filmstrips:
            data["filmstrips"] = render_filmstrips(run_dir, out, data["returns"], args.filmstrip_push, eval_steps)
        name = data["algo"] if data["algo"] not in study["algos"] else f"{data['algo']}:{os.path.basename(run_dir)}"
        study["algos"][name] = data
        meta["env"] = data["env"]
        meta["num_cells"] = len(data["cells"])
        if data["env"] == "point_mass" and not meta["notes"]:
            meta["notes"].append("PointMass ignores every perturbation (it has no physics to perturb), so its "
                                 "robustness curves are flat: the quick preset checks the pipeline, not robustness.")
        paths = write_report(out, study, args.early_fraction, args.late_fraction, tuple(args.step_budgets))
        print(f"[{name}] report updated in {out} (evaluation {data['eval_s']:.1f} s"
              f"{', cached' if evaluation['cached'] else ''})", flush=True)
    if args.sweep:  # (refused with --train-only, which has written no report: paths is {})
        paths = run_sweeps(args, study, sweeps, skipped, preset, sweep_seeds, steps_cap, eval_cap, out)
    return paths


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    return {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}


def run_sweeps(args: Args, study: dict[str, Any], sweeps: dict, skipped: dict, preset: str, num_seeds: int,
               steps_cap: dict, eval_cap: dict, out: str) -> dict[str, str]:
    """Train (or reuse) each algorithm's sweep run, then rewrite the report with its section."""
    from jaxrl_cc import runner

    name = sweep_name(args.sweep)
    study["sweep"] = {"spec": args.sweep, "name": name, "algos": {}, "skipped": dict(skipped)}
    paths: dict[str, str] = {}
    for algo, (fields, values) in sweeps.items():
        run_dir = os.path.join(args.run_root, f"sweep-{name}", algo)
        spec = "+".join(fields) + "=" + ",".join(f"{v:.6g}" for v in values)
        try:
            how = train(algo, run_dir, preset, num_seeds, args.seed, args.budget_s, steps_cap.get(algo),
                        eval_cap.get(algo), args.checkpoint_every, args.retrain, sweep=spec,
                        physics_precision=args.physics_precision)
        except runner.NonFiniteError as err:  # one diverging value stops the whole vmapped program
            study["sweep"]["skipped"][algo] = f"training stopped: {err}"
            print(f"[{algo}] sweep {spec}: {err}", flush=True)
        else:
            print(f"[{algo}] sweep {spec} {how}: {run_dir}", flush=True)
            study["sweep"]["algos"][algo] = collect_sweep(run_dir)
        paths = write_report(out, study, args.early_fraction, args.late_fraction, tuple(args.step_budgets))
    return paths


if __name__ == "__main__":
    import tyro

    try:
        main(tyro.cli(Args))
    except (ValueError, TypeError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
