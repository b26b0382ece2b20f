"""Gymnasium `Walker2d-v5` on MuJoCo MJX, as pure functions over pytrees.

Semantics follow Gymnasium 1.x `gymnasium/envs/mujoco/walker2d_v5.py` line by line:

* physics from Gymnasium's own `walker2d_v5.xml` (RK4, timestep 0.002), `frame_skip` 4,
  so dt = 0.008; the action is written to `ctrl` and MuJoCo clips it to the control
  range [-1, 1] (the XML's `ctrllimited`), exactly as on the CPU;
* forward reward = w_f * (x_after - x_before) / dt with x = qpos[0];
* control cost = w_c * sum(action^2) on the *unclipped* action;
* survive reward = healthy_reward only while healthy; healthy means
  z_min < qpos[1] < z_max and angle_min < qpos[2] < angle_max (strict);
* terminated = not healthy (when `terminate_when_unhealthy`);
* truncated = the time limit (`max_episode_steps`, 1000 as in `gymnasium.make`), kept
  apart from terminated (both may be true on the same step, as in Gymnasium);
* obs = qpos[1:] (or all of qpos) followed by clip(qvel, -10, 10);
* reset: qpos0 + U(-s, s), qvel U(-s, s), s = reset_noise_scale.

Physics precision: MuJoCo computes in float64 on the CPU; MJX here runs in float32, and on GPUs
with TF32 tensor cores (A100, H100, H200) JAX's default precision rounds the inputs of float32
matrix products to TF32 (10-bit mantissa). `physics_precision="highest"` (the default) scopes
`jax.default_matmul_precision("highest")` to the physics step, so its products are true float32
on every backend, while the networks keep whatever precision their own code asks for. See
`PHYSICS_PRECISIONS` for the measured error and cost of each setting.

Extension (not in Gymnasium): a non-finite physics state (NaN/inf in qpos/qvel/qacc) or
action ends the episode as terminated with `info["nonfinite"] = 1`; its observation and
reward are zeroed so that nothing non-finite reaches a learner. A `Perturbation` in the
state scales the model and adds noise, random pushes of the torso and wider reset noise.
What the tasks share is `jaxrl_cc.envs.gym_mujoco.GymMujocoEnv`.

Usage (a batch is just `jax.vmap`):

    env = Walker2d()
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(key, 4096))
    state = jax.jit(jax.vmap(env.step))(state, actions)          # actions [4096, 6]
"""

from __future__ import annotations

import jax

from jaxrl_cc.envs._mjx import mjx
from jaxrl_cc.envs.gym_mujoco import (DEFAULT_PHYSICS_PRECISION, PHYSICS_PRECISIONS, GymMujocoEnv,  # noqa: F401
                                      check_physics_precision, gymnasium_asset)

INFO_KEYS = (
    "reward_forward",
    "reward_ctrl",
    "reward_survive",
    "x_position",
    "x_velocity",
    "z_distance_from_origin",
    "nonfinite",
)


def gymnasium_xml_path() -> str:
    """Path of `walker2d_v5.xml` inside the installed gymnasium package."""
    return gymnasium_asset("walker2d_v5.xml")


class Walker2d(GymMujocoEnv):
    """Gymnasium Walker2d-v5 on MJX. Constructor options mirror `gymnasium.make("Walker2d-v5", ...)`.

    Extra options (not in Gymnasium): `max_episode_steps` (the TimeLimit of `gymnasium.make`,
    None for no limit), `solver_iterations` and `ls_iterations` (caps on MuJoCo's Newton
    solver and its line search; None keeps the XML's 100 and 50).

    Why the solver defaults are 8 and 8: MuJoCo's 100/50 are caps on a loop that stops at
    tolerance 1e-8. On the CPU in float64 it stops after a few iterations. Under `vmap` in
    float32 the loop runs until every environment of the batch converges, which float32
    rarely reaches, so each step pays close to the full caps (measured on an H200: 8.6k env
    steps/s at batch 1024 with 100/50, 138k at batch 4096 with 4/8). With 8/8 the one-step
    error against Gymnasium is identical to 100/50 on all 256 reference states of
    `benchmarks/data/gym_reference.npz` (max 1.1e-4 on obs); 4/8 leaves 2 of them above 1e-3
    (max 0.028). See `benchmarks/solver_conformance_cpu.json`.

    `physics_precision` ("highest" or "default"): the precision of the matrix products inside the
    physics step (see the module docstring and `PHYSICS_PRECISIONS`). "highest" keeps the GPU at
    the CPU's float32 error against Gymnasium; "default" lets a tensor-core GPU use TF32.

    Differentiating through `step`: forward mode (`jax.jvp`) works with any settings; reverse
    mode (`jax.grad`) cannot go through the solver's `while_loop`, so it needs
    `solver_iterations=1` (which changes the physics). See `notebooks/04_grad_through_mjx.ipynb`.
    """

    xml_name = "walker2d_v5.xml"
    gymnasium_id = "Walker2d-v5"
    info_keys = INFO_KEYS
    obs_keys = INFO_KEYS
    velocity_clip = 10.0

    task_options = {"forward_reward_weight": 1.0, "ctrl_cost_weight": 1e-3, "healthy_reward": 1.0,
                    "terminate_when_unhealthy": True, "healthy_z_range": (0.8, 2.0), "healthy_angle_range": (-1.0, 1.0)}

    def is_healthy(self, qpos: jax.Array) -> jax.Array:
        """Strict inequalities on z = qpos[1] and angle = qpos[2], as Gymnasium's `is_healthy`."""
        z, angle = qpos[1], qpos[2]
        (zlo, zhi), (alo, ahi) = self.healthy_z_range, self.healthy_angle_range
        return (zlo < z) & (z < zhi) & (alo < angle) & (angle < ahi)

    def _healthy(self, data: mjx.Data) -> jax.Array:
        return self.is_healthy(data.qpos)
