"""Gymnasium `Ant-v5` on MuJoCo MJX (`gymnasium/envs/mujoco/ant_v5.py`, line by line).

* physics from Gymnasium's `ant.xml` (RK4, timestep 0.01), `frame_skip` 5 (dt = 0.05); the action
  goes to `ctrl`, clipped by MuJoCo to the control range; after the physics steps the external
  contact forces `cfrc_ext` are computed (`mjx.rne_postconstraint`, Gymnasium's `mj_rnePostConstraint`);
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

from jaxrl_cc._mjx import mjx
from jaxrl_cc.envs.gym_mujoco import DEFAULT_PHYSICS_PRECISION, GymMujocoEnv, check_flag, check_interval, check_number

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

    def __init__(
        self,
        forward_reward_weight: float = 1.0,
        ctrl_cost_weight: float = 0.5,
        contact_cost_weight: float = 5e-4,
        healthy_reward: float = 1.0,
        terminate_when_unhealthy: bool = True,
        healthy_z_range: tuple[float, float] = (0.2, 1.0),
        contact_force_range: tuple[float, float] = (-1.0, 1.0),
        reset_noise_scale: float = 0.1,
        exclude_current_positions_from_observation: bool = True,
        include_cfrc_ext_in_observation: bool = True,
        frame_skip: int = 5,
        max_episode_steps: int | None = 1000,
        solver_iterations: int | None = 8,
        ls_iterations: int | None = 8,
        xml_file: str | None = None,
        physics_precision: str = DEFAULT_PHYSICS_PRECISION,
        impl: str = "jax",
        naconmax: int | None = None,
        njmax: int | None = None,
    ):
        owner = "Ant"
        self.forward_reward_weight = check_number(owner, "forward_reward_weight", forward_reward_weight, -1e6, 1e6)
        self.ctrl_cost_weight = check_number(owner, "ctrl_cost_weight", ctrl_cost_weight, 0.0, 1e6)
        self.contact_cost_weight = check_number(owner, "contact_cost_weight", contact_cost_weight, 0.0, 1e6)
        self.healthy_reward = check_number(owner, "healthy_reward", healthy_reward, -1e6, 1e6)
        self.terminate_when_unhealthy = check_flag(owner, "terminate_when_unhealthy", terminate_when_unhealthy)
        self.include_cfrc_ext_in_observation = check_flag(owner, "include_cfrc_ext_in_observation",
                                                          include_cfrc_ext_in_observation)
        self.healthy_z_range = check_interval(owner, "healthy_z_range", healthy_z_range)
        self.contact_force_range = check_interval(owner, "contact_force_range", contact_force_range)
        self.main_body_id = 1
        self._setup(frame_skip=frame_skip, max_episode_steps=max_episode_steps, solver_iterations=solver_iterations,
                    ls_iterations=ls_iterations, xml_file=xml_file, physics_precision=physics_precision,
                    impl=impl, naconmax=naconmax, njmax=njmax,
                    reset_noise_scale=reset_noise_scale,
                    exclude_current_positions_from_observation=exclude_current_positions_from_observation)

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
