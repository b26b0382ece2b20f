"""report.md: the study's analysis (`report.analyse`) as markdown tables, one function per section.

Every section function returns its lines, starting with its `## ` heading and ending with an
empty line; `A` is `analyse(...)["algos"]` ({name: that algorithm's numbers}) and `names` the
algorithms in the order of the report's columns.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from jaxrl_cc.envs import robustness
from jaxrl_cc.study.metrics import DEFINITIONS
from jaxrl_cc.study.paper import PAPER, PAPER_ROWS


def _fmt(v: float) -> str:
    """A number for a table: 3 significant digits below 100, else an integer with thousands separators."""
    if v is None or not np.isfinite(v):
        return "nan"
    return f"{v:.3g}" if abs(v) < 100 else f"{v:,.0f}"


def _ci(d: dict) -> str:
    """`mean [low, high]` of a `{"mean", "low", "high"}` dict; the mean alone where the CI is missing or NaN."""
    lo, hi = d.get("low"), d.get("high")
    return f"{_fmt(d['mean'])} [{_fmt(lo)}, {_fmt(hi)}]" if lo is not None and np.isfinite(lo) else _fmt(d["mean"])


def _row(label: str, cells) -> str:
    """One table row: `| label | cell | cell |`."""
    return f"| {label} | " + " | ".join(cells) + " |"


def _metric_head(names: list[str]) -> str:
    """The header and separator lines of a table with one column per algorithm."""
    return "| metric | " + " | ".join(names) + " |\n|---|" + "---|" * len(names)


def render_header(meta: dict[str, Any], names: list[str]) -> list[str]:
    """Title, command, where and when the report was written, and how the evaluation was done."""
    return [f"# Comparative study: {', '.join(n.upper() for n in names)} on {meta.get('env', '?')}", "",
            f"Command: `{meta.get('command', '')}`  ", f"Report written on: {meta.get('device', '?')} (each run's training and evaluation device: "
            "Wall-clock table); "
            f"written {meta.get('time', '')}; packages: {meta.get('packages', {})}", "",
            f"Evaluation: {meta.get('eval_episodes')} episodes of at most {meta.get('eval_steps')} steps per seed and "
            f"cell; {meta.get('num_cells', '?')} cells (nominal + perturbations x severities), deterministic policy, "
            "the same initial states and noise draws in every cell. Every value is the mean over seeds with a 95% "
            "bootstrap CI in brackets unless stated.", ""]


def render_paper_table(A: dict[str, Any], names: list[str]) -> list[str]:
    """The paper's rows (`PAPER_ROWS`) for our algorithms, with the IQMs and the run sizes."""
    lines = ["## The paper's table", "", _metric_head(names)]
    for key, label in PAPER_ROWS:
        fmt = _fmt if key in ("total_training_time_s", "time_per_episode_s") else _ci
        lines.append(_row(label, (fmt(A[n][key]) for n in names)))
    return lines + [_row("IQM of Average Return", (_ci(A[n]["iqm_average_return"]) for n in names)),
                    _row("IQM of Return under Perturbation", (_ci(A[n]["iqm_return_under_perturbation"]) for n in names)),
                    _row("seeds x env steps per seed", (f"{A[n]['num_seeds']} x {A[n]['env_steps_per_seed']:,}" for n in names)),
                    ""]


def render_side_by_side(A: dict[str, Any], names: list[str]) -> list[str]:
    """Our mean beside the paper's value (`PAPER`; "-" where the paper has no such algorithm), per row."""
    lines = ["## Side by side with the paper (Walker2d-v2, Gym, one seed each)", "",
             "| metric | " + " | ".join(f"{n} (ours) | {n} (paper)" for n in names) + " |",
             "|---|" + "---|---|" * len(names)]
    for key, label in PAPER_ROWS:
        cells = []
        for n in names:
            ours = A[n][key]["mean"] if isinstance(A[n][key], dict) else A[n][key]
            paper = PAPER.get(n, {}).get(key)
            cells += [_fmt(ours), _fmt(paper) if paper is not None else "-"]
        lines.append(_row(label, cells))
    return lines + [""]


