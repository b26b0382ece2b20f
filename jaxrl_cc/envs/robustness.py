"""The perturbation suite: named perturbations, each with a severity scale (0 = nominal, larger = harder).

    spec = SUITE["push"]                       # PerturbationSpec
    spec.severities                            # (0.0, 2.5, 5.0, 10.0, 20.0): the study's default grid
    spec(5.0)                                  # Perturbation: 5 N s shoves of the torso, ~1 per second
    perts, cells = grid()                      # Perturbation with leaves [P]; cells[p] = (name, severity)
    result = evaluate.evaluate_grid(env, policy, params, key, perts, E, T)   # leaves [S, P, E], one program
    curves = by_perturbation(result.returns.mean(-1), cells, axis=1)         # {name: (severities [K], [S, K])}

Every named perturbation sets one `Perturbation` field to `base + sign * severity`:

| name         | field          | value at severity s   | unit of s                                 |
|--------------|----------------|-----------------------|-------------------------------------------|
| mass         | mass_scale     | 1 + s                 | fraction of extra mass (and inertia)      |
| friction     | friction_scale | 1 - s                 | fraction of friction removed              |
| actuator     | actuator_scale | 1 - s                 | fraction of actuator strength (gear) lost |
| obs_noise    | obs_noise      | s                     | std of Gaussian noise on every observation|
| action_noise | action_noise   | s                     | std of Gaussian noise on every control    |
| push         | push_impulse   | s                     | N s per shove (push_rate stays 1 per s)   |
| init_noise   | init_noise     | 1 + s                 | extra multiples of reset_noise_scale      |

A severity is checked before anything is built: it must be a finite number that keeps the field
in range (scales > 0, noises and impulses >= 0); the error names the perturbation, the field and
the allowed severities. Severity 0 builds exactly `perturb.neutral()`, so it equals nominal.
`PERTURBATIONS` (with "none" first) is the table `jaxrl_cc.evaluation.render` uses for videos.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl_cc.envs.perturb import Perturbation, neutral

_SCALES = ("mass_scale", "friction_scale", "actuator_scale", "init_noise")  # must stay > 0


@dataclass(frozen=True)
class PerturbationSpec:
    """One named perturbation: severity s sets `Perturbation.<field>` to `base + sign * s`."""

    name: str
    field: str | None  # None: the nominal "none" entry (every severity is neutral)
    base: float
    sign: float
    unit: str
    severities: tuple[float, ...]  # the default grid of the study, 0 first

    @property
    def allowed(self) -> str:
        """The allowed severities, in words (from the field's range)."""
        if self.field is None:
            return "any"
        if self.field in _SCALES:  # base + sign * s > 0
            bound = -self.base / self.sign
            return f"> {bound:g}" if self.sign > 0 else f"< {bound:g}"
        return f">= {-self.base / self.sign:g}" if self.sign > 0 else f"<= {self.base / -self.sign:g}"

    def value(self, severity: float) -> float:
        return self.base + self.sign * severity

    def check(self, severity) -> float:
        """`severity` as a float; ValueError naming this perturbation when it is out of range."""
        if isinstance(severity, bool) or not isinstance(severity, (int, float, np.integer, np.floating)):
            raise ValueError(f"perturbation {self.name!r}: severity must be a number, got {severity!r}")
        s = float(severity)
        if not math.isfinite(s):
            raise ValueError(f"perturbation {self.name!r}: severity must be finite, got {s!r}")
        if self.field is None:
            return s
        v = self.value(s)
        positive = self.field in _SCALES
        if (v <= 0) if positive else (v < 0):
            formula = f"{self.base:g} {'+' if self.sign > 0 else '-'} severity" if self.base else "severity"
            raise ValueError(
                f"perturbation {self.name!r} at severity {s:g} is invalid: {self.field} must be "
                f"{'> 0' if positive else '>= 0'}, got {v:g} ({self.field} = {formula}; "
                f"allowed severities: {self.allowed})")
        return s

    def __call__(self, severity: float) -> Perturbation:
        """The `Perturbation` (float32 leaves, every other field neutral) at `severity`."""
        s = self.check(severity)
        pert = neutral()
        if self.field is None or s == 0.0:
            return pert  # exactly neutral: no 1 - 0 * ... rounding
        return pert.replace(**{self.field: jnp.float32(self.value(s))})


NOMINAL = PerturbationSpec("none", None, 0.0, 0.0, "-", (0.0,))

SUITE: dict[str, PerturbationSpec] = {
    s.name: s
    for s in (
        PerturbationSpec("mass", "mass_scale", 1.0, 1.0, "extra mass fraction", (0.0, 0.25, 0.5, 0.75, 1.0)),
        PerturbationSpec("friction", "friction_scale", 1.0, -1.0, "friction fraction removed", (0.0, 0.25, 0.5, 0.75, 0.9)),
        PerturbationSpec("actuator", "actuator_scale", 1.0, -1.0, "strength fraction lost", (0.0, 0.2, 0.4, 0.6, 0.8)),
        PerturbationSpec("obs_noise", "obs_noise", 0.0, 1.0, "std", (0.0, 0.05, 0.1, 0.2, 0.4)),
        PerturbationSpec("action_noise", "action_noise", 0.0, 1.0, "std", (0.0, 0.1, 0.2, 0.4, 0.8)),
        PerturbationSpec("push", "push_impulse", 0.0, 1.0, "N s per push, 1 push/s", (0.0, 2.5, 5.0, 10.0, 20.0)),
        PerturbationSpec("init_noise", "init_noise", 1.0, 1.0, "extra x reset noise", (0.0, 4.0, 9.0, 19.0, 39.0)),
    )
}

PERTURBATIONS: dict[str, PerturbationSpec] = {"none": NOMINAL, **SUITE}


def spec(name: str) -> PerturbationSpec:
    if name not in PERTURBATIONS:
        raise ValueError(f"unknown perturbation {name!r}; allowed: {', '.join(PERTURBATIONS)}")
    return PERTURBATIONS[name]


def make(name: str, severity: float) -> Perturbation:
    """The named perturbation at `severity` (checked); "none" is neutral."""
    return spec(name)(severity)


def stack(perts: Sequence[Perturbation]) -> Perturbation:
    """Perturbations -> one Perturbation with float32 leaves [P] (vmap over the first axis)."""
    if not perts:
        raise ValueError("stack needs at least one perturbation")
    return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x, jnp.float32) for x in xs]), *perts)


