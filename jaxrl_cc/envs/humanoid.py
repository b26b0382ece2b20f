"""Gymnasium `Humanoid-v5` on MuJoCo MJX (`gymnasium/envs/mujoco/humanoid_v5.py`, line by line), with one
departure: the constraint solver.

* physics from Gymnasium's `humanoid.xml` (timestep 0.003), `frame_skip` 5 (dt = 0.015). The XML asks
  for MuJoCo's PGS solver, which neither of MJX's implementations has; here the solver is Newton
  (`solver`, "newton" or "cg"), capped like the other tasks' (`solver_iterations`, `ls_iterations`).
  How far that moves the physics is measured against Gymnasium with its own PGS (docs/environment.md,
  tests/test_conformance.py);
* physics on MuJoCo Warp by default (`impl="warp"`): against Gymnasium its one-step error is a third of
  the JAX implementation's (the contact forces above all); `impl="jax"` stays available (differentiable);
* after the physics steps the contact forces `cfrc_ext` are computed (MuJoCo Warp's own
  `rne_postconstraint` on "warp", `mjx.rne_postconstraint` on "jax");
* forward reward = w_f * dx / dt of the mass center (sum_b m_b xipos_b / sum_b m_b), w_f = 1.25;
  survive reward = healthy_reward (5) while healthy; control cost = 0.1 * sum(ctrl^2) of the ctrl
  written (the action, plus the perturbation's action noise); contact cost = clip(5e-7 *
  sum(cfrc_ext^2), -inf, 10);
* healthy: 1 < z = qpos[2] < 2 (strict); terminated = not healthy (with `terminate_when_unhealthy`);
* obs = qpos[2:] (or all), qvel, cinert[1:], cvel[1:], qfrc_actuator[6:], cfrc_ext[1:], each part
  optional as in Gymnasium: 348 numbers;
* reset: qpos0 + U(+-s), qvel U(+-s), s = reset_noise_scale (1e-2); the fresh state's kinematics
  are computed (`mjx.forward`, as `set_state` does).

Gymnasium's `info` also has the tendons' lengths and velocities (arrays); `info` here holds scalars
only, so those are left out (read them from `state.data.ten_length` and `ten_velocity`).
"""

from __future__ import annotations

import math
from typing import Any

import jax
import jax.numpy as jnp
import mujoco

from jaxrl_cc.envs._mjx import mjx
from jaxrl_cc.envs.gym_mujoco import GymMujocoEnv

INFO_KEYS = ("reward_survive", "reward_forward", "reward_ctrl", "reward_contact", "x_position", "y_position",
             "distance_from_origin", "x_velocity", "y_velocity", "nonfinite")
SOLVERS = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}
_OBS_PARTS = ("cinert", "cvel", "qfrc_actuator", "cfrc_ext")


class Humanoid(GymMujocoEnv):
    """Gymnasium Humanoid-v5 on MJX with the Newton solver in place of PGS (see the module docstring);
    options mirror `gymnasium.make("Humanoid-v5", ...)`, plus `solver`, `max_episode_steps`, the
    solver caps and `physics_precision`."""

    xml_name = "humanoid.xml"
    gymnasium_id = "Humanoid-v5"
    info_keys = INFO_KEYS
    excluded_coordinates = 2
    kinematics_at_reset = True
    computes_contact_forces = True

    task_options = {"forward_reward_weight": 1.25, "ctrl_cost_weight": 0.1, "contact_cost_weight": 5e-7,
                    "contact_cost_range": (-math.inf, 10.0), "healthy_reward": 5.0, "terminate_when_unhealthy": True,
                    "healthy_z_range": (1.0, 2.0), "include_cinert_in_observation": True,
                    "include_cvel_in_observation": True, "include_qfrc_actuator_in_observation": True,
                    "include_cfrc_ext_in_observation": True, "solver": "newton"}
    shared_defaults = {"reset_noise_scale": 1e-2, "frame_skip": 5, "impl": "warp"}  # see the module docstring

    def __init__(self, **options: Any):
        super().__init__(**options)
        self.body_mass = jnp.asarray(self.mj_model.body_mass, jnp.float32)

    def _configure(self) -> None:
        """The observation's parts (the include_* flags) and the solver, which `_load` sets."""
        self.obs_parts = tuple(part for part in _OBS_PARTS if getattr(self, f"include_{part}_in_observation"))
        if self.solver not in SOLVERS:
            raise ValueError(f"Humanoid(solver={self.solver!r}) is not allowed; allowed: {', '.join(SOLVERS)} "
                             "(MJX has no PGS, on either implementation)")

    def _load(self, mj_model: mujoco.MjModel) -> None:
        mj_model.opt.solver = SOLVERS[self.solver]

    def _obs(self, data: mjx.Data) -> jax.Array:
        parts = {"cinert": data.cinert[1:].ravel(), "cvel": data.cvel[1:].ravel(),
                 "qfrc_actuator": data.qfrc_actuator[6:], "cfrc_ext": data.cfrc_ext[1:].ravel()}
        return jnp.concatenate([super()._obs(data), *(parts[p] for p in self.obs_parts)])

    def mass_center(self, data: mjx.Data) -> jax.Array:
        """(x, y) of sum_b m_b xipos_b / sum_b m_b (Gymnasium's `mass_center`)."""
        return (self.body_mass @ data.xipos / jnp.sum(self.body_mass))[:2]

    def _terms(self, data0: mjx.Data, data: mjx.Data, action: jax.Array, finite: jax.Array
               ) -> tuple[jax.Array, jax.Array, dict[str, Any]]:
        """The mass center's xy velocity; healthy: z strictly in healthy_z_range; the control cost of the ctrl
        written (Gymnasium's `data.ctrl`), the contact cost clipped to contact_cost_range."""
        xy_velocity = (self.mass_center(data) - self.mass_center(data0)) / self.dt
        lo, hi = self.healthy_z_range
        healthy = finite & (lo < data.qpos[2]) & (data.qpos[2] < hi)
        contact_cost = jnp.clip(self.contact_cost_weight * jnp.sum(jnp.square(data.cfrc_ext)), *self.contact_cost_range)
        reward, info = self._reward_terms(xy_velocity[0], data.ctrl, healthy, contact_cost)
        return reward, healthy, {**info, **self._position_info(data), "x_velocity": xy_velocity[0],
                                 "y_velocity": xy_velocity[1]}
