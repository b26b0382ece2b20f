"""Hyperparameter sensitivity: what `--sweep SPEC` sweeps for each algorithm, and a sweep run's results.

For each algorithm, seeds x values of one numeric hyperparameter (or of several set together)
train in ONE vmapped program (`runner.run(sweep=...)`) into RUN_ROOT/sweep-NAME/ALGO; the report
puts the final return against the value (`report.sweep_analysis`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jaxrl_cc.study import interface
from jaxrl_cc.runs.folder import read_summary

# `--sweep lr`: every learning-rate field of each algorithm, set to the same value (see resolve_sweep).
LR_FIELDS = {"sac": ("actor_lr", "critic_lr", "alpha_lr"), "td3": ("actor_lr", "critic_lr"),
             "ddpg": ("actor_lr", "critic_lr"), "ppo": ("lr",), "a2c": ("lr",)}
# default grid: multiples of the algorithm's default, log-spaced (half a decade apart)
LR_FACTORS = (0.1, 10 ** -0.5, 1.0, 10 ** 0.5, 10.0)
LR_FACTORS_QUICK = (10 ** -0.5, 1.0, 10 ** 0.5)


def _default_lr_grid(config: Any, algo: str, fields: tuple[str, ...], quick: bool) -> list[float]:
    """`LR_FACTORS` (or `LR_FACTORS_QUICK`) times the common value of `fields`, to 2 significant digits."""
    base = {float(getattr(config, f)) for f in fields}
    if len(base) != 1:
        raise ValueError(f"--sweep lr: {algo}'s learning rates {dict((f, getattr(config, f)) for f in fields)} "
                         "differ; sweep one field explicitly (FIELD=V1,V2,...)")
    b = base.pop()
    return [float(f"{b * f:.2g}") for f in (LR_FACTORS_QUICK if quick else LR_FACTORS)]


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
    name, _, values_text = spec.partition("=")
    name = name.strip()
    if not name:
        raise ValueError(f"--sweep {spec!r}: expected lr, lr=V1,V2,... or FIELD=V1,V2,...")
    config = interface.algo_config(algo, preset)
    if name == "lr":
        fields = LR_FIELDS[algo]
    else:
        fields = tuple(name.split("+"))
        if any(f not in interface.numeric_fields(config) for f in fields):
            return None
    if values_text:
        values = [interface.parse_value(v) for v in values_text.split(",") if v.strip()]
    elif name == "lr":
        values = _default_lr_grid(config, algo, fields, quick)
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


def sweep_spec(fields: tuple[str, ...], values: list[float]) -> str:
    """The runner's `FIELD1+FIELD2=V1,V2,...` for resolved fields and values (6 significant digits)."""
    return "+".join(fields) + "=" + ",".join(f"{v:.6g}" for v in values)


def collect_sweep(run_dir: str) -> dict[str, Any]:
    """A finished sweep run's final returns by value: values [V], final_return [V, S] (rows follow the labels)."""
    cfg = interface.read_config(run_dir)
    summary = read_summary(run_dir)
    values = [float(v) for v in cfg["sweep_values"]]
    final = np.asarray(summary["final_eval_return"], np.float64)
    seeds = len(final) // len(values)  # runner order: value-major, then seeds (see runner.run's labels)
    return {"algo": cfg["algo"], "run_dir": run_dir, "fields": cfg["sweep_field"].split("+"), "values": values,
            "labels": cfg["labels"], "final_return": final.reshape(len(values), seeds).tolist(),
            "default": float(cfg["algo_config"][cfg["sweep_field"].split("+")[0]]),
            "env_steps_per_program": summary["env_steps_per_program"], "train_s": summary["train_s"],
            "compile_s": summary["compile_and_warmup_s"]}