Cell = tuple[str, float]


def grid(names: Sequence[str] | None = None, severities: dict[str, Sequence[float]] | None = None,
         include_zero: bool = False) -> tuple[Perturbation, list[Cell]]:
    """The evaluation grid: the nominal cell ("none", 0) first, then every perturbation x severity.

    `names` (default: all of SUITE) and `severities` (per name; default: the spec's grid) pick the
    cells. Severity-0 cells are nominal and left out unless `include_zero` (curves then take
    the nominal cell at 0). Returns (Perturbation with leaves [P], cells [P]).
    """
    names = list(SUITE) if names is None else list(names)
    severities = dict(severities or {})
    unknown = sorted(set(severities) - set(names))
    if unknown:
        raise ValueError(f"severities given for {unknown}, which are not among the perturbations {names}")
    cells: list[Cell] = [("none", 0.0)]
    for name in names:
        sp = spec(name)
        if sp.field is None:
            continue
        for s in severities.get(name, sp.severities):
            s = sp.check(s)
            if s != 0.0 or include_zero:
                cells.append((name, s))
    return stack([make(n, s) for n, s in cells]), cells


def by_perturbation(values, cells: Sequence[Cell], axis: int = 0) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Split `values` whose axis `axis` runs over `cells` into one severity curve per perturbation.

    Returns {name: (severities [K] ascending, values with that axis replaced by the K severities)};
    severity 0 is the nominal cell when the grid left it out. E.g. returns [S, P, E] with
    axis=1 gives curves [S, K, E].
    """
    values = np.asarray(values)
    if values.shape[axis] != len(cells):
        raise ValueError(f"values of shape {values.shape} have no axis {axis} of {len(cells)} cells")
    nominal = [i for i, (n, _) in enumerate(cells) if n == "none"]
    out = {}
    for name in dict.fromkeys(n for n, _ in cells if n != "none"):
        idx = {s: i for i, (n, s) in enumerate(cells) if n == name}
        if 0.0 not in idx and nominal:
            idx[0.0] = nominal[0]
        sev = np.array(sorted(idx))
        out[name] = (sev, np.take(values, [idx[s] for s in sev], axis=axis))
    return out
