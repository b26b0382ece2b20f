"""Perturbation pytrees: per-environment physics and noise, as vmappable leaves.

A `Perturbation` rides in the environment state, so a batch of environments can
each run different physics in one compiled program:

    pert = Perturbation(mass_scale=jnp.linspace(0.5, 1.5, B))          # [B]
    states = jax.vmap(env.reset)(keys, pert)                             # one mass per env

The scale and noise leaves are scalars per environment (`[]`, or `[B]` for a batch). Two optional
leaves set absolute values, as robust-RL benchmarks define their uncertainty sets (RRLS sets the
floor's friction and the torso's mass in kg): `body_mass [nbody]` (kg) and `geom_friction [ngeom]`
(sliding friction), each `None` (the model's own) unless given; the scales then multiply them.
The neutral perturbation (scales 1, noise 0, pushes of size 0, initial noise x1, no absolute
values) leaves the dynamics bit-identical up to the multiplications by 1 and the additions of
zero forces. `batch(pert, n)` broadcasts one perturbation to n environments.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jaxrl_cc.envs._mjx import mjx


@struct.dataclass
class Perturbation:
    """Per-environment perturbation (every field is a pytree leaf).

    mass_scale:     multiplies every body's mass and inertia (a uniformly denser robot).
    friction_scale: multiplies every geom's sliding, torsional and rolling friction.
    actuator_scale: multiplies every actuator's gear (actuator strength).
    obs_noise:      std of additive Gaussian noise on the observation the agent sees.
    action_noise:   std of additive Gaussian noise on the control the actuators receive
                    (the control cost stays on the agent's own action).
    push_impulse:   size (N s) of random horizontal shoves of the torso: on each env step, with
                    probability `push_rate * dt`, a force of push_impulse / dt along +x or -x
                    (random sign) acts on the torso's centre of mass for that step
                    (`xfrc_applied`, so the impulse is push_impulse; the whole robot weighs 23.7 kg).
    push_rate:      expected pushes per second of simulated time (only matters if push_impulse > 0).
    init_noise:     multiplies the environment's `reset_noise_scale` (wider initial states).
    body_mass:      None, or `[nbody]` absolute masses (kg) that replace the model's `body_mass` before
                    `mass_scale` multiplies them; the inertias stay the model's (times `mass_scale`),
                    as RRLS sets a body's mass.
    geom_friction:  None, or `[ngeom]` absolute sliding frictions that replace the first column of the
                    model's `geom_friction` before `friction_scale` multiplies it (torsional and rolling
                    friction stay the model's). MuJoCo gives a contact the larger friction of its two geoms.
    """

    mass_scale: jax.Array | float = 1.0
    friction_scale: jax.Array | float = 1.0
    actuator_scale: jax.Array | float = 1.0
    obs_noise: jax.Array | float = 0.0
    action_noise: jax.Array | float = 0.0
    push_impulse: jax.Array | float = 0.0
    push_rate: jax.Array | float = 1.0
    init_noise: jax.Array | float = 1.0
    body_mass: jax.Array | None = None
    geom_friction: jax.Array | None = None

    def validate(self) -> "Perturbation":
        """Raise ValueError on concrete out-of-range values (scales must be > 0, noise, pushes, absolute
        masses and frictions >= 0); traced leaves are not checked. numpy, not jnp: inside a trace, a concrete
        leaf (a constant the program closes over) is checked as it is, not staged into the program."""
        for name in ("mass_scale", "friction_scale", "actuator_scale"):
            value = getattr(self, name)
            if not isinstance(value, jax.core.Tracer) and not bool(np.all(np.asarray(value) > 0)):
                raise ValueError(f"Perturbation.{name} must be > 0, got {value!r}")
        for name in ("obs_noise", "action_noise", "push_impulse", "push_rate", "init_noise", *ABSOLUTE):
            value = getattr(self, name)
            if value is None or isinstance(value, jax.core.Tracer):
                continue
            if not bool(np.all(np.asarray(value) >= 0)):
                raise ValueError(f"Perturbation.{name} must be >= 0, got {value!r}")
        return self


FIELDS = tuple(f.name for f in dataclasses.fields(Perturbation))
ABSOLUTE = ("body_mass", "geom_friction")
"""The fields of absolute values: one entry per body or geom (`[nbody]`, `[ngeom]`), None for the model's."""


def batch(pert: Perturbation, n: int) -> Perturbation:
    """`pert` for n environments, float32: a scalar leaf `[]` (or `[n]`) becomes `[n]`, an absolute
    field's `[k]` (or `[n, k]`) becomes `[n, k]`."""
    def one(name: str, x: jax.Array) -> jax.Array:
        x = jnp.asarray(x, jnp.float32)
        base = 1 if name in ABSOLUTE else 0  # the rank of one environment's leaf
        return jnp.broadcast_to(x, (n,) + x.shape[x.ndim - base:])

    return pert.replace(**{f: one(f, v) for f in FIELDS if (v := getattr(pert, f)) is not None})


def neutral() -> Perturbation:
    """The perturbation that changes nothing, with float32 leaves (so it batches with others)."""
    one, zero = jnp.float32(1.0), jnp.float32(0.0)
    return Perturbation(one, one, one, zero, zero, push_impulse=zero, push_rate=one, init_noise=one)


def apply_to_model(model: mjx.Model, pert: Perturbation) -> mjx.Model:
    """The MJX model with masses, inertias, frictions and gears of `pert`: its absolute masses and sliding
    frictions (where given) in place of the model's, then the scales."""
    mass = jnp.asarray(pert.mass_scale, jnp.float32)
    fric = jnp.asarray(pert.friction_scale, jnp.float32)
    gear = jnp.asarray(pert.actuator_scale, jnp.float32)
    body_mass, geom_friction = model.body_mass, model.geom_friction
    if pert.body_mass is not None:
        body_mass = jnp.asarray(pert.body_mass, body_mass.dtype)
    if pert.geom_friction is not None:
        geom_friction = geom_friction.at[:, 0].set(jnp.asarray(pert.geom_friction, geom_friction.dtype))
    return model.replace(
        body_mass=body_mass * mass,
        body_inertia=model.body_inertia * jnp.expand_dims(mass, -1),
        geom_friction=geom_friction * jnp.expand_dims(fric, -1),
        actuator_gear=model.actuator_gear * jnp.expand_dims(gear, -1),
    )

