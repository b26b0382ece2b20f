"""The study across tasks: normalized scores, their aggregates and performance profiles (as in rliable).

`python experiments/compare.py --envs hopper walker2d halfcheetah ant humanoid` runs the one-task
study on each task (RUN_ROOT/ENV/ALGO, report in OUT/ENV/), then `write_aggregate` reads every
task's report.json and writes OUT/report.md, OUT/aggregate.json and OUT/performance_profiles.png.

A run's score on a task is its seed's `average_return` (the final deterministic policy's mean
nominal return), normalized with `tasks.normalized` (0: uniform random, 1: the task's reference).
With T tasks and S_t seeds on task t (Agarwal et al. 2021, "Deep RL at the edge of the statistical
precipice"):

* IQM, mean, median and optimality gap (mean of max(0, 1 - score)) of the pooled runs, each with a
  95% stratified-bootstrap CI (`stats.stratified_bootstrap_ci`: runs resampled within each task);
* the performance profile: for each threshold tau, the fraction of runs whose score exceeds tau,
  with the same bootstrap's 95% band.

An algorithm missing on some task is aggregated over the tasks it has, and the report says so.
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

from jaxrl_cc.common import stats
from jaxrl_cc.study import tasks
from jaxrl_cc.study.markdown import _ci
from jaxrl_cc.study.report import _ci_dict

THRESHOLDS = tuple(np.round(np.linspace(0.0, 1.5, 31), 3))
"""The performance profiles' thresholds tau (normalized score)."""


def optimality_gap(x) -> float:
    """Mean of max(0, 1 - x): how far the runs fall short of the reference (0: all reach it)."""
    return float(np.mean(np.maximum(0.0, 1.0 - np.asarray(x, np.float64))))


AGGREGATES = {"iqm": stats.iqm, "mean": np.mean, "median": np.median, "optimality_gap": optimality_gap}


def task_returns(report: dict[str, Any]) -> dict[str, np.ndarray]:
    """`{algorithm: per-seed average_return [S]}` of one task's report.json."""
    return {name: np.asarray(a["average_return"]["per_seed"], np.float64)
            for name, a in report["results"]["algos"].items()}


def normalized_scores(reports: dict[str, dict[str, Any]]) -> dict[str, dict[str, np.ndarray]]:
    """`{algorithm: {task: normalized scores [S_t]}}` from `{task: report.json}` (tasks in order)."""
    out: dict[str, dict[str, np.ndarray]] = {}
    for task, report in reports.items():
        for name, r in task_returns(report).items():
            out.setdefault(name, {})[task] = tasks.normalized(task, r)
    return out


def aggregate_metrics(per_task: dict[str, np.ndarray], num_boot: int = 2000) -> dict[str, dict[str, float]]:
    """`{iqm|mean|median|optimality_gap: {mean, low, high}}` of one algorithm's `{task: scores [S_t]}` ("mean"
    holds the aggregate's value, as in the one-task report)."""
    groups = list(per_task.values())
    return {k: dict(zip(("mean", "low", "high"), stats.stratified_bootstrap_ci(groups, f, num_boot=num_boot)))
            for k, f in AGGREGATES.items()}


def performance_profile(per_task: dict[str, np.ndarray], taus=THRESHOLDS, num_boot: int = 2000,
                        seed: int = 0) -> dict[str, list[float]]:
    """Fraction of runs with score > tau for each tau `[K]`, and its 95% stratified-bootstrap band."""
    groups = [np.asarray(g, np.float64) for g in per_task.values()]
    taus = np.asarray(taus, np.float64)
    pooled = np.concatenate(groups)
    fraction = (pooled[:, None] > taus[None, :]).mean(0)
    draws = stats.stratified_resamples(groups, num_boot, seed)  # [B, N]
    boots = (draws[:, :, None] > taus[None, None, :]).mean(1)  # [B, K]
    low, high = np.quantile(boots, [0.025, 0.975], axis=0)
    return {"taus": taus.tolist(), "fraction": fraction.tolist(), "low": low.tolist(), "high": high.tolist()}


