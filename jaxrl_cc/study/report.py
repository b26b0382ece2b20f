"""The study's report: every number from the raw study (`analyse`), and the files that show them (`write_report`).

The raw study is `{"meta": {...}, "algos": {name: training.collect(...) (+ "gym", "filmstrips")},
"sweep": {...} (with --sweep)}`. `analyse` turns it into means over seeds with 95% bootstrap CIs,
IQMs, probabilities of improvement, returns at env-step budgets and robustness curves;
`write_report` writes OUT/report.md (`markdown.render_markdown`), OUT/report.json (every number,
the raw inputs, the definitions and the paper's table) and the figures of `plots`.
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

from jaxrl_cc.common import stats
from jaxrl_cc.envs import robustness
from jaxrl_cc.evaluation import uncertainty
from jaxrl_cc.study import metrics
from jaxrl_cc.study.markdown import render_markdown
from jaxrl_cc.study.paper import PAPER
from jaxrl_cc.study.plots import plot_learning_curves, plot_robustness, plot_sweep, plot_tradeoff


def _ci_dict(x, stat=np.mean) -> dict[str, float]:
    """`{"mean", "low", "high"}` of `stats.bootstrap_ci(x [S], stat)` ("mean" holds `stat`'s value)."""
    return dict(zip(("mean", "low", "high"), stats.bootstrap_ci(x, stat)))


def default_step_budgets(study: dict[str, Any]) -> list[int]:
    """10, 25, 50 and 100% of the env steps per seed of the study's shortest run (distinct, sorted)."""
    shortest = min(a["curves"]["env_steps"][-1] for a in study["algos"].values())
    return sorted({int(shortest * f) for f in (0.1, 0.25, 0.5, 1.0)})


def robustness_curves(returns, cells: list[tuple[str, float]]) -> dict[str, dict[str, Any]]:
    """Per perturbation, the mean over seeds of the per-seed mean return at each severity, with 95% CIs.

    `returns [S, P, E]`, `cells [P]` -> {perturbation: {severities [K], mean [K], ci [K, 2], per_seed [S, K]}};
    severity 0 is the nominal cell.
    """
    seed_cell_means = np.asarray(returns, np.float64).mean(-1)  # [S, P]
    out = {}
    for p, (sev, v) in robustness.by_perturbation(seed_cell_means, cells, axis=1).items():  # v [S, K]
        ci = [stats.bootstrap_ci(v[:, i]) for i in range(len(sev))]
        out[p] = {"severities": sev.tolist(), "mean": [c[0] for c in ci], "ci": [list(c[1:]) for c in ci],
                  "per_seed": v.tolist()}
    return out


def analyse_algo(a: dict[str, Any], budgets: list[int], early_fraction: float = 0.1,
                 late_fraction: float = 0.25) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Every number of one algorithm's columns of the report, and its per-seed metrics `{name: [S]}`.

    `a` is `training.collect`'s dict (returns `[S, P, E]`, curves with eval_return `[K, S]`, timings).
    """
    cells = [tuple(c) for c in a["cells"]]
    curve = np.asarray(a["curves"]["eval_return"], np.float64)  # [K, S]
    m = metrics.per_seed_metrics(a["returns"], cells, curve, early_fraction, late_fraction)
    n = len(a["labels"])
    res: dict[str, Any] = {k: {**_ci_dict(v), "per_seed": v.tolist()} for k, v in m.items()}
    res["iqm_average_return"] = _ci_dict(m["average_return"], stats.iqm)
    res["iqm_return_under_perturbation"] = _ci_dict(m["return_under_perturbation"], stats.iqm)
    res["std_across_seeds"] = metrics.std_across_seeds(m["average_return"])
    res["total_training_time_s"] = a["train_s"]
    res["compile_s"] = a["compile_s"]
    res["time_per_episode_s"] = metrics.time_per_episode_s(a["train_s"], a["env_steps_per_seed"])
    res["time_per_episode_per_seed_s"] = res["time_per_episode_s"] / n
    res["eval_s"] = a["eval_s"]
    res["train_device"], res["eval_device"] = a.get("device"), a.get("eval_device")
    res["num_seeds"] = n
    res["env_steps_per_seed"] = a["env_steps_per_seed"]
    at = metrics.return_at_budgets(a["curves"]["env_steps"], curve, budgets)
    res["return_at_budget"] = [{**_ci_dict(row), "budget": b, "per_seed": row.tolist()} for b, row in zip(budgets, at)]
    res["robustness"] = robustness_curves(a["returns"], cells)
    res["fall_rate_nominal"] = metrics.fall_rate_nominal(a["terminated"])
    if a.get("gym") is not None:
        res["gymnasium"] = gym_analysis(a["gym"], a["returns"])
    res["randomization"] = a.get("randomization")
    sets = (a.get("uncertainty") or {}).get("sets") or {}
    if sets:
        res["uncertainty"] = uncertainty_analysis(sets)
    return res, m


def uncertainty_analysis(sets: dict[str, Any], quantile: float = uncertainty.DEFAULT_QUANTILE) -> dict[str, Any]:
    """Per uncertainty set (`evaluation.evaluate_uncertainty`'s `sets`: returns `[S, P, E]`, coordinates `[P, D]`):
    each seed's mean, `quantile` and worst case over the set's points (`uncertainty.worst_case`), as the mean over
    seeds with a 95% CI, each seed's worst point, and the set's box and where the nominal model sits in it."""
    out = {}
    for name, u in sets.items():
        w = uncertainty.worst_case(u["returns"], quantile)
        coords = np.asarray(u["coordinates"], np.float64)
        out[name] = {**{k: {**_ci_dict(w[k]), "per_seed": w[k].tolist()} for k in ("mean", "quantile", "worst")},
                     "worst_point": coords[w["worst_index"]].tolist(), "num_points": int(len(coords)),
                     "quantile_level": quantile, "box": u["box"], "nominal": u.get("nominal"),
                     "source": u.get("source", "")}
    return out


def has_tradeoff(an: dict[str, Any]) -> bool:
    """Whether the study has a robustness trade-off to report: a randomized run, or uncertainty sets."""
    return any(a.get("randomization") or a.get("uncertainty") for a in an["algos"].values())


def probabilities_of_improvement(per_seed: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, Any]]:
    """`{"X>Y": {metric: {p, low, high}}}` for every ordered pair of algorithms, on the per-seed average
    return and return under perturbation (`stats.probability_of_improvement_ci`, seeds of both resampled)."""
    out = {}
    for x in per_seed:
        for y in per_seed:
            if x != y:
                out[f"{x}>{y}"] = {
                    k: dict(zip(("p", "low", "high"),
                                stats.probability_of_improvement_ci(per_seed[x][k], per_seed[y][k])))
                    for k in ("average_return", "return_under_perturbation")}
    return out


def analyse(study: dict[str, Any], early_fraction: float = 0.1, late_fraction: float = 0.25,
            step_budgets: tuple[int, ...] = ()) -> dict[str, Any]:
    """Every number of the report from the raw `study` ({"meta": ..., "algos": {name: collect(...)}}).

    `step_budgets` default to `default_step_budgets`; returns {step_budgets, algos: {name:
    analyse_algo(...)}, probability_of_improvement, sweep (with a sweep)}.
    """
    budgets = list(step_budgets) or default_step_budgets(study)
    out: dict[str, Any] = {"step_budgets": budgets, "algos": {}, "probability_of_improvement": {}}
    per_seed = {}
    for name, a in study["algos"].items():
        out["algos"][name], per_seed[name] = analyse_algo(a, budgets, early_fraction, late_fraction)
    out["probability_of_improvement"] = probabilities_of_improvement(per_seed)
    if study.get("sweep"):
        out["sweep"] = sweep_analysis(study["sweep"])
    return out


def gym_analysis(gym: dict[str, Any], mjx_returns) -> dict[str, Any]:
    """Gymnasium vs MJX on the same G initial states: per-seed means, their CIs and the paired difference.

    `gym` holds returns/lengths/terminated `[S, G]` (`evaluation.gym_evaluate_run`); `mjx_returns
    [S, P, E]`, of which the nominal cell's first G episodes are compared.
    """
    g = np.asarray(gym["returns"], np.float64)  # [S, G]
    m = np.asarray(mjx_returns, np.float64)[:, 0, : g.shape[1]]  # nominal cell, the same first G episodes
    return {"episodes": int(g.shape[1]), "gym_return": {**_ci_dict(g.mean(1)), "per_seed": g.mean(1).tolist()},
            "mjx_return": {**_ci_dict(m.mean(1)), "per_seed": m.mean(1).tolist()},
            "difference": {**_ci_dict((g - m).mean(1)), "per_seed": (g - m).mean(1).tolist()},
            "gym_length": float(np.asarray(gym["lengths"], np.float64).mean()),
            "gym_fall_rate": float(np.asarray(gym["terminated"], np.float64).mean()),
            "gym_s": gym.get("gym_s")}


def sweep_analysis(sweep: dict[str, Any]) -> dict[str, Any]:
    """Per algorithm and value: mean final return over seeds with a 95% bootstrap CI; best and worst value.

    `sweep["algos"][name]` is `sweeps.collect_sweep`'s dict (values [V], final_return [V, S]).
    """
    out = {"spec": sweep["spec"], "name": sweep["name"], "skipped": dict(sweep.get("skipped", {})), "algos": {}}
    for name, a in sweep["algos"].items():
        r = np.asarray(a["final_return"], np.float64)  # [V, S]
        ci = [stats.bootstrap_ci(row) for row in r]
        means = np.array([c[0] for c in ci])
        best, worst = int(np.nanargmax(means)), int(np.nanargmin(means))
        out["algos"][name] = {"fields": a["fields"], "values": a["values"], "default": a.get("default"),
                              "mean": means.tolist(), "ci": [list(c[1:]) for c in ci], "per_seed": r.tolist(),
                              "num_seeds": int(r.shape[1]), "env_steps_per_program": a["env_steps_per_program"],
                              "best_value": a["values"][best], "best_mean": float(means[best]),
                              "worst_value": a["values"][worst], "worst_mean": float(means[worst]),
                              "spread": float(means[best] - means[worst]), "train_s": a["train_s"]}
    return out


def _jsonable(x: Any) -> Any:
    """`x` with numpy arrays and scalars as JSON values (non-finite floats as None: JSON has no NaN)."""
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
    """Write OUT/{report.md, report.json, learning_curves.png, robustness.png} (+ sweep.png with a sweep,
    robustness_tradeoff.png with randomized runs or uncertainty sets).

    Returns their paths by key (md, json, learning_curves, robustness, sweep, tradeoff).
    """
    os.makedirs(out, exist_ok=True)
    an = analyse(study, early_fraction, late_fraction, step_budgets)
    paths = {k: os.path.join(out, f) for k, f in (("md", "report.md"), ("json", "report.json"),
                                                   ("learning_curves", "learning_curves.png"),
                                                   ("robustness", "robustness.png"))}
    if an.get("sweep", {}).get("algos"):
        paths["sweep"] = os.path.join(out, "sweep.png")
        plot_sweep(paths["sweep"], an["sweep"])
    if has_tradeoff(an):
        paths["tradeoff"] = os.path.join(out, "robustness_tradeoff.png")
        plot_tradeoff(paths["tradeoff"], an)
    with open(paths["md"], "w") as f:
        f.write(render_markdown(study, an))
    with open(paths["json"], "w") as f:
        json.dump(_jsonable({"meta": study["meta"], "definitions": metrics.DEFINITIONS, "paper": PAPER,
                             "results": an, "raw": study["algos"], "raw_sweep": study.get("sweep")}), f, indent=1)
    plot_learning_curves(paths["learning_curves"], study)
    plot_robustness(paths["robustness"], an)
    return paths
