"""The study's metrics (numpy, host side): each function's docstring defines the metric it computes.

Shapes: S seeds (programs), P cells of the perturbation grid (cell 0 the nominal one, `("none",
0.0)`), E evaluation episodes per cell, K training-time evaluations (metrics.csv rows), B env-step
budgets. Every per-seed metric returns `[S]`; the report aggregates it over seeds as the mean with
a 95% percentile-bootstrap CI (`jaxrl_cc.common.stats.bootstrap_ci`) and, for the returns, the IQM.
`DEFINITIONS` is the same text as the report quotes it (EARLY and LATE are filled in there).
"""

from __future__ import annotations

import math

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
    "ci": "95% percentile-bootstrap CI of the mean over seeds (10,000 resamples; jaxrl_cc.common.stats.mean_ci)",
    "gymnasium_return": "mean return over G episodes of the same deterministic policy in Gymnasium's CPU "
                        "Walker2d-v5 (float64 MuJoCo, solver 100/50), started from the initial states of the first G "
                        "nominal MJX evaluation episodes, at most T steps; one value per seed. Beside it, the MJX "
                        "return over those same G episodes, and the paired difference Gymnasium - MJX",
    "sweep_final_return": "final training-time deterministic eval return of each (seed, value) program of the "
                          "sweep run (the runner's last evaluation, metrics.csv / summary.json); mean over seeds "
                          "per value with a 95% bootstrap CI",
}

PER_SEED_METRICS = ("average_return", "std_return", "variance_return", "return_under_perturbation",
                    "std_under_perturbation", "early_performance", "late_variance", "max_drop")


def _head(n: int, fraction: float, minimum: int = 1) -> int:
    """How many of `n` evaluations `fraction` of them is: `ceil(fraction * n)`, clipped to `[minimum, n]`."""
    return min(n, max(minimum, int(math.ceil(fraction * n))))


def average_return(returns) -> np.ndarray:
    """average_return: the mean over the E nominal episodes (cell 0) of each seed, `returns [S, P, E] -> [S]`."""
    return np.asarray(returns, np.float64)[:, 0].mean(-1)


def std_return(returns) -> np.ndarray:
    """std_return: the standard deviation (ddof 0) over the E nominal episodes, `returns [S, P, E] -> [S]`."""
    return np.asarray(returns, np.float64)[:, 0].std(-1)


def variance_return(returns) -> np.ndarray:
    """variance_return: the variance (ddof 0) over the E nominal episodes, `returns [S, P, E] -> [S]`."""
    return np.asarray(returns, np.float64)[:, 0].var(-1)


def return_under_perturbation(returns) -> np.ndarray:
    """return_under_perturbation: the mean over cells 1.. and their episodes, `returns [S, P, E] -> [S]`.

    Every perturbed cell (perturbation x nonzero severity) weighs the same; NaN when the grid holds
    only the nominal cell (P = 1).
    """
    r = np.asarray(returns, np.float64)
    return r[:, 1:].mean(axis=(1, 2)) if r.shape[1] > 1 else np.full(r.shape[0], np.nan)


def std_under_perturbation(returns) -> np.ndarray:
    """std_under_perturbation: the standard deviation (ddof 0) of all perturbed episodes pooled, `[S, P, E] -> [S]`.

    The `(P - 1) * E` episodes of cells 1.. are one sample per seed; NaN when P = 1.
    """
    r = np.asarray(returns, np.float64)
    return r[:, 1:].reshape(r.shape[0], -1).std(-1) if r.shape[1] > 1 else np.full(r.shape[0], np.nan)


def early_performance(curve, fraction: float = 0.1) -> np.ndarray:
    """early_performance: the mean training-time eval return over the first `fraction` of the evaluations.

    `curve [K, S] -> [S]`; the first `ceil(fraction * K)` rows, at least one.
    """
    c = np.asarray(curve, np.float64)
    return c[: _head(c.shape[0], fraction)].mean(0)


def late_variance(curve, fraction: float = 0.25) -> np.ndarray:
    """late_variance: the variance (ddof 0) of the training-time eval return over the last `fraction` of it.

    `curve [K, S] -> [S]`; the last `ceil(fraction * K)` rows, at least two (one if K = 1).
    """
    c = np.asarray(curve, np.float64)
    k = c.shape[0]
    return c[k - _head(k, fraction, minimum=min(2, k)):].var(0)


def max_drop(curve) -> np.ndarray:
    """max_drop: the largest fall below the running maximum along axis 0, `curve [K, S] -> [S]`.

    `max_k (max_{j <= k} curve[j] - curve[k])` for each seed: 0 for a curve that never falls.
    """
    c = np.asarray(curve, np.float64)
    return np.max(np.maximum.accumulate(c, axis=0) - c, axis=0)


def return_at_budgets(steps, curve, budgets) -> np.ndarray:
    """return_at_budget: the eval return at the last evaluation at or before each env-step budget.

    `steps [K]` (env steps per seed of each evaluation), `curve [K, S]`, `budgets [B]` -> `[B, S]`;
    NaN rows for a budget before the first evaluation.
    """
    steps, curve = np.asarray(steps), np.asarray(curve, np.float64)
    out = np.full((len(budgets), curve.shape[1]), np.nan)
    for b, budget in enumerate(budgets):
        idx = np.flatnonzero(steps <= budget)
        if idx.size:
            out[b] = curve[idx[-1]]
    return out


def per_seed_metrics(returns, cells, curve, early_fraction: float = 0.1,
                     late_fraction: float = 0.25) -> dict[str, np.ndarray]:
    """Every metric of `PER_SEED_METRICS`: `returns [S, P, E]` (cell 0 nominal), `curve [K, S]` -> {name: [S]}.

    `cells [P]` names the grid's cells `(perturbation, severity)`; the first must be `("none", 0)`.
    """
    if cells[0][0] != "none":
        raise ValueError("the first cell of the grid must be the nominal one ('none', 0)")
    return {
        "average_return": average_return(returns),
        "std_return": std_return(returns),
        "variance_return": variance_return(returns),
        "return_under_perturbation": return_under_perturbation(returns),
        "std_under_perturbation": std_under_perturbation(returns),
        "early_performance": early_performance(curve, early_fraction),
        "late_variance": late_variance(curve, late_fraction),
        "max_drop": max_drop(curve),
    }


def std_across_seeds(average: np.ndarray) -> float:
    """std_across_seeds: the standard deviation (ddof 1) of `average_return [S]` across seeds; NaN for S = 1."""
    return float(np.std(average, ddof=1)) if len(average) > 1 else float("nan")


def time_per_episode_s(train_s: float, env_steps_per_seed: int) -> float:
    """time_per_episode_s: training seconds (all seeds together) per 1000 env steps of each seed."""
    return train_s / max(env_steps_per_seed / 1000.0, 1e-9)


def fall_rate_nominal(terminated) -> float:
    """The fraction of nominal episodes that ended by termination (a fall): `terminated [S, P, E]` -> scalar."""
    return float(np.asarray(terminated, np.float64)[:, 0].mean())
