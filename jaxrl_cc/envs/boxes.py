"""Boxes over `Perturbation` fields: the ranges of domain randomization and the uncertainty sets.

A box is a tuple of `(name, low, high)`, one per dimension. A name is a scalar field of
`Perturbation` (`mass_scale`, `friction_scale`, `actuator_scale`, `obs_noise`, `action_noise`,
`push_impulse`, `push_rate`, `init_noise`) or an absolute one with the index of a body or geom of
the MuJoCo model: `body_mass[I]` (kg) or `geom_friction[I]` (sliding friction).

    box = check_box([("mass_scale", 0.5, 2.0), ("body_mass[1]", 0.1, 5.0)], "--randomize-range")
    base = nominal(box, env)                 # neutral, with the model's masses where the box names one
    nominal_values(box, env)                 # [D] each dimension's nominal value
    pert = at(values, dims(box), base)       # values [..., D] -> the Perturbation at those points

Every check raises a ValueError that names where the box came from (`what`), the dimension, the
value and what is allowed.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl_cc.envs.perturb import ABSOLUTE, FIELDS, Perturbation, neutral

Box = tuple[tuple[str, float, float], ...]
Dim = tuple[str, int | None]  # (field, index): index None for a scalar field

SCALARS = tuple(f for f in FIELDS if f not in ABSOLUTE)
POSITIVE = ("mass_scale", "friction_scale", "actuator_scale", "body_mass", "geom_friction")  # > 0; the rest >= 0
_INDEXED = re.compile(r"^(\w+)\[(\d+)\]$")


def allowed_names() -> str:
    """The names a box dimension may have, in words."""
    return ", ".join(SCALARS) + ", " + ", ".join(f"{f}[I]" for f in ABSOLUTE)


def parse_name(name: Any, what: str) -> Dim:
    """`(field, index)` of a dimension's name: `mass_scale` -> ("mass_scale", None), `body_mass[1]` ->
    ("body_mass", 1)."""
    if isinstance(name, str) and name in SCALARS:
        return name, None
    m = _INDEXED.match(name) if isinstance(name, str) else None
    if m is None or m.group(1) not in ABSOLUTE:
        raise ValueError(f"{what}: unknown perturbation field {name!r}; allowed: {allowed_names()}")
    return m.group(1), int(m.group(2))


def parse_range(text: str, what: str) -> tuple[str, float, float]:
    """`FIELD=LOW:HIGH` (a single `FIELD=V` is the zero-width range V:V) -> (name, low, high), unchecked."""
    name, eq, bounds = text.partition("=")
    low, colon, high = bounds.partition(":")
    try:
        lo = float(low)
        hi = float(high) if colon else lo
    except ValueError:
        lo = hi = None
    if not eq or lo is None:
        raise ValueError(f"{what} expects FIELD=LOW:HIGH (e.g. mass_scale=0.5:1.5), got {text!r}")
    return name.strip(), lo, hi


def check_box(box: Sequence[Sequence[Any]], what: str) -> Box:
    """`box` as a `Box` of floats: known names, each once, finite bounds with low <= high, inside the field's
    domain (scales, masses and frictions > 0; noises, pushes, rates and initial-noise factors >= 0)."""
    out, seen = [], set()
    for entry in box:
        try:
            name, lo, hi = entry
        except (TypeError, ValueError):
            raise ValueError(f"{what}: expected (FIELD, LOW, HIGH), got {entry!r}") from None
        field, _ = parse_name(name, what)
        if name in seen:
            raise ValueError(f"{what}: {name} is given twice")
        seen.add(name)
        for v in (lo, hi):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
                raise ValueError(f"{what}: {name}={lo!r}:{hi!r} needs finite numbers")
        lo, hi = float(lo), float(hi)
        if lo > hi:
            raise ValueError(f"{what}: {name}={lo:g}:{hi:g} has low > high; allowed: LOW <= HIGH")
        positive = field in POSITIVE
        if (lo <= 0) if positive else (lo < 0):
            raise ValueError(f"{what}: {name}={lo:g}:{hi:g} is out of range; allowed: {name} "
                             f"{'> 0' if positive else '>= 0'}")
        out.append((name, lo, hi))
    return tuple(out)


def dims(box: Box) -> tuple[Dim, ...]:
    """Each dimension's `(field, index)`."""
    return tuple(parse_name(name, "box") for name, _, _ in box)