def analyse_tasks(reports: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """Every number of the cross-task report from `{task: report.json}`."""
    scores = normalized_scores(reports)
    per_task = {task: {name: {"return": _ci_dict(r), "normalized": _ci_dict(tasks.normalized(task, r)),
                              "num_seeds": int(r.size)}
                       for name, r in task_returns(rep).items()}
                for task, rep in reports.items()}
    refs = {task: tasks.reference(task)._asdict() for task in reports}
    algos = {name: {"tasks": list(s), "missing": [t for t in reports if t not in s],
                    "aggregates": aggregate_metrics(s), "profile": performance_profile(s),
                    "scores": {t: v.tolist() for t, v in s.items()}}
             for name, s in scores.items()}
    return {"tasks": list(reports), "references": refs, "per_task": per_task, "algos": algos,
            "reference_source": tasks.ZOO}


def render_aggregate(an: dict[str, Any], meta: dict[str, Any]) -> str:
    """OUT/report.md of the cross-task study."""
    names = list(an["algos"])
    lines = ["# The study across tasks", "", f"Command: `{meta.get('command', '')}`", "",
             f"Device: {meta.get('device', '')}. Tasks: {', '.join(an['tasks'])}; each task's full report is "
             "in its own folder (`ENV/report.md`).", "",
             "## Final return per task", "",
             "Mean deterministic nominal return of the final policies over seeds [95% bootstrap CI], and the "
             "normalized score: 0 = uniform random actions, 1 = the reference.", "",
             "| task | random | reference | " + " | ".join(names) + " |",
             "|---|---|---|" + "---|" * len(names)]
    for task in an["tasks"]:
        ref = an["references"][task]
        cells = []
        for n in names:
            c = an["per_task"][task].get(n)
            cells.append("-" if c is None else f"{_ci(c['return'])} ({_ci(c['normalized'])})")
        lines.append(f"| {task} | {ref['random']:,.0f} | {ref['reference']:,.0f} ({ref['reference_algo']}) | "
                     + " | ".join(cells) + " |")
    lines += ["", f"References: {an['reference_source']}; random: Gymnasium v5, uniform actions, 100 episodes.",
              "", "## Aggregate normalized score", "",
              "Over every run (seed) of every task, with 95% stratified-bootstrap CIs (runs resampled within "
              "each task). Optimality gap: mean shortfall below 1 (lower is better).", "",
              "| algorithm | tasks | IQM | mean | median | optimality gap |", "|---|---|---|---|---|---|"]
    for n in names:
        a = an["algos"][n]
        agg = a["aggregates"]
        covered = f"{len(a['tasks'])} of {len(an['tasks'])}" + (f" (missing {', '.join(a['missing'])})"
                                                                 if a["missing"] else "")
        lines.append(f"| {n} | {covered} | " + " | ".join(_ci(agg[k]) for k in AGGREGATES) + " |")
    lines += ["", "## Performance profiles", "", "![performance profiles](performance_profiles.png)", "",
              "Fraction of runs whose normalized score exceeds tau, with a 95% stratified-bootstrap band.", ""]
    return "\n".join(lines)


def plot_profiles(path: str, an: dict[str, Any]) -> None:
    """The performance profile of every algorithm, with its band."""
    from jaxrl_cc.study.plots import _pyplot

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for n, a in an["algos"].items():
        p = a["profile"]
        (line,) = ax.plot(p["taus"], p["fraction"], label=f"{n} ({len(a['tasks'])} tasks)")
        ax.fill_between(p["taus"], p["low"], p["high"], color=line.get_color(), alpha=0.2)
    ax.set_xlabel("normalized score tau (0: random, 1: reference)")
    ax.set_ylabel("fraction of runs with score > tau")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"Performance profiles over {', '.join(an['tasks'])}", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_aggregate(out: str, task_outs: dict[str, str], meta: dict[str, Any]) -> dict[str, str]:
    """Read `{task: that task's report folder}`'s report.json files; write OUT/report.md, aggregate.json
    and performance_profiles.png; returns their paths (md, json, profiles)."""
    reports = {}
    for task, folder in task_outs.items():
        with open(os.path.join(folder, "report.json")) as f:
            reports[task] = json.load(f)
    an = analyse_tasks(reports)
    os.makedirs(out, exist_ok=True)
    paths = {"md": os.path.join(out, "report.md"), "json": os.path.join(out, "aggregate.json"),
             "profiles": os.path.join(out, "performance_profiles.png")}
    with open(paths["md"], "w") as f:
        f.write(render_aggregate(an, meta))
    with open(paths["json"], "w") as f:
        json.dump({"meta": meta, "results": an}, f, indent=1, default=str)
    plot_profiles(paths["profiles"], an)
    return paths
