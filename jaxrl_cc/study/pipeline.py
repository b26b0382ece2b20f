"""The whole study, one call: `run_study(StudyConfig(...))` trains, evaluates and reports.

1. Train (`training.train`): each algorithm's N seeds in one vmapped program into RUN_ROOT/ALGO,
   reused when finished, resumed when interrupted; with `--randomize PRESET`, also trained with domain
   randomization into RUN_ROOT/ALGO+PRESET (`study_runs`).
2. Evaluate (`evaluation.evaluate_run`, `evaluate_uncertainty`, and `gym_evaluate_run` for the Gymnasium
   tasks): the perturbation grid, the worst case on the task's uncertainty sets, and the Gymnasium
   cross-check; cached in the run folders.
3. Report (`report.write_report`): rewritten after each algorithm, so a cut-off study still
   leaves one; with `--sweep`, each algorithm's sweep run (`sweeps`) adds its section.

`plan_study` checks every option before anything is trained and resolves what the options
imply (the `--quick` sizes, the sweeps, the per-algorithm options).
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import asdict, replace
from typing import Any, NamedTuple

import numpy as np

from jaxrl_cc.common import checks
from jaxrl_cc.envs import robustness
from jaxrl_cc.evaluation import uncertainty
from jaxrl_cc.runs import checkpoint
from jaxrl_cc.study import interface
from jaxrl_cc.study.config import StudyConfig
from jaxrl_cc.study.evaluation import (GridInputs, evaluate_run, evaluate_uncertainty, gym_evaluate_run,
                                       precompile_evaluations)
from jaxrl_cc.study.filmstrips import render_filmstrips
from jaxrl_cc.study.report import write_report
from jaxrl_cc.runs.folder import finished, read_metrics, read_summary
from jaxrl_cc.study.training import check_trained_as, collect, slim, train
from jaxrl_cc.study.sweeps import collect_sweep, resolve_sweep, sweep_name, sweep_spec

COMMAND = "python experiments/compare.py"
"""The study's command line, as report.json and report.md record it (followed by its arguments)."""


class StudyPlan(NamedTuple):
    """What a `StudyConfig` resolves to (`plan_study`): sizes after `--quick`, sweeps, per-algorithm options."""
    preset: str
    num_seeds: int
    eval_episodes: int
    eval_steps: int
    gym_episodes: int  # at most eval_episodes
    sweeps: dict[str, tuple[tuple[str, ...], list[float]]]  # {algo: (fields, values)} of the algorithms swept
    skipped: dict[str, str]  # {algo: why it is not swept}
    sweep_seeds: int
    steps_cap: dict[str, int]  # --total-env-steps
    eval_cap: dict[str, int]  # --eval-every
    stop_at: dict[str, float]  # --stop-at-return
    buffer_cap: dict[str, int]  # --buffer-size
    out: str  # the report folder
    env: str | None = None  # the task (one of --envs), None: the preset's
    randomize: str | None = None  # --randomize: the preset of each algorithm's randomized run (None: none)


def parse_per_algo(items: list[str], what: str, kind: str = "count") -> dict[str, Any]:
    """`["ALGO=N", ...]` of option `--what` as `{ALGO: N}`, N of `kind` (`jaxrl_cc.common.checks`: an int for
    "count", a float for "finite"); ValueError for a malformed N or one that is not of the kind."""
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--{what} expects ALGO=N, got {item!r}")
        algo, value = item.split("=", 1)
        try:
            number = float(value)
        except ValueError:
            raise ValueError(f"--{what} {item!r}: N must be a number") from None
        if not math.isfinite(number):
            raise ValueError(f"--{what} {item!r}: N must be finite")
        out[algo] = int(number) if kind == "count" and number.is_integer() else number
        checks.check(f"--{what} {algo}", out[algo], kind)
    return out


def _plan_sweeps(config: StudyConfig, preset: str) -> tuple[dict[str, tuple[tuple[str, ...], list[float]]], dict[str, str]]:
    """`(sweeps, skipped)` of `--sweep`: each algorithm's resolved fields and values, or why it has none."""
    sweeps: dict[str, tuple[tuple[str, ...], list[float]]] = {}
    skipped: dict[str, str] = {}
    if not config.sweep:
        return sweeps, skipped
    if config.runs:
        raise ValueError("--sweep trains its own runs: it cannot be combined with --runs")
    for a in config.algos:
        r = resolve_sweep(config.sweep, *interface.split_entry(a, preset), config.quick)
        if r is None:
            skipped[a] = f"its config has no field {sweep_name(config.sweep)!r}"
        else:
            sweeps[a] = r
    if not sweeps:
        raise ValueError(f"--sweep {config.sweep!r}: none of {', '.join(config.algos)} has that field")
    return sweeps, skipped


