"""Gymnasium `Ant-v5` on MuJoCo MJX (`gymnasium/envs/mujoco/ant_v5.py`, line by line).

* physics from Gymnasium's `ant.xml` (RK4, timestep 0.01), `frame_skip` 5 (dt = 0.05); the action
  goes to `ctrl`, clipped by MuJoCo to the control range; after the physics steps the external
  contact forces `cfrc_ext` are computed (Gymnasium's `mj_rnePostConstraint`: MuJoCo Warp's own on
  "warp", `mjx.rne_postconstraint` on "jax");
* physics on MuJoCo Warp by default (`impl="warp"`): MJX's JAX implementation orients the friction
  pyramid of a capsule's contact with the floor otherwise than MuJoCo when the capsule stands steeply
  (docs/environment.md, "Ant"), which moves the step by up to the contact forces' clip width; Warp
  follows MuJoCo. `impl="jax"` stays available (differentiable, no warp-lang);
* the main body is body 1 (the torso): forward reward = w_f * (x_after - x_before) / dt of its
  `xpos`, as MuJoCo's lagging kinematics give it on both sides;
* costs: control w_c * sum(action^2) (0.5, unclipped action) and contact w_k * sum(clip(cfrc_ext,
  -1, 1)^2) over every body (5e-4); survive reward = healthy_reward while healthy;
* healthy: the state vector finite and z = qpos[2] in [0.2, 1.0] (inclusive, as Gymnasium's);
  terminated = not healthy (with `terminate_when_unhealthy`); truncated = the 1000-step limit;
* obs = qpos[2:] (or all of qpos), qvel, then clip(cfrc_ext[1:], -1, 1) flattened
  (`include_cfrc_ext_in_observation`): 105 numbers;
* reset: qpos0 + U(+-s), qvel s * N(0, 1), s = reset_noise_scale (0.1); the fresh state's
  kinematics are computed (`mjx.forward`, Gymnasium's `set_state`), its contact forces are zero.

The shared parts are `jaxrl_cc.envs.gym_mujoco.GymMujocoEnv`'s.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from jaxrl_cc.envs._mjx import mjx
from jaxrl_cc.envs.gym_mujoco import GymMujocoEnv

INFO_KEYS = ("reward_forward", "reward_ctrl", "reward_contact", "reward_survive", "x_position", "y_position",
             "distance_from_origin", "x_velocity", "y_velocity", "nonfinite")


class Ant(GymMujocoEnv):
    """Gymnasium Ant-v5 on MJX; options mirror `gymnasium.make("Ant-v5", ...)` (the main body is body 1),
    plus `max_episode_steps`, the solver caps and `physics_precision` (as `Walker2d`'s)."""

    xml_name = "ant.xml"
    gymnasium_id = "Ant-v5"
    info_keys = INFO_KEYS
    excluded_coordinates = 2
    velocity_reset_noise = "normal"
    kinematics_at_reset = True
    computes_contact_forces = True

    task_options = {"forward_reward_weight": 1.0, "ctrl_cost_weight": 0.5, "contact_cost_weight": 5e-4,
                    "healthy_reward": 1.0, "terminate_when_unhealthy": True, "healthy_z_range": (0.2, 1.0),
                    "contact_force_range": (-1.0, 1.0), "include_cfrc_ext_in_observation": True}
    shared_defaults = {"reset_noise_scale": 0.1, "frame_skip": 5, "impl": "warp"}  # see the module docstring
    main_body_id = 1  # the torso, whose xy velocity is the forward reward

    def contact_forces(self, data: mjx.Data) -> jax.Array:
        """clip(cfrc_ext, contact_force_range) `[nbody, 6]`."""
        lo, hi = self.contact_force_range
        return jnp.clip(data.cfrc_ext, lo, hi)

    def _obs(self, data: mjx.Data) -> jax.Array:
        if not self.include_cfrc_ext_in_observation:
            return super()._obs(data)
        return jnp.concatenate([super()._obs(data), self.contact_forces(data)[1:].ravel()])

    def _terms(self, data0: mjx.Data, data: mjx.Data, action: jax.Array, finite: jax.Array
               ) -> tuple[jax.Array, jax.Array, dict[str, Any]]:
        """The main body's xy velocity of its `xpos`; healthy: finite and z in healthy_z_range (inclusive)."""
        xy_velocity = (data.xpos[self.main_body_id, :2] - data0.xpos[self.main_body_id, :2]) / self.dt
        lo, hi = self.healthy_z_range
        healthy = finite & (lo <= data.qpos[2]) & (data.qpos[2] <= hi)
        contact_cost = self.contact_cost_weight * jnp.sum(jnp.square(self.contact_forces(data)))
        reward, info = self._reward_terms(xy_velocity[0], action, healthy, contact_cost)
        return reward, healthy, {**info, **self._position_info(data), "x_velocity": xy_velocity[0],
                                 "y_velocity": xy_velocity[1]}
