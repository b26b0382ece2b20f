"""PointMass: a cheap pure-JAX task with Walker2d's interface, for learning tests on CPU.

A point in the plane starts uniformly in [-1, 1]^2; the action a in [-1, 1]^2 moves it
by `0.1 * a`; the reward is minus the distance to the origin after the move. Leaving
the box [-2, 2]^2 terminates the episode; the time limit (50 steps) truncates it.
A random policy scores about -45 per episode; walking straight to the origin and
staying there scores about -3.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxrl_cc.envs.base import EnvState
from jaxrl_cc.envs.perturb import Perturbation


INFO_KEYS = ("nonfinite",)


class PointMass:
    """The `Env` contract on a point in the plane (see the module docstring); `data` is its position [2]."""

    observation_size = 2
    action_size = 2

    def __init__(self, max_episode_steps: int | None = 50, speed: float = 0.1):
        if max_episode_steps is not None and (isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, int)
                                              or max_episode_steps < 1):
            raise ValueError(f"PointMass(max_episode_steps={max_episode_steps!r}) must be an int >= 1 or None")
        self.max_episode_steps = max_episode_steps
        self.speed = float(speed)

    def _state(self, pos, reward, terminated, truncated, step_count, pert, rng):
        info = {k: jnp.float32(0.0) for k in INFO_KEYS}
        return EnvState(pos, pos, reward, terminated, truncated, step_count, info, pert, rng)

    def reset(self, key: jax.Array, perturbation: Perturbation | None = None) -> EnvState:
        k_pos, rng = jax.random.split(key)
        pos = jax.random.uniform(k_pos, (2,), minval=-1.0, maxval=1.0)
        return self.reset_to(pos, jnp.zeros(0), perturbation, rng=rng)

    def reset_to(self, qpos: jax.Array, qvel: jax.Array, perturbation: Perturbation | None = None,
                 rng: jax.Array | None = None, obs_key: jax.Array | None = None) -> EnvState:
        """Start at position `qpos` [2]; a point has no velocity state (`qvel` must be empty)."""
        if jnp.shape(qpos) != (2,) or jnp.size(qvel) != 0:
            raise ValueError(f"PointMass.reset_to needs qpos of shape (2,) and an empty qvel, "
                             f"got {jnp.shape(qpos)} and {jnp.shape(qvel)}")
        rng = jax.random.PRNGKey(0) if rng is None else rng
        zero = jnp.float32(0.0)
        return self._state(jnp.asarray(qpos, jnp.float32), zero, zero, zero, jnp.int32(0), perturbation, rng)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        if jnp.shape(action) != (2,):
            raise ValueError(f"PointMass.step: action must have shape (2,), got {jnp.shape(action)}")
        pos = state.data + self.speed * jnp.clip(action, -1.0, 1.0)
        reward = -jnp.linalg.norm(pos)
        terminated = (jnp.max(jnp.abs(pos)) > 2.0).astype(jnp.float32)
        step_count = state.step_count + 1
        limit = self.max_episode_steps
        truncated = jnp.float32(0.0) if limit is None else (step_count >= limit).astype(jnp.float32)
        return self._state(pos, reward, terminated, truncated, step_count, state.perturbation, state.rng)