def _plan_per_algo(config: StudyConfig) -> tuple[dict, dict, dict, dict]:
    """`(steps_cap, eval_cap, stop_at, buffer_cap)`, each checked against --algos (unless --runs)."""
    steps_cap = parse_per_algo(config.total_env_steps, "total-env-steps")
    eval_cap = parse_per_algo(config.eval_every, "eval-every")
    stop_at = parse_per_algo(config.stop_at_return, "stop-at-return", "finite")
    buffer_cap = parse_per_algo(config.buffer_size, "buffer-size")
    on_policy = sorted(a for a in buffer_cap if interface.split_entry(a, "")[0] in interface.on_policy_algos())
    if on_policy:
        off_policy = [a for a in interface.all_algos() if a not in interface.on_policy_algos()]
        raise ValueError(f"--buffer-size: {', '.join(on_policy)} has no replay buffer (off-policy algorithms: "
                         f"{', '.join(off_policy)})")
    for what, per_algo in (("total-env-steps", steps_cap), ("eval-every", eval_cap), ("stop-at-return", stop_at),
                           ("buffer-size", buffer_cap)):
        unknown = sorted(set(per_algo) - set(config.algos))
        if unknown and not config.runs:
            raise ValueError(f"--{what}: {', '.join(unknown)} not among --algos ({', '.join(config.algos)})")
    return steps_cap, eval_cap, stop_at, buffer_cap


def check_envs(config: StudyConfig) -> None:
    """Raise ValueError unless every `--envs` entry is a registered task with a reference score, named once,
    and the options go with several tasks."""
    from jaxrl_cc.study import tasks

    known = interface.env_names()
    for env in config.envs:
        if env not in known:
            raise ValueError(f"--envs {env}: unknown env; allowed: {', '.join(known)}")
        if env not in tasks.REFERENCES:
            raise ValueError(f"--envs {env}: no reference score to normalize it across tasks; tasks with one: "
                             f"{', '.join(tasks.REFERENCES)}")
    repeated = sorted({e for e in config.envs if config.envs.count(e) > 1})
    if repeated:
        raise ValueError(f"--envs names {', '.join(repeated)} more than once")
    if config.envs and config.runs:
        raise ValueError("--envs trains RUN_ROOT/ENV/ALGO: it cannot be combined with --runs")


def plan_study(config: StudyConfig, env: str | None = None) -> StudyPlan:
    """Check every option of `config` (ValueError naming the flag) and resolve what they imply.

    `--quick`: preset cheap, at most 2 seeds (also per sweep value), 4 evaluation episodes of at
    most 50 steps. `env` is the task of a one-task study of `--envs` (None: the preset's).
    """
    config.validate()
    check_envs(config)
    preset, num_seeds, eval_episodes, eval_steps = config.preset, config.num_seeds, config.eval_episodes, config.eval_steps
    if config.quick:
        preset, num_seeds = "cheap", min(num_seeds, 2)
        eval_episodes, eval_steps = min(eval_episodes, 4), min(eval_steps, 50)
    if preset not in interface.preset_names():
        raise ValueError(f"unknown preset {preset!r}; allowed: {', '.join(interface.preset_names())}")
    for a in config.algos:
        interface.check_algo(a)
    for p in config.perturbations:
        robustness.spec(p)
    randomize = None if config.randomize in (None, "none") else config.randomize
    if randomize is not None:
        interface.check_randomize(randomize)
        if config.runs:
            raise ValueError("--randomize trains the randomized runs: it cannot be combined with --runs")
    for name in config.uncertainty_sets:
        uncertainty.get(name)
    sweeps, skipped = _plan_sweeps(config, preset)
    sweep_seeds = config.sweep_seeds if config.sweep_seeds is not None else num_seeds
    if config.quick:
        sweep_seeds = min(sweep_seeds, 2)
    steps_cap, eval_cap, stop_at, buffer_cap = _plan_per_algo(config)
    if config.train_only and (config.runs or config.sweep):
        raise ValueError("--train-only trains RUN_ROOT/ALGO: it cannot be combined with --runs (already trained) "
                         "or --sweep")
    return StudyPlan(preset, num_seeds, eval_episodes, eval_steps, min(config.gym_episodes, eval_episodes), sweeps,
                     skipped, sweep_seeds, steps_cap, eval_cap, stop_at, buffer_cap,
                     config.out or os.path.join(config.run_root, "report"), env, randomize)


