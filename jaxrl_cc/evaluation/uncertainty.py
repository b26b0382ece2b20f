"""Worst-case evaluation on uncertainty sets: boxes over perturbation fields, evaluated at a grid of their
points or at points drawn in them, every point of every set in one compiled program.

    uset = SETS["rrls_walker_2d"]                              # the floor's friction x the torso's mass
    perts, points = grid_points(uset, env, per_dim=5)          # Perturbation leaves [P], points [P, D]
    out = evaluate_sets(env, policy, params, key, [uset], E, T, per_dim=5)   # {name: SetResult}
    out[uset.name].summary["worst"]                            # [S] each seed's worst point of the set

A set's summary reduces each seed's mean return at each point (over its E episodes) over the
points: `mean`, `worst` (the minimum), `quantile` (the `q`-quantile, linear interpolation; 0.1 by
default) and `worst_point` (the coordinates of the minimum). As in `evaluate.evaluate_grid`, every
point runs the same episodes (the same reset keys and noise draws).

The RRLS sets (Zouitine et al. 2024, `rrls/envs/walker.py`, `Walker2dParamsBound`) give absolute
values on the MuJoCo model: the floor's sliding friction (geom 0) in [0.1, 4.0], the torso's mass
(body 1) in [0.1, 5.0] kg and the right thigh's (body 2) in [0.1, 6.0] kg; the 1-, 2- and
3-dimensional sets take the first one, two or three. On Walker2d-v5's model (`describe` gives the
numbers) the torso weighs 3.67 kg and the thigh 4.06 kg, both inside their ranges and above their
middles; the floor's friction is 0.7, but MuJoCo gives a contact the larger friction of its two
geoms, and v5's feet have 1.9 (v4's right foot 0.9), its other bodies 0.9: a floor friction below
0.9 changes no contact at all, and the feet's contacts only above 1.9, so the set's low end is the
nominal walker.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl_cc.envs import boxes
from jaxrl_cc.training import evaluate
from jaxrl_cc.envs.perturb import Perturbation

DEFAULT_QUANTILE = 0.1


@dataclass(frozen=True)
class UncertaintySet:
    """A named box over perturbation fields (`jaxrl_cc.envs.boxes`), for the env registered as `env` (None: any)."""

    name: str
    box: boxes.Box
    env: str | None = None
    source: str = ""

    def __post_init__(self) -> None:
        boxes.check_box(self.box, f"uncertainty set {self.name!r}")


_RRLS = "RRLS (Zouitine et al. 2024), rrls/envs/walker.py, Walker2dParamsBound"
_RRLS_WALKER = (("geom_friction[0]", 0.1, 4.0), ("body_mass[1]", 0.1, 5.0), ("body_mass[2]", 0.1, 6.0))

SETS: dict[str, UncertaintySet] = {
    f"rrls_walker_{d}d": UncertaintySet(f"rrls_walker_{d}d", _RRLS_WALKER[:d], "walker2d", _RRLS) for d in (1, 2, 3)
}


def get(name: str) -> UncertaintySet:
    if name not in SETS:
        raise ValueError(f"unknown uncertainty set {name!r}; allowed: {', '.join(SETS)}")
    return SETS[name]


def sets_for(env_name: str, names: Sequence[str]) -> list[UncertaintySet]:
    """The sets among `names` defined for `env_name` (or for any env), checked by name."""
    return [s for s in (get(n) for n in names) if s.env in (None, env_name)]


def _check_count(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return int(value)


def grid_coordinates(uset: UncertaintySet, per_dim: int) -> np.ndarray:
    """`[P, D]` float32: `per_dim` evenly spaced values per dimension (both ends included; one for a zero-width
    range), every combination, the first dimension slowest."""
    _check_count("per_dim", per_dim)
    axes = [np.unique(np.linspace(lo, hi, per_dim, dtype=np.float64)) for _, lo, hi in uset.box]
    return np.asarray(list(itertools.product(*axes)), np.float32).reshape(-1, len(uset.box))


def sampled_coordinates(uset: UncertaintySet, num_samples: int, key: jax.Array) -> np.ndarray:
    """`[num_samples, D]` float32: points drawn uniformly in the box from `key`."""
    _check_count("num_samples", num_samples)
    lo, hi = (np.array([b[i] for b in uset.box], np.float32) for i in (1, 2))
    u = np.asarray(jax.random.uniform(key, (num_samples, len(uset.box))))
    return lo + (hi - lo) * u


def perturbations(uset: UncertaintySet, coordinates: np.ndarray, base: Perturbation) -> Perturbation:
    """The perturbations `[P]` at `coordinates [P, D]`: `base` (one env's, e.g. `boxes.nominal(box, env)`) with
    each dimension set."""
    return boxes.at(coordinates, boxes.dims(uset.box), base)


def grid_points(uset: UncertaintySet, env: Any, per_dim: int) -> tuple[Perturbation, np.ndarray]:
    """`(perturbations [P], coordinates [P, D])` of the set's grid on `env` (the other fields nominal)."""
    boxes.check_env(uset.box, env, f"uncertainty set {uset.name!r}")
    coords = grid_coordinates(uset, per_dim)
    return perturbations(uset, coords, boxes.nominal(uset.box, env)), coords


def worst_case(returns: Any, quantile: float = DEFAULT_QUANTILE) -> dict[str, np.ndarray]:
    """Per seed, over the points of a set: `returns [S, P, E]` -> `mean`, `worst`, `quantile` `[S]` of the mean
    return at each point (over its episodes), and `worst_index` `[S]` (the point of the minimum)."""
    if not 0.0 <= quantile <= 1.0:
        raise ValueError(f"quantile must be in [0, 1], got {quantile!r}")
    cell = np.asarray(returns, np.float64).mean(-1)  # [S, P]
    return {"mean": cell.mean(1), "worst": cell.min(1), "quantile": np.quantile(cell, quantile, axis=1),
            "worst_index": cell.argmin(1)}


class SetResult(NamedTuple):
    """One set's evaluation: its points, the episodes at each (`[S, P, E]`) and the summary over the points."""

    coordinates: np.ndarray  # [P, D]
    result: evaluate.EvalResult  # leaves [S, P, E]
    summary: dict[str, np.ndarray]  # worst_case(...) with worst_point [S, D]


def _union_base(sets: Sequence[UncertaintySet], env: Any) -> Perturbation:
    """The nominal perturbation with every absolute field any of the sets names (one structure for all)."""
    names = {name: (name, lo, hi) for s in sets for name, lo, hi in s.box}
    return boxes.nominal(tuple(names.values()), env)


def set_perturbations(sets: Sequence[UncertaintySet], env: Any, per_dim: int | None = None,
                      num_samples: int | None = None, key: jax.Array | None = None
                      ) -> tuple[Perturbation, list[np.ndarray]]:
    """Every set's points on `env` as one batch: (perturbations `[sum of P]`, each set's coordinates `[P, D]`).

    The grid (`per_dim`) or `num_samples` points drawn in each set (keys folded from `key` by the set's
    position), exactly one of them."""
    if (per_dim is None) == (num_samples is None):
        raise ValueError("give either per_dim (a grid) or num_samples (drawn points), not both or neither")
    if not sets:
        raise ValueError("evaluate_sets needs at least one uncertainty set")
    base = _union_base(sets, env)
    perts, coords = [], []
    for i, s in enumerate(sets):
        boxes.check_env(s.box, env, f"uncertainty set {s.name!r}")
        c = (grid_coordinates(s, per_dim) if per_dim is not None
             else sampled_coordinates(s, num_samples, jax.random.fold_in(key, i)))
        perts.append(perturbations(s, c, base))
        coords.append(c)
    return jax.tree.map(lambda *xs: jnp.concatenate(xs), *perts), coords


def evaluate_sets(env: Any, policy: Any, params: Any, key: jax.Array, sets: Sequence[UncertaintySet],
                  num_episodes: int, num_steps: int, per_dim: int | None = None, num_samples: int | None = None,
                  sample_key: jax.Array | None = None, quantile: float = DEFAULT_QUANTILE) -> dict[str, SetResult]:
    """Every set's points in one compiled program (`evaluate.run_grid`: seeds x points x episodes), each set
    summarized by `worst_case`. `params` has a leading seed axis S; see `set_perturbations` for the points."""
    perts, coords = set_perturbations(sets, env, per_dim, num_samples, sample_key)
    out = evaluate.run_grid(env, policy, params, key, perts, num_episodes, num_steps)
    results, start = {}, 0
    for s, c in zip(sets, coords):
        part = evaluate.EvalResult(*(x[:, start:start + len(c)] for x in out))
        summary = worst_case(part.returns, quantile)
        summary["worst_point"] = c[summary["worst_index"]]
        results[s.name] = SetResult(c, part, summary)
        start += len(c)
    return results


def describe(uset: UncertaintySet, env: Any) -> list[dict[str, Any]]:
    """Where `env`'s nominal values sit in the set: per dimension its name, low, high, the model's value and
    its position in the range (0 at low, 1 at high)."""
    boxes.check_env(uset.box, env, f"uncertainty set {uset.name!r}")
    nominal = boxes.nominal_values(uset.box, env)
    return [{"name": name, "low": lo, "high": hi, "nominal": float(v), "position": float((v - lo) / (hi - lo))}
            for (name, lo, hi), v in zip(uset.box, nominal)]
