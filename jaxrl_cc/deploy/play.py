"""A policy in Gymnasium's own MuJoCo env (float64, the C engine), without JAX.

    result = play(policy, "Walker2d-v5", episodes=10, seed=0, perturb={"mass": 1.25})
    result.returns, result.lengths, result.terminated           # each [episodes]

`policy(obs [E, obs_dim] float32) -> action [E, act_dim]`: a `jaxrl_cc.deploy.policy.DeployedPolicy`,
or any batched function (`jaxrl_cc.evaluation.gym_eval` passes a jitted JAX policy). Episodes run in lockstep:
one batched policy call per step for all of them, then one `env.step` per live episode.

`perturb` scales the Gymnasium model as `jaxrl_cc.envs.perturb.apply_to_model` scales the MJX one:
`mass` every body's mass and inertia, `friction` every geom's three friction coefficients,
`actuator` every actuator's gear (`PERTURBATIONS`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from jaxrl_cc.common import checks

PERTURBATIONS = {"mass": ("body_mass", "body_inertia"), "friction": ("geom_friction",), "actuator": ("actuator_gear",)}
"""`--perturb NAME=SCALE`: the MuJoCo model arrays each scale multiplies."""


class GymResult(NamedTuple):
    returns: np.ndarray  # [E] float64 undiscounted return of each episode
    lengths: np.ndarray  # [E] int32 steps until terminated, truncated (the env's TimeLimit) or max_steps
    terminated: np.ndarray  # [E] float32: the episode ended by termination (fell)


def parse_perturb(items: list[str] | tuple[str, ...]) -> dict[str, float]:
    """`["mass=1.25", ...]` -> `{"mass": 1.25}`; ValueError naming a bad item, the names and the range allowed."""
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            scale = float(value)
        except ValueError:
            scale = float("nan")
        if not sep or name not in PERTURBATIONS or not np.isfinite(scale) or scale <= 0:
            raise ValueError(f"--perturb {item!r} is not allowed: NAME=SCALE with NAME one of "
                             f"{', '.join(PERTURBATIONS)} and SCALE a finite number > 0")
        out[name] = scale
    return out


def perturb_model(model: Any, perturb: dict[str, float]) -> None:
    """Scale the arrays of a `mujoco.MjModel` in place by `perturb` (`parse_perturb`'s form)."""
    for name, scale in perturb.items():
        for field in PERTURBATIONS[name]:
            getattr(model, field)[:] *= scale


def load_state(env: Any, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Put a Gymnasium MuJoCo env in state (qpos, qvel) and return its observation.

    `mj_resetData` first, so the solver warm start is zero, as in MJX's `reset_to`.
    """
    import mujoco

    u = env.unwrapped
    mujoco.mj_resetData(u.model, u.data)
    u.set_state(np.asarray(qpos, np.float64), np.asarray(qvel, np.float64))
    return u._get_obs()


def check_counts(episodes: Any, max_steps: Any) -> None:
    """Raise ValueError naming `episodes` or `max_steps` unless each is a count (`jaxrl_cc.common.checks`)."""
    for name, v in (("episodes", episodes), ("max_steps", max_steps)):
        checks.check(name, int(v) if isinstance(v, np.integer) else v, "count")


def _start(envs: list, seed: int, initial_states: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """The first observations `[E, obs_dim]`: episode e reset with `seed + e`, then put in its initial state."""
    obs = np.stack([env.reset(seed=int(seed) + e)[0] for e, env in enumerate(envs)])
    if initial_states is None:
        return obs
    qpos, qvel = (np.asarray(x, np.float64) for x in initial_states)
    if qpos.shape[0] != len(envs) or qvel.shape[0] != len(envs):
        raise ValueError(f"play: initial_states need {len(envs)} rows (one per episode), "
                         f"got qpos {qpos.shape} and qvel {qvel.shape}")
    return np.stack([load_state(env, qpos[e], qvel[e]) for e, env in enumerate(envs)])


def play(policy: Callable[[np.ndarray], np.ndarray], env_id: str, episodes: int, seed: int = 0,
         max_steps: int = 1000, initial_states: tuple[np.ndarray, np.ndarray] | None = None,
         perturb: dict[str, float] | None = None) -> GymResult:
    """`episodes` episodes of at most `max_steps` steps of `policy` in `gymnasium.make(env_id)`.

    Episode e is reset with `seed + e`; with `initial_states = (qpos [E, nq], qvel [E, nv])` it then
    starts from that state (`load_state`). Observations go to the policy as float32, actions to
    MuJoCo as float64 (it clamps them to the control range). An episode ends at termination, at
    the env's TimeLimit or after `max_steps` steps; rewards count up to and including that step.
    """
    import gymnasium as gym

    check_counts(episodes, max_steps)
    envs = [gym.make(env_id) for _ in range(episodes)]
    try:
        for env in envs:
            perturb_model(env.unwrapped.model, perturb or {})
        obs = _start(envs, seed, initial_states)
        returns, lengths = np.zeros(episodes, np.float64), np.zeros(episodes, np.int32)
        terminated, alive = np.zeros(episodes, np.float32), np.ones(episodes, bool)
        for _ in range(max_steps):
            actions = np.asarray(policy(obs.astype(np.float32)), np.float64)
            for e in np.flatnonzero(alive):
                o, r, term, trunc, _ = envs[e].step(actions[e])
                obs[e], returns[e], lengths[e] = o, returns[e] + r, lengths[e] + 1
                if term or trunc:
                    alive[e], terminated[e] = False, float(term)
            if not alive.any():
                break
        return GymResult(returns, lengths, terminated)
    finally:
        for env in envs:
            env.close()