def check_found_runs(config: StudyConfig, plan: StudyPlan) -> None:
    """Before anything is trained or evaluated, so a refused study has done nothing: raise FileNotFoundError
    for a `--runs` folder that is not a finished run, ValueError for a finished run whose files cannot be
    read (`check_readable`), and for a run folder of the study (RUN_ROOT/ALGO, its randomized and sweep
    runs) holding a run of another algorithm or preset, or one trained otherwise
    (`training.check_trained_as`; `--retrain` replaces those)."""
    if config.runs:
        for run_dir in config.runs:
            if not finished(run_dir):
                raise FileNotFoundError(f"{run_dir!r} is not a finished run (needs summary.json, metrics.csv, and "
                                        "checkpoint/ or policy.msgpack)")
            check_readable(run_dir)
        return
    if config.retrain:
        return
    name = sweep_name(config.sweep) if config.sweep else None
    folders = [(e, d, rz, None, plan.buffer_cap.get(e)) for e, d, rz in study_runs(config, plan)]
    folders += [(a, os.path.join(config.run_root, f"sweep-{name}", a), None, sweep_spec(*plan.sweeps[a]), None)
                for a in plan.sweeps]
    for entry, run_dir, randomize, sweep, buffer_size in folders:
        if os.path.isfile(os.path.join(run_dir, "config.json")):
            algo, preset = entry_algo_preset(config, plan, entry)
            check_trained_as(run_dir, sweep, buffer_size, config.physics_precision, plan.env, randomize, algo, preset)
            if finished(run_dir):
                check_readable(run_dir)


def check_readable(run_dir: str) -> None:
    """Raise ValueError (one line naming the file) unless the finished run's config.json, summary.json and
    metrics.csv can be read."""
    interface.read_config(run_dir)
    read_summary(run_dir)
    read_metrics(run_dir)


def command_line(argv: list[str] | None) -> str:
    """The study's command as the reports record it: `COMMAND` and `argv` (default `sys.argv[1:]`)."""
    return COMMAND + " " + " ".join(sys.argv[1:] if argv is None else argv)


def entry_algo_preset(config: StudyConfig, plan: StudyPlan, entry: str) -> tuple[str, str]:
    """`(algo, preset)` an `--algos` entry trains with: ALGO@PRESET's own preset, else the study's; --quick trains
    every entry under cheap."""
    algo, preset = interface.split_entry(entry, plan.preset)
    return algo, plan.preset if config.quick else preset


def study_meta(config: StudyConfig, plan: StudyPlan, argv: list[str] | None) -> dict[str, Any]:
    """The report's `meta`: the command (`argv`, default `sys.argv[1:]`), device, versions, options, sizes."""
    return {"command": command_line(argv),
            "device": checkpoint.device_label(), "physics_precision": config.physics_precision,
            "packages": checkpoint.package_versions(), "args": asdict(config), "preset": plan.preset,
            "num_seeds": plan.num_seeds, "eval_episodes": plan.eval_episodes, "eval_steps": plan.eval_steps,
            "early_fraction": config.early_fraction, "late_fraction": config.late_fraction,
            "time": time.strftime("%Y-%m-%d %H:%M:%S"), "notes": [], "gym_episodes": plan.gym_episodes,
            "randomize": plan.randomize, "uncertainty_points": config.uncertainty_points,
            "uncertainty_quantile": uncertainty.DEFAULT_QUANTILE}


def _write(config: StudyConfig, plan: StudyPlan, study: dict[str, Any]) -> dict[str, str]:
    """Rewrite the report in `plan.out` from the study so far."""
    return write_report(plan.out, study, config.early_fraction, config.late_fraction, tuple(config.step_budgets))


def study_runs(config: StudyConfig, plan: StudyPlan) -> list[tuple[str | None, str, str | None]]:
    """`(--algos entry, run folder, randomization preset)` of every run of the study: RUN_ROOT/ALGO, followed with
    `--randomize PRESET` by RUN_ROOT/ALGO+PRESET (trained with domain randomization); `--runs` folders as given."""
    if config.runs:
        return [(None, d, None) for d in config.runs]
    out = []
    for a in config.algos:
        out.append((a, os.path.join(config.run_root, a), None))
        if plan.randomize is not None:
            out.append((a, os.path.join(config.run_root, f"{a}+{plan.randomize}"), plan.randomize))
    return out


