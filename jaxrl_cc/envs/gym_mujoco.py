"""The shared base of Gymnasium's MuJoCo v5 tasks on MJX: `GymMujocoEnv`.

What every task shares, following `gymnasium/envs/mujoco/mujoco_env.py` and the tasks' `*_v5.py`:

* the model from Gymnasium's own XML in the installed `gymnasium` package (`xml_file` overrides it),
  `frame_skip` physics steps per env step, dt = timestep * frame_skip; the action is written to
  `ctrl` and MuJoCo clips it to the control range inside the step, as on the CPU;
* `reset`: the task's reset noise around `qpos0` and zero velocities (`_reset_state`);
  `reset_to(qpos, qvel)` starts from a given state, like Gymnasium's `set_state`;
* `terminated` (the task's health test, if `terminate_when_unhealthy`) kept apart from `truncated`
  (the time limit `max_episode_steps`, 1000 as in `gymnasium.make`);
* the `Perturbation` pytree (model scales, observation and action noise, pushes of the main body,
  wider reset noise) and the non-finite guard: a non-finite physics state or action ends the
  episode as terminated with `info["nonfinite"] = 1`, and its observation, reward and info are
  zeroed so nothing non-finite reaches a learner (not in Gymnasium);
* `physics_precision`: the precision of the matrix products inside the physics step, scoped to
  it (`PHYSICS_PRECISIONS`); solver caps `solver_iterations` and `ls_iterations`;
* `impl`: MJX's physics implementation (`IMPLS`): "jax" (differentiable) or MuJoCo Warp ("warp",
  `check_impl`; `jax.jit`, `vmap` and `lax.scan` work, `jax.grad` does not). A task's default is the one
  that conforms to MuJoCo (`shared_defaults`: Ant's is "warp", the others' "jax"; docs/environment.md has
  both implementations' errors per task).

A task subclass sets `xml_name`, `gymnasium_id` and `info_keys`, the class attributes in which the
tasks differ (which root coordinates the observation leaves out, a velocity clip, normal velocity
reset noise, kinematics at reset, contact forces), and its health test (`_healthy`). Its options are
data: `task_options`, its own with Gymnasium's names and defaults, and `shared_defaults`, where its
defaults of the options every task shares (`SHARED_OPTIONS`) differ; the class's signature lists them
all (what `jaxrl_cc.envs.make_env` checks options against), `check_option` checks each of its own by
its default's kind, and `_configure` does what else a task needs before the model loads. The
observation (`_obs`: positions, then velocities) and the planar tasks' reward (`_terms`: forward,
survive, control) are shared; Ant and Humanoid append to the observation and write `_terms` from
their own xy velocities and contact costs, with the shared `_reward_terms` and `_position_info`.
"""

from __future__ import annotations

import inspect
import math
import os
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxrl_cc.envs._mjx import mjx, put_model, without_contact_forces
from jaxrl_cc.envs.base import EnvState
from jaxrl_cc.envs.perturb import Perturbation, apply_to_model

# Measured for Walker2d on the 256 Gymnasium (float64) reference states of benchmarks/data/gym_reference.npz,
# one env step each (benchmarks/physics_precision_*.json has the GPU figures and their costs):
#   "highest": every matrix product of the physics in true float32: max obs error 7.0e-5 on an H200
#              (8.9e-5 for float32 on a CPU), max reward error 4.6e-6;
#   "default": the backend's default, TF32 on tensor-core GPUs: max obs error 0.104 on an H200;
#              identical to "highest" on a CPU, which has no TF32.
PHYSICS_PRECISIONS = ("highest", "default")
DEFAULT_PHYSICS_PRECISION = "highest"
# MJX's physics implementations: "jax" (differentiable, any backend) and MuJoCo Warp ("warp": CUDA kernels through
# warp-lang, not differentiable; mujoco-mjx's [warp] extra). Warp allocates contacts for all worlds at once:
# `naconmax` (default WARP_NACONMAX: 8 contacts per world for 65,536 worlds) bounds the contacts of all the envs
# a program steps; `njmax` (default WARP_NJMAX) the constraint rows of each.
IMPLS = ("jax", "warp")
WARP_NACONMAX, WARP_NJMAX = 8 * 65_536, 64