def render_sample_efficiency(budgets: list[int], A: dict[str, Any], names: list[str]) -> list[str]:
    """The training-time eval return at each env-step budget (`return_at_budget`)."""
    lines = ["## Sample efficiency: eval return at fixed env-step budgets (per seed)", "",
             "Each cell is the training-time evaluation at or before the budget (the last one not past it); "
             "'no evaluation yet' where the run had none that early.", "",
             "| env steps | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]

    def at_budget(d: dict) -> str:
        return _ci(d) if np.isfinite(d["mean"]) else "no evaluation yet"

    for i, b in enumerate(budgets):
        lines.append(_row(f"{b:,}", (at_budget(A[n]["return_at_budget"][i]) for n in names)))
    return lines + [""]


def render_stability(A: dict[str, Any], names: list[str]) -> list[str]:
    """Spread across seeds, drops along the training curve, late variance and the nominal fall rate."""
    return ["## Stability", "", _metric_head(names),
            _row("std of average return across seeds", (_fmt(A[n]["std_across_seeds"]) for n in names)),
            _row("largest drop below the running best (training curve)", (_ci(A[n]["max_drop"]) for n in names)),
            _row("variance of late performance", (_ci(A[n]["late_variance"]) for n in names)),
            _row("fraction of nominal episodes that fell", (_fmt(A[n]["fall_rate_nominal"]) for n in names)),
            ""]


def render_wall_clock(A: dict[str, Any], names: list[str]) -> list[str]:
    """Devices, compilation, training and evaluation times."""
    return ["## Wall-clock", "", _metric_head(names),
            _row("trained on", (str(A[n]["train_device"]) for n in names)),
            _row("evaluated on (robustness grid)", (str(A[n]["eval_device"] or "not recorded") for n in names)),
            _row("compile + warm-up (s)", (_fmt(A[n]["compile_s"]) for n in names)),
            _row("training, all seeds together (s)", (_fmt(A[n]["total_training_time_s"]) for n in names)),
            _row("per 1000 env steps of every seed (s)", (_fmt(A[n]["time_per_episode_s"]) for n in names)),
            _row("per 1000 env steps, amortized per seed (s)", (_fmt(A[n]["time_per_episode_per_seed_s"]) for n in names)),
            _row("robustness evaluation, compile + run (s)", (_fmt(A[n]["eval_s"]) for n in names)),
            ""]


def render_probability_of_improvement(poi: dict[str, dict[str, Any]]) -> list[str]:
    """P(X > Y) with its CI for every ordered pair (`report.probabilities_of_improvement`)."""
    lines = ["## Probability of improvement (rliable), per-seed values", "",
             "| X > Y | P on average return | P on return under perturbation |", "|---|---|---|"]
    for pair, d in poi.items():
        lines.append(_row(pair, (f"{d[k]['p']:.2f} [{_fmt(d[k]['low'])}, {_fmt(d[k]['high'])}]"
                                 for k in ("average_return", "return_under_perturbation"))))
    return lines + [""]


def render_robustness(A: dict[str, Any], names: list[str]) -> list[str]:
    """One table per perturbation (those of the first algorithm): return by severity, per algorithm."""
    lines = ["## Robustness: return by perturbation and severity", ""]
    first = A[names[0]]["robustness"]
    for p in first:
        unit = robustness.SUITE[p].unit if p in robustness.SUITE else ""
        lines += [f"**{p}** (severity: {unit})", "", "| severity | " + " | ".join(names) + " |",
                  "|---|" + "---|" * len(names)]
        for i, s in enumerate(first[p]["severities"]):
            row = []
            for n in names:
                r = A[n]["robustness"].get(p)
                row.append(_ci({"mean": r["mean"][i], "low": r["ci"][i][0], "high": r["ci"][i][1]}) if r else "-")
            lines.append(_row(f"{s:g}", row))
        lines.append("")
    return lines


def _randomized(a: dict[str, Any]) -> str:
    """How a run's training envs were drawn: "nominal", or the randomization's preset (or its fields)."""
    rz = a.get("randomization")
    if not rz:
        return "nominal"
    per = f", {rz['fields_per_reset']} per reset" if rz.get("fields_per_reset") else ""
    return f"randomized: {rz.get('preset') or ', '.join(rz['ranges'])}{per}"


def render_tradeoff(meta: dict[str, Any], A: dict[str, Any], names: list[str]) -> list[str]:
    """Robustness against nominal return per run (the randomized ones beside the nominal ones), the worst case
    over each uncertainty set, and where the nominal model sits in each set."""
    sets = list(dict.fromkeys(s for n in names for s in (A[n].get("uncertainty") or {})))
    q = meta.get("uncertainty_quantile", 0.1)
    lines = ["## Robustness against nominal return", "",
             "![robustness against nominal return](robustness_tradeoff.png)", "", "Per run: the nominal return, the mean return over the perturbation grid's perturbed cells, and the "
             "worst case over each uncertainty set (the lowest mean return over E episodes among the set's points, "
             f"a grid of {meta.get('uncertainty_points', '?')} points per dimension). Mean over seeds [95% bootstrap "
             "CI]. A run named ALGO+PRESET trained with domain randomization (`jaxrl_cc.envs.randomize`); every "
             "evaluation is of the deterministic policy.", "",
             _row("run", ["training envs", "nominal return", "mean over the perturbation grid",
                          *(f"worst case over {s}" for s in sets)]), "|---|---|---|---|" + "---|" * len(sets)]
    for n in names:
        u = A[n].get("uncertainty") or {}
        lines.append(_row(n, [_randomized(A[n]), _ci(A[n]["average_return"]), _ci(A[n]["return_under_perturbation"]),
                              *(_ci(u[s]["worst"]) if s in u else "-" for s in sets)]))
    if not sets:
        return lines + ["", f"No uncertainty set is defined for {meta.get('env', 'this task')} (the RRLS sets are "
                        "Walker2d's).", ""]
    for s in sets:
        have = [n for n in names if s in (A[n].get("uncertainty") or {})]
        u0 = A[have[0]]["uncertainty"][s]
        lines += ["", f"**{s}** ({u0['num_points']} points; {u0['source']}): "
                  + "; ".join(f"{r['name']} in [{r['low']:g}, {r['high']:g}], nominal {r['nominal']:.3g} "
                              f"({100 * r['position']:.0f}% of the way up)" for r in u0["nominal"] or []), "",
                  f"| run | mean over the set | {100 * q:g}th percentile | worst case | worst point per seed "
                  f"({', '.join(b[0] for b in u0['box'])}) |",
                  "|---|---|---|---|---|"]
        for n in have:
            u = A[n]["uncertainty"][s]
            points = "; ".join("(" + ", ".join(f"{v:.3g}" for v in p) + ")" for p in u["worst_point"])
            lines.append(_row(n, [_ci(u["mean"]), _ci(u["quantile"]), _ci(u["worst"]), points]))
    return lines + [""]


def render_gym_section(meta: dict[str, Any], A: dict[str, Any]) -> list[str]:
    """MJX against Gymnasium on the same initial states (or why the check was skipped)."""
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


def render_filmstrip_section(A: dict[str, Any]) -> list[str]:
    """The median seed's filmstrips (`filmstrips.render_filmstrips`) of the algorithms that have them."""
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


def render_sweep_section(sw: dict[str, Any]) -> list[str]:
    """The final return against the swept value (`report.sweep_analysis`), per algorithm, and best/worst values."""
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


def render_definitions(meta: dict[str, Any]) -> list[str]:
    """Every metric's definition (`DEFINITIONS`, EARLY and LATE filled in), then the study's notes."""
    lines = ["## Definitions", ""]
    early, late = meta.get("early_fraction", 0.1), meta.get("late_fraction", 0.25)
    for k, v in DEFINITIONS.items():
        lines.append(f"- **{k}**: {v.replace('EARLY', f'{early:g}').replace('LATE', f'{late:g}')}")
    for note in meta.get("notes", []):
        lines += ["", f"Note: {note}"]
    return lines


def render_markdown(study: dict[str, Any], an: dict[str, Any]) -> str:
    """report.md of the raw `study` and its analysis `an` (`report.analyse(study, ...)`)."""
    meta, names, A = study["meta"], list(an["algos"]), an["algos"]
    lines = (render_header(meta, names) + render_paper_table(A, names) + render_side_by_side(A, names)
             + render_sample_efficiency(an["step_budgets"], A, names) + render_stability(A, names)
             + render_wall_clock(A, names) + render_probability_of_improvement(an["probability_of_improvement"])
             + render_robustness(A, names)
             + (render_tradeoff(meta, A, names) if any(A[n].get("randomization") or A[n].get("uncertainty")
                                                       for n in names) else [])
             + render_gym_section(meta, A)
             + render_filmstrip_section({n: study["algos"][n] for n in names}))
    if an.get("sweep") and (an["sweep"]["algos"] or an["sweep"]["skipped"]):
        lines += render_sweep_section(an["sweep"])
    return "\n".join(lines + render_definitions(meta)) + "\n"