def run_name(data: dict[str, Any], run_dir: str) -> str:
    """A run's name in the report: ALGO, ALGO@PRESET for an entry's folder of that name, + the randomization's
    preset for a randomized run (e.g. td3+strong)."""
    entry = f"{data['algo']}@{data['preset']}"  # an ALGO@PRESET entry's run is named as the entry
    name = entry if os.path.basename(run_dir).split("+")[0] == entry else data["algo"]
    rz = data.get("randomization")
    return f"{name}+{rz.get('preset') or 'randomized'}" if rz else name


def _train_one(config: StudyConfig, plan: StudyPlan, algo: str, run_dir: str, randomize: str | None = None) -> None:
    """Train (or reuse, or resume) RUN_ROOT/ALGO (an `--algos` entry: ALGO or ALGO@PRESET; with `randomize`, its
    randomized run RUN_ROOT/ALGO+PRESET), then slim it with --slim."""
    algo_name, preset = entry_algo_preset(config, plan, algo)
    how = train(algo_name, run_dir, preset, plan.num_seeds, config.seed, config.budget_s, plan.steps_cap.get(algo),
                plan.eval_cap.get(algo), config.checkpoint_every, config.retrain, stop_at_return=plan.stop_at.get(algo),
                buffer_size=plan.buffer_cap.get(algo), physics_precision=config.physics_precision,
                eval_in_loop=config.eval_in_loop, env=plan.env, randomize=randomize)
    label = os.path.basename(run_dir)
    print(f"[{label}] {how}: {run_dir}", flush=True)
    if config.slim:
        freed = slim(run_dir)
        print(f"[{label}] " + (f"slimmed: {freed / 2**20:.1f} MiB of checkpoint deleted" if freed
                              else "already slim"), flush=True)


