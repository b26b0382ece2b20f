"""Gymnasium `Hopper-v5` on MuJoCo MJX (`gymnasium/envs/mujoco/hopper_v5.py`, line by line).

* physics from Gymnasium's `hopper.xml`, `frame_skip` 4 (dt = 0.008); the action goes to `ctrl`,
  clipped by MuJoCo to the control range;
* forward reward = w_f * (x_after - x_before) / dt, x = qpos[0]; control cost = w_c * sum(action^2)
  on the unclipped action; survive reward = healthy_reward while healthy;
* healthy: every entry of the state vector after the first two (qpos[2:], qvel) strictly inside
  `healthy_state_range` (-100, 100), z = qpos[1] strictly inside `healthy_z_range` (0.7, inf) and
  the angle qpos[2] strictly inside `healthy_angle_range` (-0.2, 0.2);
* terminated = not healthy (with `terminate_when_unhealthy`); truncated = the 1000-step limit;
* obs = qpos[1:] (or all of qpos), then clip(qvel, -10, 10): 11 numbers;
* reset: qpos0 + U(+-s), qvel U(+-s), s = reset_noise_scale (5e-3).

The shared parts (perturbations, the non-finite guard, physics precision, solver caps) are
`jaxrl_cc.envs.gym_mujoco.GymMujocoEnv`'s.
"""

from __future__ import annotations

import math
import jax
import jax.numpy as jnp

from jaxrl_cc.envs._mjx import mjx
from jaxrl_cc.envs.gym_mujoco import GymMujocoEnv

INFO_KEYS = ("reward_forward", "reward_ctrl", "reward_survive", "x_position", "x_velocity",
             "z_distance_from_origin", "nonfinite")


class Hopper(GymMujocoEnv):
    """Gymnasium Hopper-v5 on MJX; options mirror `gymnasium.make("Hopper-v5", ...)`, plus `max_episode_steps`,
    the solver caps and `physics_precision` (as `Walker2d`'s)."""

    xml_name = "hopper.xml"
    gymnasium_id = "Hopper-v5"
    info_keys = INFO_KEYS
    velocity_clip = 10.0

    task_options = {"forward_reward_weight": 1.0, "ctrl_cost_weight": 1e-3, "healthy_reward": 1.0,
                    "terminate_when_unhealthy": True, "healthy_state_range": (-100.0, 100.0),
                    "healthy_z_range": (0.7, math.inf), "healthy_angle_range": (-0.2, 0.2)}

    def is_healthy(self, qpos: jax.Array, qvel: jax.Array) -> jax.Array:
        """Gymnasium's `is_healthy`: the state after its first two entries, z and the angle, strictly in range."""
        (slo, shi), (zlo, zhi), (alo, ahi) = self.healthy_state_range, self.healthy_z_range, self.healthy_angle_range
        state = jnp.concatenate([qpos[2:], qvel])
        z, angle = qpos[1], qpos[2]
        return jnp.all((slo < state) & (state < shi)) & (zlo < z) & (z < zhi) & (alo < angle) & (angle < ahi)

    def _healthy(self, data: mjx.Data) -> jax.Array:
        return self.is_healthy(data.qpos, data.qvel)
