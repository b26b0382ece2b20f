"""Small-sample statistics for comparing agents across seeds (numpy, host side)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def check_confidence(confidence: float) -> None:
    """Raise ValueError unless `confidence` lies in (0, 1)."""
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")


def _resampled_means(rng: np.random.Generator, x: np.ndarray, num_boot: int) -> np.ndarray:
    """Means of `num_boot` resamples of the seeds `x [n]` with replacement: [num_boot]."""
    return x[rng.integers(0, x.size, (num_boot, x.size))].mean(axis=1)


def percentile_interval(boots, confidence: float) -> tuple[float, float]:
    """The central `confidence` interval of the bootstrap values `boots [num_boot]`."""
    lo, hi = np.quantile(boots, [(1 - confidence) / 2, (1 + confidence) / 2])
    return float(lo), float(hi)


def mean_ci(x, confidence: float = 0.95, num_boot: int = 10_000, seed: int = 0) -> tuple[float, float, float]:
    """Mean of `x` [n] and a percentile-bootstrap confidence interval of the mean.

    With n seeds the bootstrap resamples seeds with replacement; for n < 2 the interval is
    (nan, nan). Returns `(mean, low, high)`.
    """
    x = np.asarray(x, np.float64).reshape(-1)
    check_confidence(confidence)
    m = float(x.mean()) if x.size else float("nan")
    if x.size < 2:
        return m, float("nan"), float("nan")
    return (m, *percentile_interval(_resampled_means(np.random.default_rng(seed), x, num_boot), confidence))


def iqm(x) -> float:
    """Interquartile mean (Agarwal et al. 2021): mean of the middle 50% of the values; nan if empty."""
    return float(iqm_rows(np.asarray(x, np.float64).reshape(1, -1))[0])


def iqm_rows(x) -> np.ndarray:
    """Interquartile mean of each row of `x [k, n]`, returned as `[k]` (vectorized `iqm`, e.g. over resamples).

    Each row is sorted and its entries `floor(n/4) .. ceil(3n/4) - 1` are averaged (for n >= 1 that
    slice is never empty); a row of length 0 gives nan.
    """
    x = np.asarray(x, np.float64)
    if x.ndim != 2:
        raise ValueError(f"x must have shape [k, n], got shape {x.shape}")
    n = x.shape[1]
    if n == 0:
        return np.full(x.shape[0], np.nan)
    lo, hi = int(np.floor(0.25 * n)), int(np.ceil(0.75 * n))
    return np.sort(x, axis=1)[:, lo:hi].mean(axis=1)


def bootstrap_ci(x, stat: Callable[[np.ndarray], float] = np.mean, confidence: float = 0.95, num_boot: int = 10_000,
                 seed: int = 0) -> tuple[float, float, float]:
    """`(stat(x), low, high)`: `stat` of the finite entries of `x [n]` and their percentile-bootstrap CI.

    Non-finite entries (a seed without a value, e.g. no evaluation before an env-step budget) are
    dropped first; with none left every value is nan, and with one the interval is (nan, nan).
    `stat=np.mean` is `mean_ci`, `stat=iqm` resamples through the vectorized `iqm_rows` (the same
    values as `iqm` on each resample); any other `stat` is called on each resample.
    """
    check_confidence(confidence)
    x = np.asarray(x, np.float64).reshape(-1)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return float("nan"), float("nan"), float("nan")
    if stat is np.mean:
        return mean_ci(x, confidence, num_boot, seed)
    value = float(stat(x))
    if x.size < 2:
        return value, float("nan"), float("nan")
    idx = np.random.default_rng(seed).integers(0, x.size, (num_boot, x.size))
    boots = iqm_rows(x[idx]) if stat is iqm else np.array([stat(x[i]) for i in idx])
    return (value, *percentile_interval(boots, confidence))


def difference_ci(x, y, confidence: float = 0.95, num_boot: int = 10_000, seed: int = 0) -> tuple[float, float, float]:
    """mean(x) - mean(y) for two independent groups of seeds `x [n]`, `y [m]`, with a percentile-bootstrap CI.

    Each resample draws the seeds of x and of y independently, with replacement (the runs of two
    algorithms or variants share nothing, so no pairing is assumed). For n < 2 or m < 2 the
    interval is (nan, nan). Returns `(difference, low, high)`.
    """
    x, y = np.asarray(x, np.float64).reshape(-1), np.asarray(y, np.float64).reshape(-1)
    check_confidence(confidence)
    d = float(x.mean() - y.mean()) if x.size and y.size else float("nan")
    if x.size < 2 or y.size < 2:
        return d, float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    boots_x = _resampled_means(rng, x, num_boot)  # x's draws first, then y's, from one generator
    boots = boots_x - _resampled_means(rng, y, num_boot)
    return (d, *percentile_interval(boots, confidence))


def probability_of_improvement(x, y) -> float:
    """P(X > Y) over all pairs of seeds, ties counting one half (rliable's per-task statistic)."""
    x, y = np.asarray(x, np.float64).reshape(-1, 1), np.asarray(y, np.float64).reshape(1, -1)
    return float(np.mean((x > y) + 0.5 * (x == y)))


def probability_of_improvement_ci(x, y, confidence: float = 0.95, num_boot: int = 2000,
                                  seed: int = 0) -> tuple[float, float, float]:
    """`probability_of_improvement(x, y)` for `x [n]`, `y [m]` and a percentile-bootstrap CI.

    Each resample draws the seeds of x and of y independently, with replacement, as `difference_ci`
    does. For n < 2 or m < 2 the interval is (nan, nan). Returns `(p, low, high)`.
    """
    x, y = np.asarray(x, np.float64).reshape(-1), np.asarray(y, np.float64).reshape(-1)
    check_confidence(confidence)
    p = probability_of_improvement(x, y)
    if x.size < 2 or y.size < 2:
        return p, float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    boots = [probability_of_improvement(x[rng.integers(0, x.size, x.size)], y[rng.integers(0, y.size, y.size)])
             for _ in range(num_boot)]
    return (p, *percentile_interval(boots, confidence))


def stratified_resamples(groups, num_boot: int = 2000, seed: int = 0) -> np.ndarray:
    """`[num_boot, sum n_t]` stratified resamples of the runs of several tasks: each row draws n_t runs with
    replacement within every task t of `groups` (a list of `[n_t]` arrays) and pools them, tasks in order."""
    rng = np.random.default_rng(seed)
    return np.concatenate([g[rng.integers(0, g.size, (num_boot, g.size))] for g in groups], axis=1)


def stratified_bootstrap_ci(groups, stat: Callable[[np.ndarray], float], confidence: float = 0.95,
                            num_boot: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """`(stat(all runs), low, high)` over several tasks: the stratified bootstrap of rliable.

    `groups` is a list of `[n_t]` arrays, the runs (seeds) of each task t. Each resample draws
    n_t runs with replacement within every task, pools them, and applies `stat` to the pooled
    `[sum n_t]` values (`stratified_resamples`; Agarwal et al. 2021, sec. 4.1: tasks are fixed, runs
    are the sample). A task of one run is always drawn as itself; with every task of one run the
    interval is (nan, nan).
    """
    check_confidence(confidence)
    groups = [np.asarray(g, np.float64).reshape(-1) for g in groups]
    if not groups or any(g.size == 0 for g in groups):
        raise ValueError("stratified_bootstrap_ci needs at least one task, each with at least one run")
    value = float(stat(np.concatenate(groups)))
    if all(g.size < 2 for g in groups):
        return value, float("nan"), float("nan")
    draws = stratified_resamples(groups, num_boot, seed)
    boots = iqm_rows(draws) if stat is iqm else np.array([stat(row) for row in draws])
    return (value, *percentile_interval(boots, confidence))