def _plain(d: dict[str, Any]) -> dict[str, Any]:
    """`d` with its numpy arrays as nested lists."""
    return {k: (np.asarray(v).tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}


def _gym_check(config: StudyConfig, plan: StudyPlan, meta: dict[str, Any], data: dict[str, Any], run_dir: str) -> None:
    """Add the Gymnasium cross-check to the `data` of a run on a Gymnasium task (`data["gym"]`); say in `meta` why
    not, or its cap."""
    if interface.gymnasium_id(data["env"]) and plan.gym_episodes > 0:
        data["gym"] = _plain(gym_evaluate_run(run_dir, plan.gym_episodes, plan.eval_steps, config.seed,
                                              plan.eval_episodes, config.reevaluate))
        if plan.gym_episodes < config.gym_episodes:
            meta["gym_note"] = (f"--gym-episodes {config.gym_episodes} capped at the {plan.eval_episodes} MJX "
                                "evaluation episodes whose initial states it reuses.")
    elif plan.gym_episodes == 0:
        meta["gym_note"] = "disabled (--gym-episodes 0)."
    else:
        meta["gym_note"] = (f"the {data['env']} task (the --quick preset) has no Gymnasium equivalent; the "
                            "check runs for the Gymnasium tasks (walker2d, hopper, halfcheetah, ant, humanoid).")


def _evaluate_one(config: StudyConfig, plan: StudyPlan, study: dict[str, Any], run_dir: str,
                  inputs: GridInputs | None) -> dict[str, str]:
    """Evaluate a finished run (grid, Gymnasium, filmstrips), add it to `study`, and rewrite the report."""
    meta = study["meta"]
    evaluation = evaluate_run(run_dir, tuple(config.perturbations), plan.eval_episodes, plan.eval_steps, config.seed,
                              config.reevaluate, inputs=inputs)
    data = collect(run_dir, evaluation)
    data["uncertainty"] = evaluate_uncertainty(run_dir, tuple(config.uncertainty_sets), config.uncertainty_points,
                                               plan.eval_episodes, plan.eval_steps, config.seed, config.reevaluate)
    _gym_check(config, plan, meta, data, run_dir)
    if interface.gymnasium_id(data["env"]) and config.filmstrips:
        data["filmstrips"] = render_filmstrips(run_dir, plan.out, data["returns"], config.filmstrip_push,
                                               plan.eval_steps)
    name = run_name(data, run_dir)
    name = name if name not in study["algos"] else f"{name}:{os.path.basename(run_dir)}"
    study["algos"][name] = data
    meta["env"] = data["env"]
    meta["num_cells"] = len(data["cells"])
    if data["env"] == "point_mass" and not meta["notes"]:
        meta["notes"].append("PointMass ignores every perturbation (it has no physics to perturb), so its "
                             "robustness curves are flat: the quick preset checks the pipeline, not robustness.")
    paths = _write(config, plan, study)
    print(f"[{name}] report updated in {plan.out} (evaluation {data['eval_s']:.1f} s"
          f"{', cached' if evaluation['cached'] else ''})", flush=True)
    return paths


def run_sweeps(config: StudyConfig, plan: StudyPlan, study: dict[str, Any]) -> dict[str, str]:
    """Train (or reuse) each algorithm's sweep run into RUN_ROOT/sweep-NAME/ALGO, then rewrite the report.

    A sweep whose training stops on a non-finite value (one diverging value stops the whole
    vmapped program) is reported as skipped, with the reason.
    """
    name = sweep_name(config.sweep)
    study["sweep"] = {"spec": config.sweep, "name": name, "algos": {}, "skipped": dict(plan.skipped)}
    paths: dict[str, str] = {}
    for algo, (fields, values) in plan.sweeps.items():
        run_dir = os.path.join(config.run_root, f"sweep-{name}", algo)
        spec = sweep_spec(fields, values)
        try:
            algo_name, preset = entry_algo_preset(config, plan, algo)
            how = train(algo_name, run_dir, preset, plan.sweep_seeds, config.seed, config.budget_s,
                        plan.steps_cap.get(algo), plan.eval_cap.get(algo), config.checkpoint_every, config.retrain,
                        sweep=spec, physics_precision=config.physics_precision, eval_in_loop=config.eval_in_loop,
                        env=plan.env)
        except interface.NonFiniteError as err:
            study["sweep"]["skipped"][algo] = f"training stopped: {err}"
            print(f"[{algo}] sweep {spec}: {err}", flush=True)
        else:
            print(f"[{algo}] sweep {spec} {how}: {run_dir}", flush=True)
            study["sweep"]["algos"][algo] = collect_sweep(run_dir)
        paths = _write(config, plan, study)
    return paths


def run_tasks(config: StudyConfig, argv: list[str] | None = None) -> dict[str, str]:
    """`--envs`: the one-task study on each task (RUN_ROOT/ENV/ALGO, report OUT/ENV/), then the aggregate
    (OUT/report.md, aggregate.json, performance_profiles.png; `aggregate.write_aggregate`)."""
    from jaxrl_cc.study.aggregate import write_aggregate

    check_envs(config)
    out = config.out or os.path.join(config.run_root, "report")
    subs = {env: replace(config, envs=(), run_root=os.path.join(config.run_root, env), out=os.path.join(out, env))
            for env in config.envs}
    for env, sub in subs.items():  # every task's options and found runs checked before any task trains
        check_found_runs(sub, plan_study(sub, env))
    task_outs = {}
    for env, sub in subs.items():
        print(f"== task {env}", flush=True)
        run_study(sub, argv, env=env)
        task_outs[env] = sub.out
    if config.train_only:
        return {}
    meta = {"command": command_line(argv), "device": checkpoint.device_label(),
            "packages": checkpoint.package_versions(), "envs": list(config.envs), "time": time.strftime("%Y-%m-%d %H:%M:%S")}
    paths = write_aggregate(out, task_outs, meta)
    print(f"cross-task report in {out}", flush=True)
    return paths


def run_study(config: StudyConfig, argv: list[str] | None = None, env: str | None = None) -> dict[str, str]:
    """Train, evaluate and report the study of `config`; returns the report's paths ({} with --train-only).

    `argv` is the command line recorded in the report (default `sys.argv[1:]`). With `--envs`, the
    study runs on each task and aggregates them (`run_tasks`); `env` is the task of one of those
    one-task studies. Raises ValueError for a bad option, FileNotFoundError for a `--runs` folder
    that is not a finished run.
    """
    if config.envs:
        return run_tasks(config, argv)
    plan = plan_study(config, env)
    check_found_runs(config, plan)
    study: dict[str, Any] = {"meta": study_meta(config, plan, argv), "algos": {}}
    entries = study_runs(config, plan)
    run_dirs = [d for _, d, _ in entries]
    paths: dict[str, str] = {}
    precompiled: dict[str, GridInputs] = {}
    if not config.train_only and (config.runs or (not config.retrain and all(finished(d) for d in run_dirs))):
        # nothing to train: compile every grid still to evaluate at once (accelerators only)
        precompiled = precompile_evaluations(run_dirs, tuple(config.perturbations), plan.eval_episodes,
                                             plan.eval_steps, config.seed, config.reevaluate)
    for algo, run_dir, randomize in entries:
        if not config.runs:  # (--runs folders: checked by check_found_runs)
            _train_one(config, plan, algo, run_dir, randomize)
            if config.train_only:
                continue
        paths = _evaluate_one(config, plan, study, run_dir, precompiled.get(run_dir))
    if config.sweep:  # (refused with --train-only, which has written no report: paths is {})
        paths = run_sweeps(config, plan, study)
    return paths