def check_impl(owner: str, impl: Any, naconmax: int | None, njmax: int | None) -> dict[str, int]:
    """Validate MJX's implementation against Warp's sizes (each None or an int >= 1, checked by the caller);
    returns the `make_data` keywords ({} for "jax")."""
    if not isinstance(impl, str) or impl not in IMPLS:
        raise ValueError(f"{owner}(impl={impl!r}) is not allowed; allowed: {', '.join(IMPLS)}")
    for name, value in (("naconmax", naconmax), ("njmax", njmax)):
        if value is not None and impl == "jax":
            raise ValueError(f"{owner}({name}={value!r}) sizes MuJoCo Warp's buffers; it needs impl='warp'")
    if impl == "jax":
        return {}
    try:
        import warp  # noqa: F401
    except ImportError:
        raise ValueError(f"{owner}(impl='warp') needs warp-lang, which is not installed: "
                         "pip install 'mujoco-mjx[warp]' (or impl='jax')") from None
    return {"naconmax": int(naconmax or WARP_NACONMAX), "njmax": int(njmax or WARP_NJMAX)}


def check_physics_precision(value: Any, owner: str = "Walker2d") -> str:
    """`value` if it is one of `PHYSICS_PRECISIONS`, else a ValueError naming it and the allowed values."""
    if not isinstance(value, str) or value not in PHYSICS_PRECISIONS:
        raise ValueError(f"{owner}(physics_precision={value!r}) is not allowed; allowed: {', '.join(PHYSICS_PRECISIONS)}")
    return value


def gymnasium_asset(name: str) -> str:
    """Path of the MuJoCo model `name` (e.g. "walker2d_v5.xml") inside the installed gymnasium package."""
    import gymnasium

    path = os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", name)
    if not os.path.exists(path):
        raise FileNotFoundError(f"{name} not found at {path}; install gymnasium[mujoco]>=1.0 (pip install -e '.[dev]')")
    return path


