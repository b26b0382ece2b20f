"""Perturbation pytrees: per-environment physics and noise, as vmappable leaves.

A `Perturbation` rides in the environment state, so a batch of environments can
each run different physics in one compiled program:

    pert = Perturbation(mass_scale=jnp.linspace(0.5, 1.5, B))          # [B]
    states = jax.vmap(env.reset)(keys, pert)                             # one mass per env

All leaves are scalars or arrays broadcastable against the model field they
scale (`body_mass [nbody]`, `geom_friction [ngeom, 3]`, `actuator_gear [nu, 6]`).
The neutral perturbation (scales 1, noise 0, pushes of size 0, initial noise x1) leaves the
dynamics bit-identical up to the multiplications by 1 and the additions of zero forces.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct
from jaxrl_cc._mjx import mjx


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
    """

    mass_scale: jax.Array | float = 1.0
    friction_scale: jax.Array | float = 1.0
    actuator_scale: jax.Array | float = 1.0
    obs_noise: jax.Array | float = 0.0
    action_noise: jax.Array | float = 0.0
    push_impulse: jax.Array | float = 0.0
    push_rate: jax.Array | float = 1.0
    init_noise: jax.Array | float = 1.0

    def validate(self) -> "Perturbation":
        """Raise ValueError on concrete out-of-range values (scales must be > 0, noise, pushes >= 0)."""
        for name in ("mass_scale", "friction_scale", "actuator_scale"):
            value = getattr(self, name)
            if not isinstance(value, jax.core.Tracer) and not bool(jnp.all(jnp.asarray(value) > 0)):
                raise ValueError(f"Perturbation.{name} must be > 0, got {value!r}")
        for name in ("obs_noise", "action_noise", "push_impulse", "push_rate", "init_noise"):
            value = getattr(self, name)
            if not isinstance(value, jax.core.Tracer) and not bool(jnp.all(jnp.asarray(value) >= 0)):
                raise ValueError(f"Perturbation.{name} must be >= 0, got {value!r}")
        return self


def neutral() -> Perturbation:
    """The perturbation that changes nothing, with float32 leaves (so it batches with others)."""
    one, zero = jnp.float32(1.0), jnp.float32(0.0)
    return Perturbation(one, one, one, zero, zero, push_impulse=zero, push_rate=one, init_noise=one)


def apply_to_model(model: mjx.Model, pert: Perturbation) -> mjx.Model:
    """The MJX model with masses, inertias, frictions and gears scaled by `pert`."""
    mass = jnp.asarray(pert.mass_scale, jnp.float32)
    fric = jnp.asarray(pert.friction_scale, jnp.float32)
    gear = jnp.asarray(pert.actuator_scale, jnp.float32)
    return model.replace(
        body_mass=model.body_mass * mass,
        body_inertia=model.body_inertia * jnp.expand_dims(mass, -1),
        geom_friction=model.geom_friction * jnp.expand_dims(fric, -1),
        actuator_gear=model.actuator_gear * jnp.expand_dims(gear, -1),
    )
