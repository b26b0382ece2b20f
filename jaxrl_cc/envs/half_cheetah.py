"""Gymnasium `HalfCheetah-v5` on MuJoCo MJX (`gymnasium/envs/mujoco/half_cheetah_v5.py`, line by line).

* physics from Gymnasium's `half_cheetah.xml`, `frame_skip` 5 (dt = 0.05); the action goes to `ctrl`,
  clipped by MuJoCo to the control range;
* reward = w_f * (x_after - x_before) / dt - w_c * sum(action^2) (w_c = 0.1, on the unclipped
  action); there is no survive reward;
* never terminated (the cheetah cannot fall out of its task): only the non-finite guard ends an
  episode early; truncated = the 1000-step limit;
* obs = qpos[1:] (or all of qpos), then qvel, unclipped: 17 numbers;
* reset: qpos0 + U(+-s), qvel s * N(0, 1), s = reset_noise_scale (0.1).

Everything else is `jaxrl_cc.envs.gym_mujoco.GymMujocoEnv`'s: the observation, the reset and the
planar reward (a task without a health test, so no survive reward and no termination).
"""

from __future__ import annotations

from jaxrl_cc.envs.gym_mujoco import GymMujocoEnv

INFO_KEYS = ("reward_forward", "reward_ctrl", "x_position", "x_velocity", "nonfinite")


class HalfCheetah(GymMujocoEnv):
    """Gymnasium HalfCheetah-v5 on MJX; options mirror `gymnasium.make("HalfCheetah-v5", ...)`, plus
    `max_episode_steps`, the solver caps and `physics_precision` (as `Walker2d`'s)."""

    xml_name = "half_cheetah.xml"
    gymnasium_id = "HalfCheetah-v5"
    info_keys = INFO_KEYS
    velocity_reset_noise = "normal"

    task_options = {"forward_reward_weight": 1.0, "ctrl_cost_weight": 0.1}
    shared_defaults = {"reset_noise_scale": 0.1, "frame_skip": 5}
