"""Domain randomization: every training environment draws its `Perturbation` from ranges at every reset.

    rz = resolve("strong")                                     # a preset (PRESETS)
    rz = resolve(None, ["mass_scale=0.5:1.5", "body_mass[1]=1:5"])   # ranges of one's own
    sampler = rz.sampler(env)                                  # its arrays (a pytree), for this env
    pert = draw(sampler, key)                                  # one environment's Perturbation
    wrapped = AutoReset(env, sampler)                          # each reset draws one (envs.wrappers)

A `Randomization` is a box of ranges (`jaxrl_cc.envs.boxes`: scalar fields, or absolute masses and
frictions by body or geom index), each drawn uniformly, and `fields_per_reset`: None draws every
range at every reset; k draws k of them (chosen uniformly at every reset) and keeps the others
nominal. The draw's key is its own (`AutoReset` folds it from the reset key), so a run stays
bit-reproducible, and the reset keys are those of a run without randomization: zero-width
ranges at the nominal values give exactly the nominal perturbation.

The presets are the study's perturbation grid (`jaxrl_cc.envs.robustness.SUITE`) made continuous:

* `mild`: every field from nominal to the grid's first severity (mass x1.25, friction x0.75,
  actuator x0.8, observation noise 0.05, action noise 0.1, pushes of 2.5 N s, reset noise x5),
  all drawn at every reset;
* `strong`: every field from nominal to the grid's largest severity (mass x2, friction x0.1,
  actuator x0.2, observation noise 0.4, action noise 0.8, pushes of 20 N s, reset noise x40), one
  field per reset, as the grid perturbs one field per cell: the training distribution then holds
  every perturbed cell of the grid. Drawing every field at once at these ranges would put nearly
  every environment under several severe perturbations together, which the grid never tests.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxrl_cc.envs import boxes, robustness
from jaxrl_cc.envs.perturb import Perturbation

WHAT = "--randomize-range"


def _grid_box(severity: int) -> boxes.Box:
    """Each SUITE field from nominal to its `severity`-th grid severity (1: the first nonzero, -1: the largest)."""
    out = []
    for sp in robustness.SUITE.values():
        lo, hi = sorted((sp.base, round(sp.value(sp.severities[severity]), 12)))  # 1 - 0.9 is 0.1
        out.append((sp.field, lo, hi))
    return tuple(out)


@dataclass(frozen=True)
class Randomization:
    """What training draws from: `box` (each range uniform) and how many of its ranges each reset draws."""

    box: boxes.Box
    fields_per_reset: int | None = None
    """None: every range at every reset; k: k ranges chosen uniformly at each reset, the others nominal"""
    preset: str | None = None
    """the preset the box came from (None: ranges given one by one)"""

    def __post_init__(self) -> None:
        k = self.fields_per_reset
        integer = isinstance(k, (int, np.integer)) and not isinstance(k, bool)
        if k is not None and (not integer or not 1 <= k <= len(self.box)):
            raise ValueError(f"--randomize-fields {k!r} is invalid; allowed: an int in 1..{len(self.box)} "
                             f"(the number of ranges) or none")

    def to_dict(self) -> dict[str, Any]:
        """What config.json records (`"randomization"`)."""
        return {"preset": self.preset, "ranges": boxes.to_dict(self.box), "fields_per_reset": self.fields_per_reset}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Randomization:
        box = boxes.from_dict(d["ranges"], "config.json randomization")
        return cls(box, d.get("fields_per_reset"), d.get("preset"))

    @classmethod
    def of_run(cls, cfg: dict[str, Any]) -> Randomization | None:
        """The randomization a run's config.json records (`randomization`); None for a nominal run."""
        return cls.from_dict(cfg["randomization"]) if cfg.get("randomization") else None

    def sampler(self, env: Any) -> Sampler:
        """The arrays `draw` needs for `env` (absolute fields need its model: `boxes.check_env`)."""
        boxes.check_env(self.box, env, WHAT)
        base = boxes.nominal(self.box, env)
        lo = np.array([b[1] for b in self.box], np.float32)
        hi = np.array([b[2] for b in self.box], np.float32)
        return Sampler(jnp.asarray(lo), jnp.asarray(hi), jnp.asarray(boxes.nominal_values(self.box, env)), base,
                       boxes.dims(self.box), self.fields_per_reset)


PRESETS: dict[str, Randomization] = {
    "mild": Randomization(_grid_box(1), None, "mild"),
    "strong": Randomization(_grid_box(-1), 1, "strong"),
}


@struct.dataclass
class Sampler:
    """A `Randomization` resolved for one env: bounds and nominal values `[D]`, the nominal perturbation."""

    low: jax.Array  # [D]
    high: jax.Array  # [D]
    nominal_values: jax.Array  # [D] each dimension's value in `nominal`
    nominal: Perturbation  # the neutral perturbation with the box's absolute fields at the model's values
    dims: tuple[boxes.Dim, ...] = struct.field(pytree_node=False)
    fields_per_reset: int | None = struct.field(pytree_node=False, default=None)


def draw(sampler: Sampler, key: jax.Array) -> Perturbation:
    """One environment's perturbation: each dimension uniform in [low, high] (`fields_per_reset` of them,
    chosen uniformly, where it is set; the others nominal). A zero-width range gives exactly its bound."""
    k_value, k_pick = jax.random.split(key)
    u = jax.random.uniform(k_value, sampler.low.shape)
    values = sampler.low + (sampler.high - sampler.low) * u  # low + 0 * u is low, bit for bit
    k = sampler.fields_per_reset
    if k is not None and k < len(sampler.dims):
        chosen = jax.random.permutation(k_pick, len(sampler.dims)) < k  # a uniform k-subset
        values = jnp.where(chosen, values, sampler.nominal_values)
    return boxes.at(values, sampler.dims, sampler.nominal)


def resolve(preset: str | None, ranges: Sequence[str] = (), fields_per_reset: int | None = None
            ) -> Randomization | None:
    """The randomization of `--randomize PRESET`, `--randomize-range FIELD=LOW:HIGH ...` (on top of the
    preset's ranges, or alone: all drawn at every reset) and `--randomize-fields K`; None for none."""
    if preset in (None, "none"):
        if not ranges:
            if fields_per_reset is not None:
                raise ValueError("--randomize-fields needs ranges to draw from: give --randomize or --randomize-range")
            return None
        base = Randomization((), None, None)
    elif preset in PRESETS:
        base = PRESETS[preset]
    else:
        raise ValueError(f"--randomize {preset!r} is not a preset; allowed: none, {', '.join(PRESETS)}")
    box = dict((name, (lo, hi)) for name, lo, hi in base.box)
    for text in ranges:
        name, lo, hi = boxes.parse_range(text, WHAT)
        box[name] = (lo, hi)
    checked = boxes.check_box([(n, *b) for n, b in box.items()], WHAT)
    k = fields_per_reset if fields_per_reset is not None else base.fields_per_reset
    return Randomization(checked, k, base.preset)