def check_number(owner: str, name: str, value: Any, lo: float, hi: float, lo_open: bool = False) -> float:
    """`value` as a float in [lo, hi] (or (lo, hi]); a TypeError or ValueError naming `owner(name=value)` otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise TypeError(f"{owner}({name}=...) must be a number, got {value!r} ({type(value).__name__})")
    value = float(value)
    ok = math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        bracket = "(" if lo_open else "["
        raise ValueError(f"{owner}({name}={value!r}) is out of range; allowed: {bracket}{lo}, {hi}]")
    return value


def check_interval(owner: str, name: str, value: Any, infinite_low: bool = False,
                   infinite_high: bool = False) -> tuple[float, float]:
    """`(low, high)` with low < high, both finite except where allowed (Hopper's z range: high = inf;
    Humanoid's contact cost range: low = -inf)."""
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise TypeError(f"{owner}({name}={value!r}) must be a pair of numbers (low, high)") from None
    ends_ok = (math.isfinite(lo) or (infinite_low and lo == -math.inf)) and (
        math.isfinite(hi) or (infinite_high and hi == math.inf))
    if not (lo < hi) or not ends_ok:
        ends = "" if infinite_low or infinite_high else "finite "
        raise ValueError(f"{owner}({name}={value!r}) needs {ends}low < high")
    return lo, hi


def check_flag(owner: str, name: str, flag: Any) -> bool:
    if not isinstance(flag, (bool, np.bool_)):
        raise TypeError(f"{owner}({name}={flag!r}) must be True or False")
    return bool(flag)


def check_option(owner: str, name: str, value: Any, default: Any) -> Any:
    """A task's own option, checked by the kind of its default: a flag; a weight (a cost's >= 0, any other
    in [-1e6, 1e6]); an interval (an end may be infinite where the default's is); else as given, for the
    task's `_configure`. A TypeError or ValueError naming `owner(name=value)` otherwise."""
    if isinstance(default, bool):
        return check_flag(owner, name, value)
    if isinstance(default, float):
        return check_number(owner, name, value, 0.0 if "cost" in name else -1e6, 1e6)
    if isinstance(default, tuple):
        return check_interval(owner, name, value, default[0] == -math.inf, default[1] == math.inf)
    return value


# The options every task takes besides its own, with their defaults (`GymMujocoEnv.shared_defaults`
# changes a task's); `GymMujocoEnv._setup` checks them.
SHARED_OPTIONS: dict[str, Any] = {
    "reset_noise_scale": 5e-3, "exclude_current_positions_from_observation": True, "frame_skip": 4,
    "max_episode_steps": 1000, "solver_iterations": 8, "ls_iterations": 8, "xml_file": None,
    "physics_precision": DEFAULT_PHYSICS_PRECISION, "impl": "jax", "naconmax": None, "njmax": None,
}


class GymMujocoEnv:
    """A Gymnasium MuJoCo v5 task on MJX (see the module docstring); subclasses are the tasks.

    `Task(**options)`: every option by keyword, each one named in the class's signature with its default.
    """

    task_options: dict[str, Any] = {}  # the task's own options and their defaults, Gymnasium's names and values
    shared_defaults: dict[str, Any] = {}  # the task's defaults of SHARED_OPTIONS, where they are not those

    xml_name: str = ""  # Gymnasium's asset
    gymnasium_id: str = ""  # the Gymnasium task it follows, for the cross-simulator check (jaxrl_cc.evaluation.gym_eval)
    info_keys: tuple[str, ...] = ("nonfinite",)
    main_body: str = "torso"  # the body `Perturbation.push_impulse` shoves (the first after the world if absent)
    terminate_when_unhealthy: bool = False
    # how the tasks differ in what they share (Gymnasium's choices, task by task):
    excluded_coordinates: int = 1  # root coordinates `exclude_current_positions_from_observation` leaves out: x, or x and y
    velocity_clip: float | None = None  # the observation's qvel clipped to +-this (Walker2d, Hopper: 10)
    velocity_reset_noise: str = "uniform"  # a new episode's qvel: "uniform" U(+-s), or "normal" s * N(0, 1)
    kinematics_at_reset: bool = False  # a fresh state's kinematics computed (`mjx.forward`, as `set_state` does)
    computes_contact_forces: bool = False  # `cfrc_ext` computed after the physics steps (Gymnasium's `mj_rnePostConstraint`)

    @classmethod
    def option_defaults(cls) -> dict[str, Any]:
        """Every option of the task and its default: its own, then the shared ones."""
        return {**cls.task_options, **SHARED_OPTIONS, **cls.shared_defaults}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        keyword = inspect.Parameter.KEYWORD_ONLY
        cls.__signature__ = inspect.Signature(
            [inspect.Parameter(name, keyword, default=d) for name, d in cls.option_defaults().items()])

    def __init__(self, **options: Any):
        owner, defaults = type(self).__name__, self.option_defaults()
        unknown = sorted(set(options) - set(defaults))
        if unknown:
            raise TypeError(f"{owner}: unknown option(s) {', '.join(unknown)}; allowed: {', '.join(defaults)}")
        values = {**defaults, **options}
        for name, default in self.task_options.items():
            setattr(self, name, check_option(owner, name, values[name], default))
        self._configure()
        self._setup(**{name: values[name] for name in SHARED_OPTIONS})

    def _configure(self) -> None:
        """What the task checks or derives from its options before its model loads; nothing by default."""

    def _setup(self, *, frame_skip: int, max_episode_steps: int | None, solver_iterations: int | None,
               ls_iterations: int | None, xml_file: str | None, physics_precision: str, reset_noise_scale: float,
               exclude_current_positions_from_observation: bool, impl: str, naconmax: int | None,
               njmax: int | None) -> None:
        """Validate the options every task has (`SHARED_OPTIONS`, all given by `__init__`), load the model and
        set the sizes."""
        owner = type(self).__name__
        self.physics_precision = check_physics_precision(physics_precision, owner)
        self.reset_noise_scale = check_number(owner, "reset_noise_scale", reset_noise_scale, 0.0, 10.0)
        self.exclude_current_positions_from_observation = check_flag(
            owner, "exclude_current_positions_from_observation", exclude_current_positions_from_observation)
        for name, value in (("frame_skip", frame_skip), ("max_episode_steps", max_episode_steps),
                            ("solver_iterations", solver_iterations), ("ls_iterations", ls_iterations),
                            ("naconmax", naconmax), ("njmax", njmax)):
            if value is None and name != "frame_skip":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{owner}({name}={value!r}) must be an int >= 1")
        self._warp_sizes = check_impl(owner, impl, naconmax, njmax)
        self.impl = impl
        self.frame_skip = int(frame_skip)
        self.max_episode_steps = None if max_episode_steps is None else int(max_episode_steps)
        self.xml_file = xml_file or gymnasium_asset(self.xml_name)
        mj_model = mujoco.MjModel.from_xml_path(self.xml_file)
        self._load(mj_model)
        if solver_iterations is not None:
            mj_model.opt.iterations = int(solver_iterations)
        if ls_iterations is not None:
            mj_model.opt.ls_iterations = int(ls_iterations)
        self.mj_model = mj_model
        self.model = put_model(mj_model, impl, contact_forces=self.computes_contact_forces)
        self.dt = float(mj_model.opt.timestep) * self.frame_skip
        self.init_qpos = jnp.asarray(mj_model.qpos0, jnp.float32)
        self.init_qvel = jnp.zeros(mj_model.nv, jnp.float32)
        self.action_size = int(mj_model.nu)
        self.push_body = max(1, mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, self.main_body))
        self.observation_size = int(jax.eval_shape(self._obs, self._make_data()).shape[0])
        self._step_jit = jax.jit(self._step)  # see `step`

    def _make_data(self) -> mjx.Data:
        """A fresh `mjx.Data` of the model, in the env's implementation (Warp's from the MuJoCo model, with its sizes)."""
        if self.impl == "warp":
            return mjx.make_data(self.mj_model, impl="warp", **self._warp_sizes)
        return mjx.make_data(self.model)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(frame_skip={self.frame_skip}, dt={self.dt}, "
            f"max_episode_steps={self.max_episode_steps}, iterations={self.mj_model.opt.iterations}, "
            f"ls_iterations={self.mj_model.opt.ls_iterations}, physics_precision={self.physics_precision!r}"
            + (f", impl='warp', naconmax={self._warp_sizes['naconmax']}, njmax={self._warp_sizes['njmax']})"
               if self.impl == "warp" else ")")
        )

    # ------------------------------------------------------------------ what a task writes
    def _load(self, mj_model: mujoco.MjModel) -> None:
        """Changes of the task's MuJoCo model before it goes to MJX (Humanoid: the solver); none by default."""

    def _obs(self, data: mjx.Data) -> jax.Array:
        """The observation `[observation_size]` of `data`: the positions (`_position`), then qvel (clipped to
        +-`velocity_clip` where the task clips it); tasks with more parts append them."""
        qvel = data.qvel if self.velocity_clip is None else jnp.clip(data.qvel, -self.velocity_clip, self.velocity_clip)
        return jnp.concatenate([self._position(data), qvel])

    def _healthy(self, data: mjx.Data) -> jax.Array | None:
        """The task's health test of `data` (it then has a survive reward), or None (HalfCheetah: none)."""
        return None

    def _terms(self, data0: mjx.Data, data: mjx.Data, action: jax.Array, finite: jax.Array
               ) -> tuple[jax.Array, jax.Array, dict[str, jax.Array]]:
        """`(reward, healthy, info)` of the step from `data0` to `data` under `action` (unclipped); `healthy` is
        False where `finite` is (a non-finite state is never healthy).

        This is the planar tasks' (Walker2d, Hopper, HalfCheetah): the forward velocity is the root's
        (x_after - x_before) / dt with x = qpos[0], and the reward is `_reward_terms`'.
        """
        x_velocity = (data.qpos[0] - data0.qpos[0]) / self.dt
        test = self._healthy(data)
        healthy = finite if test is None else test & finite
        reward, info = self._reward_terms(x_velocity, action, None if test is None else healthy)
        return reward, healthy, {**info, **self._position_info(data), "x_velocity": x_velocity}

    def _reset_state(self, k_pos: jax.Array, k_vel: jax.Array, scale: Any) -> tuple[jax.Array, jax.Array]:
        """`(qpos, qvel)` of a new episode: qpos0 + U(+-scale), and qvel U(+-scale) or scale * N(0, 1)
        (`velocity_reset_noise`), as the task's `reset_model`."""
        qpos = self.init_qpos + jax.random.uniform(k_pos, self.init_qpos.shape, minval=-scale, maxval=scale)
        if self.velocity_reset_noise == "normal":
            return qpos, self.init_qvel + scale * jax.random.normal(k_vel, self.init_qvel.shape)
        return qpos, self.init_qvel + jax.random.uniform(k_vel, self.init_qvel.shape, minval=-scale, maxval=scale)

    def _reset_info(self, data: mjx.Data) -> dict[str, jax.Array]:
        """The info of a new episode: every key 0 except the task's positions (`_position_info`)."""
        return {**self._zero_info(), **self._position_info(data)}

    # ------------------------------------------------------------------ shared helpers
    def _position(self, data: mjx.Data) -> jax.Array:
        """qpos without the root's `excluded_coordinates` (`exclude_current_positions_from_observation`), or all."""
        return data.qpos[self.excluded_coordinates:] if self.exclude_current_positions_from_observation else data.qpos

    def _position_info(self, data: mjx.Data) -> dict[str, jax.Array]:
        """The position terms of `info` that the task reports (its `info_keys`): x_position, and y_position with
        distance_from_origin, or z_distance_from_origin."""
        info = {"x_position": data.qpos[0]}
        if "y_position" in self.info_keys:
            info.update(y_position=data.qpos[1], distance_from_origin=jnp.linalg.norm(data.qpos[:2]))
        if "z_distance_from_origin" in self.info_keys:
            info["z_distance_from_origin"] = data.qpos[1] - self.init_qpos[1]
        return info

    def _reward_terms(self, velocity: jax.Array, action: jax.Array, healthy: jax.Array | None = None,
                      contact_cost: jax.Array | None = None) -> tuple[jax.Array, dict[str, jax.Array]]:
        """Gymnasium's reward: forward w_f * velocity, + healthy_reward while healthy (where the task has a survive
        reward: `healthy` given), - ctrl cost w_c * sum(action^2), - the contact cost (where given), summed in
        that order; and its terms for `info`."""
        forward = self.forward_reward_weight * velocity
        ctrl_cost = self.ctrl_cost_weight * jnp.sum(jnp.square(action))
        info = {"reward_forward": forward, "reward_ctrl": -ctrl_cost}
        reward = forward
        if healthy is not None:
            info["reward_survive"] = self.healthy_reward * healthy.astype(jnp.float32)
            reward = reward + info["reward_survive"]
        reward = reward - ctrl_cost
        if contact_cost is not None:
            info["reward_contact"] = -contact_cost
            reward = reward - contact_cost
        return reward, info

    def _noisy_obs(self, obs: jax.Array, pert: Perturbation, key: jax.Array) -> jax.Array:
        return obs + jnp.asarray(pert.obs_noise, obs.dtype) * jax.random.normal(key, obs.shape, obs.dtype)

    def _push_forces(self, xfrc: jax.Array, pert: Perturbation, key: jax.Array) -> jax.Array:
        """`xfrc_applied [nbody, 6]` for this step: with probability push_rate * dt a force
        of +-push_impulse / dt along x on the main body (an impulse of push_impulse), else zero."""
        k_when, k_sign = jax.random.split(key)
        fires = jax.random.uniform(k_when) < jnp.asarray(pert.push_rate, jnp.float32) * self.dt
        sign = jnp.where(jax.random.bernoulli(k_sign), 1.0, -1.0)
        fx = jnp.where(fires, sign * jnp.asarray(pert.push_impulse, jnp.float32) / self.dt, 0.0)
        return jnp.zeros_like(xfrc).at[self.push_body, 0].set(fx)

    def _zero_info(self) -> dict[str, jax.Array]:
        return {k: jnp.float32(0.0) for k in self.info_keys}

    # ------------------------------------------------------------------ API
    def reset(self, key: jax.Array, perturbation: Perturbation | None = None) -> EnvState:
        """New episode from the task's reset noise (scale `reset_noise_scale`, times `perturbation.init_noise`)."""
        k_pos, k_vel, k_rng, k_obs = jax.random.split(key, 4)
        s = self.reset_noise_scale
        if perturbation is not None:
            s = s * jnp.asarray(perturbation.init_noise, jnp.float32)
        qpos, qvel = self._reset_state(k_pos, k_vel, s)
        return self.reset_to(qpos, qvel, perturbation, rng=k_rng, obs_key=k_obs)

    def reset_to(self, qpos: jax.Array, qvel: jax.Array, perturbation: Perturbation | None = None,
                 rng: jax.Array | None = None, obs_key: jax.Array | None = None) -> EnvState:
        """Start an episode from a given MuJoCo state (qpos [nq], qvel [nv]), like `set_state`."""
        nq, nv = self.mj_model.nq, self.mj_model.nv
        if jnp.shape(qpos) != (nq,) or jnp.shape(qvel) != (nv,):
            raise ValueError(f"reset_to needs qpos of shape ({nq},) and qvel of shape ({nv},), "
                             f"got {jnp.shape(qpos)} and {jnp.shape(qvel)}")
        if perturbation is not None:
            perturbation.validate()
        rng = jax.random.PRNGKey(0) if rng is None else rng
        data = self._make_data().replace(qpos=jnp.asarray(qpos, jnp.float32),
                                                 qvel=jnp.asarray(qvel, jnp.float32))
        data = self._settle(data)
        obs = self._obs(data)
        if perturbation is not None:
            obs = self._noisy_obs(obs, perturbation, obs_key if obs_key is not None else jax.random.fold_in(rng, 1))
        zero = jnp.float32(0.0)
        return EnvState(data, obs, zero, zero, zero, jnp.int32(0), self._reset_info(data), perturbation, rng)

    def _settle(self, data: mjx.Data) -> mjx.Data:
        """A fresh state as the task reads it (Gymnasium's `set_state` runs `mj_forward`): its kinematics with
        `kinematics_at_reset` (Ant, Humanoid: their rewards read body positions), else as it is. Its contact
        forces are zero, as after Gymnasium's `mj_resetData` (MuJoCo Warp's forward pass computes them)."""
        if not self.kinematics_at_reset:
            return data
        data = mjx.forward(self.model, data)
        return without_contact_forces(data) if self.computes_contact_forces else data

    def _after_physics(self, model: Any, data: mjx.Data) -> mjx.Data:
        """After the `frame_skip` physics steps: the contact forces with `computes_contact_forces` (Ant, Humanoid),
        Gymnasium's `mj_rnePostConstraint`: MJX's on "jax"; MuJoCo Warp's steps end with their own (`put_model`)."""
        return mjx.rne_postconstraint(model, data) if self.computes_contact_forces and self.impl == "jax" else data

    def check_action(self, action: jax.Array) -> jax.Array:
        """Validate the action's shape and dtype at trace time (clear error, no silent broadcast)."""
        shape = jnp.shape(action)
        if shape != (self.action_size,):
            raise ValueError(f"{type(self).__name__}.step: action must have shape ({self.action_size},) per "
                             f"environment (vmap for batches), got shape {shape}")
        dtype = jnp.asarray(action).dtype
        if not jnp.issubdtype(dtype, jnp.floating):
            raise TypeError(f"{type(self).__name__}.step: action must be a float array, got dtype {dtype}")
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
        model, ctrl = self.model, action
        rng, k_act, k_obs = jax.random.split(state.rng, 3)
        if pert is not None:
            model = apply_to_model(model, pert)
            ctrl = action + jnp.asarray(pert.action_noise, jnp.float32) * jax.random.normal(k_act, action.shape)
        data0 = state.data
        if pert is not None:  # the push key is derived apart, so the noise streams are unchanged
            data0 = data0.replace(xfrc_applied=self._push_forces(data0.xfrc_applied, pert, jax.random.fold_in(k_act, 1)))
        # MuJoCo clamps ctrl to ctrlrange inside the step (ctrllimited="true"), as on the CPU.
        data = jax.lax.fori_loop(0, self.frame_skip, lambda _, d: mjx.step(model, d), data0.replace(ctrl=ctrl))
        data = self._after_physics(model, data)
        # an infinite action leaves the clamped physics finite but Gymnasium's control cost infinite
        finite = (jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel)) & jnp.all(jnp.isfinite(data.qacc))
                  & jnp.all(jnp.isfinite(ctrl)))
        reward, healthy, info = self._terms(data0, data, action, finite)
        obs = self._obs(data)
        if pert is not None:
            obs = self._noisy_obs(obs, pert, k_obs)
        # a finite action can still overflow float32 in the reward (1e30 squared in the control cost)
        # or an observation: the same guard
        finite = finite & jnp.isfinite(reward) & jnp.all(jnp.isfinite(obs))
        terminated = (~healthy | ~finite) if self.terminate_when_unhealthy else ~finite
        step_count = state.step_count + 1
        truncated = (jnp.float32(0.0) if self.max_episode_steps is None
                     else (step_count >= self.max_episode_steps).astype(jnp.float32))
        # A non-finite state never leaks: zero what the agent sees and flag it.
        info = {k: jnp.where(finite, v, 0.0) for k, v in info.items()}
        info["nonfinite"] = (~finite).astype(jnp.float32)
        return EnvState(data=data, obs=jnp.where(finite, obs, 0.0), reward=jnp.where(finite, reward, 0.0).astype(jnp.float32),
                        terminated=terminated.astype(jnp.float32), truncated=truncated, step_count=step_count,
                        info=info, perturbation=pert, rng=rng)
