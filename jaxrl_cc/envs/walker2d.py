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

Usage (a batch is just `jax.vmap`):

    env = Walker2d()
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(key, 4096))
    state = jax.jit(jax.vmap(env.step))(state, actions)          # actions [4096, 6]
"""

from __future__ import annotations

import math
import os
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxrl_cc._mjx import mjx

from jaxrl_cc.envs.base import EnvState
from jaxrl_cc.perturb import Perturbation, apply_to_model

INFO_KEYS = (
    "reward_forward",
    "reward_ctrl",
    "reward_survive",
    "x_position",
    "x_velocity",
    "z_distance_from_origin",
    "nonfinite",
)


# Measured on the 256 Gymnasium (float64) reference states of benchmarks/data/gym_reference.npz, one
# env step each (benchmarks/physics_precision_*.json has the GPU figures and their costs):
#   "highest": every matrix product of the physics in true float32: max obs error 7.0e-5 on an H200
#              (8.9e-5 for float32 on a CPU), max reward error 4.6e-6;
#   "default": the backend's default, TF32 on tensor-core GPUs: max obs error 0.104 on an H200;
#              identical to "highest" on a CPU, which has no TF32.
PHYSICS_PRECISIONS = ("highest", "default")
DEFAULT_PHYSICS_PRECISION = "highest"


def check_physics_precision(value: Any, owner: str = "Walker2d") -> str:
    """`value` if it is one of `PHYSICS_PRECISIONS`, else a ValueError naming it and the allowed values."""
    if not isinstance(value, str) or value not in PHYSICS_PRECISIONS:
        raise ValueError(f"{owner}(physics_precision={value!r}) is not allowed; allowed: {', '.join(PHYSICS_PRECISIONS)}")
    return value


def gymnasium_xml_path() -> str:
    """Path of `walker2d_v5.xml` inside the installed gymnasium package."""
    import gymnasium

    path = os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", "walker2d_v5.xml")
    if not os.path.exists(path):
        raise FileNotFoundError(
            f"walker2d_v5.xml not found at {path}; install gymnasium[mujoco]>=1.0 (pip install -e '.[dev]')"
        )
    return path


def _check_range(name: str, value: Any, lo: float, hi: float, lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise TypeError(f"Walker2d({name}=...) must be a number, got {value!r} ({type(value).__name__})")
    value = float(value)
    ok = math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        bracket = "(" if lo_open else "["
        raise ValueError(f"Walker2d({name}={value!r}) is out of range; allowed: {bracket}{lo}, {hi}]")
    return value


def _check_interval(name: str, value: Any) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise TypeError(f"Walker2d({name}={value!r}) must be a pair of numbers (low, high)") from None
    if not (lo < hi) or not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"Walker2d({name}={value!r}) needs finite low < high")
    return lo, hi


class Walker2d:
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

    obs_keys = INFO_KEYS

    def __init__(
        self,
        forward_reward_weight: float = 1.0,
        ctrl_cost_weight: float = 1e-3,
        healthy_reward: float = 1.0,
        terminate_when_unhealthy: bool = True,
        healthy_z_range: tuple[float, float] = (0.8, 2.0),
        healthy_angle_range: tuple[float, float] = (-1.0, 1.0),
        reset_noise_scale: float = 5e-3,
        exclude_current_positions_from_observation: bool = True,
        frame_skip: int = 4,
        max_episode_steps: int | None = 1000,
        solver_iterations: int | None = 8,
        ls_iterations: int | None = 8,
        xml_file: str | None = None,
        physics_precision: str = DEFAULT_PHYSICS_PRECISION,
    ):
        self.physics_precision = check_physics_precision(physics_precision)
        self.forward_reward_weight = _check_range("forward_reward_weight", forward_reward_weight, -1e6, 1e6)
        self.ctrl_cost_weight = _check_range("ctrl_cost_weight", ctrl_cost_weight, 0.0, 1e6)
        self.healthy_reward = _check_range("healthy_reward", healthy_reward, -1e6, 1e6)
        self.reset_noise_scale = _check_range("reset_noise_scale", reset_noise_scale, 0.0, 10.0)
        for name, flag in (
            ("terminate_when_unhealthy", terminate_when_unhealthy),
            ("exclude_current_positions_from_observation", exclude_current_positions_from_observation),
        ):
            if not isinstance(flag, (bool, np.bool_)):
                raise TypeError(f"Walker2d({name}={flag!r}) must be True or False")
        self.terminate_when_unhealthy = bool(terminate_when_unhealthy)
        self.exclude_current_positions_from_observation = bool(exclude_current_positions_from_observation)
        self.healthy_z_range = _check_interval("healthy_z_range", healthy_z_range)
        self.healthy_angle_range = _check_interval("healthy_angle_range", healthy_angle_range)
        for name, value, lo in (
            ("frame_skip", frame_skip, 1),
            ("max_episode_steps", max_episode_steps, 1),
            ("solver_iterations", solver_iterations, 1),
            ("ls_iterations", ls_iterations, 1),
        ):
            if value is None and name != "frame_skip":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
                raise ValueError(f"Walker2d({name}={value!r}) must be an int >= {lo}")
        self.frame_skip = int(frame_skip)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)

        self.xml_file = xml_file or gymnasium_xml_path()
        mj_model = mujoco.MjModel.from_xml_path(self.xml_file)
        if solver_iterations is not None:
            mj_model.opt.iterations = int(solver_iterations)
        if ls_iterations is not None:
            mj_model.opt.ls_iterations = int(ls_iterations)
        self.mj_model = mj_model
        self.model = mjx.put_model(mj_model)
        self.dt = float(mj_model.opt.timestep) * self.frame_skip
        self.init_qpos = jnp.asarray(mj_model.qpos0, jnp.float32)
        self.init_qvel = jnp.zeros(mj_model.nv, jnp.float32)
        self.action_size = int(mj_model.nu)
        # the body that `Perturbation.push_impulse` shoves (the first body after the world if unnamed)
        self.push_body = max(1, mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, "torso"))
        self.observation_size = int(mj_model.nq + mj_model.nv - self.exclude_current_positions_from_observation)
        self._step_jit = jax.jit(self._step)  # see `step`

    def __repr__(self) -> str:
        return (
            f"Walker2d(frame_skip={self.frame_skip}, dt={self.dt}, max_episode_steps={self.max_episode_steps}, "
            f"iterations={self.mj_model.opt.iterations}, ls_iterations={self.mj_model.opt.ls_iterations}, "
            f"physics_precision={self.physics_precision!r})"
        )

    # ------------------------------------------------------------------ physics helpers
    def _obs(self, data: mjx.Data) -> jax.Array:
        position = data.qpos[1:] if self.exclude_current_positions_from_observation else data.qpos
        return jnp.concatenate([position, jnp.clip(data.qvel, -10.0, 10.0)])

    def is_healthy(self, qpos: jax.Array) -> jax.Array:
        """Strict inequalities on z = qpos[1] and angle = qpos[2], as Gymnasium's `is_healthy`."""
        z, angle = qpos[1], qpos[2]
        (zlo, zhi), (alo, ahi) = self.healthy_z_range, self.healthy_angle_range
        return (zlo < z) & (z < zhi) & (alo < angle) & (angle < ahi)

    def _noisy_obs(self, obs: jax.Array, pert: Perturbation, key: jax.Array) -> jax.Array:
        return obs + jnp.asarray(pert.obs_noise, obs.dtype) * jax.random.normal(key, obs.shape, obs.dtype)

    def _push_forces(self, xfrc: jax.Array, pert: Perturbation, key: jax.Array) -> jax.Array:
        """`xfrc_applied [nbody, 6]` for this step: with probability push_rate * dt a force
        of +-push_impulse / dt along x on the torso (an impulse of push_impulse), else zero."""
        k_when, k_sign = jax.random.split(key)
        fires = jax.random.uniform(k_when) < jnp.asarray(pert.push_rate, jnp.float32) * self.dt
        sign = jnp.where(jax.random.bernoulli(k_sign), 1.0, -1.0)
        fx = jnp.where(fires, sign * jnp.asarray(pert.push_impulse, jnp.float32) / self.dt, 0.0)
        return jnp.zeros_like(xfrc).at[self.push_body, 0].set(fx)

    def _zero_info(self) -> dict[str, jax.Array]:
        return {k: jnp.float32(0.0) for k in INFO_KEYS}

    # ------------------------------------------------------------------ API
    def reset(self, key: jax.Array, perturbation: Perturbation | None = None) -> EnvState:
        """New episode: qpos0 + U(+-s), qvel U(+-s) (Gymnasium's `reset_model`).

        s = reset_noise_scale, times `perturbation.init_noise` when a perturbation is given.
        """
        k_pos, k_vel, k_rng, k_obs = jax.random.split(key, 4)
        s = self.reset_noise_scale
        if perturbation is not None:
            s = s * jnp.asarray(perturbation.init_noise, jnp.float32)
        qpos = self.init_qpos + jax.random.uniform(k_pos, self.init_qpos.shape, minval=-s, maxval=s)
        qvel = self.init_qvel + jax.random.uniform(k_vel, self.init_qvel.shape, minval=-s, maxval=s)
        return self.reset_to(qpos, qvel, perturbation, rng=k_rng, obs_key=k_obs)

    def reset_to(
        self,
        qpos: jax.Array,
        qvel: jax.Array,
        perturbation: Perturbation | None = None,
        rng: jax.Array | None = None,
        obs_key: jax.Array | None = None,
    ) -> EnvState:
        """Start an episode from a given MuJoCo state (qpos [nq], qvel [nv]), like `set_state`."""
        nq, nv = self.mj_model.nq, self.mj_model.nv
        if jnp.shape(qpos) != (nq,) or jnp.shape(qvel) != (nv,):
            raise ValueError(f"reset_to needs qpos of shape ({nq},) and qvel of shape ({nv},), "
                             f"got {jnp.shape(qpos)} and {jnp.shape(qvel)}")
        pert = perturbation if perturbation is not None else None
        if pert is not None:
            pert.validate()
        rng = jax.random.PRNGKey(0) if rng is None else rng
        data = mjx.make_data(self.model).replace(
            qpos=jnp.asarray(qpos, jnp.float32), qvel=jnp.asarray(qvel, jnp.float32)
        )
        obs = self._obs(data)
        if pert is not None:
            obs = self._noisy_obs(obs, pert, obs_key if obs_key is not None else jax.random.fold_in(rng, 1))
        info = self._zero_info()
        info["x_position"] = data.qpos[0]
        info["z_distance_from_origin"] = data.qpos[1] - self.init_qpos[1]
        zero = jnp.float32(0.0)
        return EnvState(data, obs, zero, zero, zero, jnp.int32(0), info, pert, rng)

    def check_action(self, action: jax.Array) -> jax.Array:
        """Validate the action's shape and dtype at trace time (clear error, no silent broadcast)."""
        shape = jnp.shape(action)
        if shape != (self.action_size,):
            raise ValueError(
                f"Walker2d.step: action must have shape ({self.action_size},) per environment "
                f"(vmap for batches), got shape {shape}"
            )
        dtype = jnp.asarray(action).dtype
        if not jnp.issubdtype(dtype, jnp.floating):
            raise TypeError(f"Walker2d.step: action must be a float array, got dtype {dtype}")
        return jnp.asarray(action, jnp.float32)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        """Advance `frame_skip` physics steps with `action` ([act_dim]); Gymnasium's `step`.

        The body is one `jax.jit` per instance, so it is traced once per input signature however
        many programs call it (tracing MJX's RK4 step takes about 5 s on a CPU, and warm-up,
        training and evaluation each call it). Inside an enclosing trace, that is a call which
        XLA inlines: the enclosing program computes the same thing.
        """
        return self._step_jit(state, self.check_action(action))

    def _step(self, state: EnvState, action: jax.Array) -> EnvState:
        # the precision is bound to each matrix product as it is traced: scoped to the physics,
        # whatever the enclosing program (a training chunk, an evaluation) asks for elsewhere
        with jax.default_matmul_precision(self.physics_precision):
            return self._step_physics(state, action)

    def _step_physics(self, state: EnvState, action: jax.Array) -> EnvState:
        pert = state.perturbation
        model = self.model
        ctrl = action
        rng, k_act, k_obs = jax.random.split(state.rng, 3)
        if pert is not None:
            model = apply_to_model(model, pert)
            ctrl = action + jnp.asarray(pert.action_noise, jnp.float32) * jax.random.normal(k_act, action.shape)

        data0 = state.data
        if pert is not None:  # the push key is derived apart, so the noise streams are unchanged
            data0 = data0.replace(xfrc_applied=self._push_forces(data0.xfrc_applied, pert, jax.random.fold_in(k_act, 1)))
        x_before = data0.qpos[0]
        # MuJoCo clamps ctrl to ctrlrange inside the step (ctrllimited="true"), as on the CPU.
        data = data0.replace(ctrl=ctrl)
        data = jax.lax.fori_loop(0, self.frame_skip, lambda _, d: mjx.step(model, d), data)
        x_after = data.qpos[0]
        x_velocity = (x_after - x_before) / self.dt

        # an infinite action leaves the clamped physics finite but Gymnasium's control cost infinite
        finite = (jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel)) & jnp.all(jnp.isfinite(data.qacc))
                  & jnp.all(jnp.isfinite(ctrl)))
        healthy = self.is_healthy(data.qpos) & finite
        forward = self.forward_reward_weight * x_velocity
        survive = self.healthy_reward * healthy.astype(jnp.float32)
        ctrl_cost = self.ctrl_cost_weight * jnp.sum(jnp.square(action))
        reward = forward + survive - ctrl_cost
        obs = self._obs(data)
        if pert is not None:
            obs = self._noisy_obs(obs, pert, k_obs)

        terminated = (~healthy) if self.terminate_when_unhealthy else ~finite
        step_count = state.step_count + 1
        if self.max_episode_steps is None:
            truncated = jnp.float32(0.0)
        else:
            truncated = (step_count >= self.max_episode_steps).astype(jnp.float32)

        info = {
            "reward_forward": forward,
            "reward_ctrl": -ctrl_cost,
            "reward_survive": survive,
            "x_position": x_after,
            "x_velocity": x_velocity,
            "z_distance_from_origin": data.qpos[1] - self.init_qpos[1],
            "nonfinite": (~finite).astype(jnp.float32),
        }
        # A non-finite state never leaks: zero what the agent sees and flag it.
        obs = jnp.where(finite, obs, 0.0)
        reward = jnp.where(finite, reward, 0.0)
        info = {k: jnp.where(finite, v, 0.0) if k != "nonfinite" else v for k, v in info.items()}
        return EnvState(
            data=data,
            obs=obs,
            reward=reward.astype(jnp.float32),
            terminated=terminated.astype(jnp.float32),
            truncated=truncated,
            step_count=step_count,
            info=info,
            perturbation=pert,
            rng=rng,
        )