def check_env(box: Box, env: Any, what: str) -> None:
    """The indices of the box's absolute fields exist in `env`'s model (which must have one to name them);
    `body_mass[0]`, the world body, has no mass to set."""
    for (name, _, _), (field, index) in zip(box, dims(box)):
        if index is None:
            continue
        model = getattr(env, "model", None)
        if model is None or not hasattr(model, field):
            raise ValueError(f"{what}: {name} needs a MuJoCo env (one with a model); {type(env).__name__} has none")
        size = getattr(model, field).shape[0]
        low = 1 if field == "body_mass" else 0
        if not low <= index < size:
            raise ValueError(f"{what}: {name} is not in {type(env).__name__}'s model; allowed: {field}[{low}] to "
                             f"{field}[{size - 1}]")


def model_values(env: Any, field: str) -> jax.Array:
    """The env's model values of an absolute field, float32: `body_mass [nbody]`, `geom_friction [ngeom]` (sliding)."""
    values = getattr(env.model, field)
    return jnp.asarray(values[:, 0] if field == "geom_friction" else values, jnp.float32)


def nominal(box: Box, env: Any) -> Perturbation:
    """The neutral perturbation with the structure of the box's points: the model's values of each absolute
    field the box names (so that it changes nothing), None for the others."""
    absolute = {field for field, index in dims(box) if index is not None}
    return neutral().replace(**{field: model_values(env, field) for field in absolute})


def nominal_values(box: Box, env: Any) -> np.ndarray:
    """`[D]` float32: each dimension's nominal value, `Perturbation`'s default or `env`'s model value (numpy,
    so that it can be taken inside a trace too)."""
    defaults = Perturbation()
    out = []
    for field, index in dims(box):
        if index is None:
            out.append(getattr(defaults, field))
        else:
            values = np.asarray(getattr(env.model, field), np.float32)
            out.append(values[index, 0] if field == "geom_friction" else values[index])
    return np.asarray(out, np.float32)


def _broadcast(field: str, x: Any, lead: tuple[int, ...]) -> jax.Array:
    """A leaf of `field` as float32 of shape `lead` (scalar fields) or `lead + [k]` (absolute fields)."""
    x = jnp.asarray(x, jnp.float32)
    return jnp.broadcast_to(x, lead + (x.shape[-1:] if field in ABSOLUTE else ()))


def at(values: jax.Array, dimensions: Sequence[Dim], base: Perturbation) -> Perturbation:
    """`base` with dimension d set to `values[..., d]` (traceable); `values [..., D]`, and every leaf of the
    result has the leading shape of `values` (`base` is one environment's perturbation)."""
    values = jnp.asarray(values, jnp.float32)
    lead = values.shape[:-1]
    fields = {f: _broadcast(f, v, lead) for f in FIELDS if (v := getattr(base, f)) is not None}
    for d, (field, index) in enumerate(dimensions):
        if index is None:
            fields[field] = values[..., d]
        elif field not in fields:
            raise ValueError(f"boxes.at: {field}[{index}] needs a base with {field} set (boxes.nominal(box, env))")
        else:
            fields[field] = fields[field].at[..., index].set(values[..., d])
    return base.replace(**fields)


def to_dict(box: Box) -> dict[str, list[float]]:
    """`{name: [low, high]}`, in the box's order (what config.json records)."""
    return {name: [lo, hi] for name, lo, hi in box}


def from_dict(ranges: dict[str, Sequence[float]], what: str) -> Box:
    """The checked box of `{name: [low, high]}`."""
    return check_box([(name, *bounds) for name, bounds in ranges.items()], what)
