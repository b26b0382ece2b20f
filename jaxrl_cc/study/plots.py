"""The report's figures (matplotlib, Agg): learning curves, robustness by severity, sweep sensitivity, and the
robustness-against-nominal trade-off."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from jaxrl_cc.common import stats
from jaxrl_cc.envs import robustness


def _pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend (files only, no display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_sweep(path: str, sw: dict[str, Any]) -> None:
    """Final return against the swept value (log x axis), one line per algorithm, 95% CI band.

    `sw` is `report.sweep_analysis`'s result: per algorithm values [V], mean [V], ci [V, 2].
    """
    plt = _pyplot()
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
    """Eval return against env steps and against training wall-clock: mean over seeds, 95% bootstrap CI band.

    `study["algos"][name]["curves"]` holds env_steps [K], train_s [K] and eval_return [K, S].
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for name, a in study["algos"].items():
        c = a["curves"]
        r = np.asarray(c["eval_return"], np.float64)  # [K, S]
        ci = np.array([stats.bootstrap_ci(row, num_boot=2000)[1:] for row in r])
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
    """Return against severity, one panel per perturbation, one line per algorithm, 95% CI band.

    `an` is `report.analyse`'s result: `an["algos"][name]["robustness"][p]` holds severities [K],
    mean [K] and ci [K, 2].
    """
    plt = _pyplot()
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


def tradeoff_columns(an: dict[str, Any]) -> list[tuple[str, str]]:
    """The robustness measures of the trade-off, `(key, label)`: the mean over the perturbation grid, then the
    worst case over each uncertainty set that some run has (in the order they appear)."""
    sets = dict.fromkeys(s for a in an["algos"].values() for s in (a.get("uncertainty") or {}))
    return [("return_under_perturbation", "mean over the perturbation grid")] + [
        (s, f"worst case over {s}") for s in sets]


def _robustness_measure(a: dict[str, Any], key: str) -> dict[str, float] | None:
    """A run's `{"mean", "low", "high"}` of a trade-off measure (`tradeoff_columns`); None where it has none."""
    if key == "return_under_perturbation":
        return a[key]
    return (a.get("uncertainty") or {}).get(key, {}).get("worst")


def _ci_bar(d: dict[str, float]) -> list[list[float]]:
    """matplotlib's asymmetric error bar of a `{"mean", "low", "high"}` (none where the CI is missing)."""
    lo, hi = d.get("low"), d.get("high")
    if lo is None or not np.isfinite(lo):
        return [[0.0], [0.0]]
    return [[d["mean"] - lo], [hi - d["mean"]]]


def plot_tradeoff(path: str, an: dict[str, Any]) -> None:
    """Robustness against nominal return: one panel per measure (`tradeoff_columns`), one point per run (mean and
    95% CI over seeds on both axes), an arrow from each algorithm's nominal run to its randomized one."""
    plt = _pyplot()
    cols = tradeoff_columns(an)
    fig, axes = plt.subplots(1, len(cols), figsize=(4.2 * len(cols), 3.8), squeeze=False)
    A = an["algos"]
    for ax, (key, label) in zip(axes.flat, cols):
        at = {}
        for n, a in A.items():
            y = _robustness_measure(a, key)
            if y is None:
                continue
            x = a["average_return"]
            at[n] = (x["mean"], y["mean"])
            ax.errorbar([x["mean"]], [y["mean"]], xerr=_ci_bar(x), yerr=_ci_bar(y), capsize=3, label=n,
                        fmt="s" if a.get("randomization") else "o")
        for n, (x0, y0) in at.items():  # nominal -> randomized: ALGO -> ALGO+PRESET
            for m, (x1, y1) in at.items():
                if m.startswith(n + "+"):
                    ax.annotate("", (x1, y1), (x0, y0), arrowprops=dict(arrowstyle="->", color="0.4"))
        lo, hi = ax.get_xlim()
        ax.plot([lo, hi], [lo, hi], ls=":", color="0.6", lw=1)  # y = x: nothing lost to the perturbations
        ax.set_xlabel("nominal return", fontsize=8)
        ax.set_ylabel(label, fontsize=8)
        ax.set_title(label, fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle("Robustness against nominal return (mean, 95% bootstrap CI over seeds; dotted: y = x)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
