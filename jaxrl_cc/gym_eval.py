"""Cross-simulator check: a policy trained on MJX, evaluated in Gymnasium's CPU task (`Walker2d-v5` by
default; `env_id` for the others, which each env names as its `gymnasium_id`).

MJX runs float32 with the solver capped at 8/8 iterations (`jaxrl_cc.envs.walker2d`);
Gymnasium runs MuJoCo's C engine in float64 with the XML's 100/50. The one-step gap is
~1e-4 (tests/test_env.py), but a closed-loop policy can amplify it, and a policy that
exploits an MJX artefact would fall apart here. So the study evaluates every trained seed
in both and reports the two returns side by side.

    policy, params = policy_io.load_policy("runs/td3-...")          # policy(obs) -> action
    r = evaluate_on_gymnasium(policy, None, episodes=3, seed=0)      # r.returns [3], r.lengths [3]
    # or the study's form, the same as evaluate.run_grid's: policy(params, obs)
    r = evaluate_on_gymnasium(Partial(policy_io.deterministic_act, config), params, 3, 0)

Episodes run in lockstep: one batched policy call per step for all of them (on the CPU, in
float32 as in training), then one `env.step` per live episode. `initial_states` starts each
episode from a given MuJoCo state instead of Gymnasium's random reset, e.g. the initial
states of the MJX evaluation, so the two simulators are compared on the same episodes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class GymResult(NamedTuple):
    returns: np.ndarray  # [E] float64 undiscounted return of each episode
    lengths: np.ndarray  # [E] int32 steps until terminated, truncated (the 1000-step TimeLimit) or max_steps
    terminated: np.ndarray  # [E] float32: the episode ended by termination (fell)


def load_state(env: Any, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Put a Gymnasium MuJoCo env in state (qpos, qvel) and return its observation.

    `mj_resetData` first, so the solver warm start is zero, as in MJX's `reset_to`.
    """
    import mujoco

    u = env.unwrapped
    mujoco.mj_resetData(u.model, u.data)
    u.set_state(np.asarray(qpos, np.float64), np.asarray(qvel, np.float64))
    return u._get_obs()


def _batched_policy(
    policy_fn: Callable[..., jax.Array], params: Any, stochastic: bool = False
) -> Callable[..., np.ndarray]:
    """`obs [E, obs_dim] (numpy) -> action [E, act_dim] (numpy float64)`, jitted once, on the CPU.

    With `stochastic`, `act(obs, keys [E])` calls `policy_fn(params, obs, key)` per episode.
    """
    cpu = jax.devices("cpu")[0]
    if stochastic:
        fn, args = jax.vmap(policy_fn, in_axes=(None, 0, 0)), params
    elif params is None:
        fn, args = jax.vmap(lambda p, o: p(o), in_axes=(None, 0)), policy_fn
        if not isinstance(policy_fn, jax.tree_util.Partial):  # a plain function cannot be a traced argument
            fn, args = jax.vmap(lambda _, o: policy_fn(o), in_axes=(None, 0)), None
    else:
        fn, args = jax.vmap(lambda p, o: policy_fn(p, o), in_axes=(None, 0)), params
    args = jax.device_put(args, cpu)
    jitted = jax.jit(fn)

    def act(obs: np.ndarray, *keys: jax.Array) -> np.ndarray:
        with jax.default_device(cpu):
            a = jitted(args, jnp.asarray(obs, jnp.float32), *jax.device_put(keys, cpu))
        return np.asarray(a, np.float64)

    return act


def evaluate_on_gymnasium(
    policy_fn: Callable[..., jax.Array],
    params: Any,
    episodes: int,
    seed: int = 0,
    max_steps: int = 1000,
    initial_states: tuple[np.ndarray, np.ndarray] | None = None,
    env_id: str = "Walker2d-v5",
    key: jax.Array | None = None,
) -> GymResult:
    """Run the deterministic policy for `episodes` episodes of at most `max_steps` in `gymnasium.make(env_id)`.

    `policy_fn(params, obs [obs_dim]) -> action [act_dim]` (the convention of
    `evaluate.run_grid`), or `policy_fn(obs)` when `params` is None (what
    `policy_io.load_policy` returns, its parameters bound inside). Observations are cast to
    float32 for the policy and actions to float64 for MuJoCo, which clips them to the control
    range as MJX does. Episode e is reset with `seed + e`; with `initial_states = (qpos [E, nq],
    qvel [E, nv])` it then starts from that state instead (`load_state`). An episode ends at
    termination, at Gymnasium's TimeLimit (1000 steps) or after `max_steps` steps; rewards
    count up to and including that step, as in `evaluate.evaluate`.

    With `key` the policy is stochastic: `policy_fn(params, obs, key) -> action` (e.g. the
    algorithm's `act` with `deterministic=False`), each step's key split from `key` and then
    one per episode; `params` must be given.
    """
    import gymnasium as gym

    for name, v in (("episodes", episodes), ("max_steps", max_steps)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"evaluate_on_gymnasium: {name} must be a positive int, got {v!r}")
    if key is not None and params is None:
        raise ValueError("evaluate_on_gymnasium: a stochastic policy (key given) needs params, got params=None")
    envs = [gym.make(env_id) for _ in range(episodes)]
    try:
        obs = np.stack([env.reset(seed=int(seed) + e)[0] for e, env in enumerate(envs)])
        if initial_states is not None:
            qpos, qvel = (np.asarray(x, np.float64) for x in initial_states)
            if qpos.shape[0] != episodes or qvel.shape[0] != episodes:
                raise ValueError(f"evaluate_on_gymnasium: initial_states need {episodes} rows (one per episode), "
                                 f"got qpos {qpos.shape} and qvel {qvel.shape}")
            obs = np.stack([load_state(env, qpos[e], qvel[e]) for e, env in enumerate(envs)])
        act = _batched_policy(policy_fn, params, stochastic=key is not None)
        returns = np.zeros(episodes, np.float64)
        lengths = np.zeros(episodes, np.int32)
        terminated = np.zeros(episodes, np.float32)
        alive = np.ones(episodes, bool)
        for _ in range(max_steps):
            if key is None:
                actions = act(obs)
            else:
                key, step_key = jax.random.split(key)
                actions = act(obs, jax.random.split(step_key, episodes))
            for e in np.flatnonzero(alive):
                o, r, term, trunc, _ = envs[e].step(actions[e])
                obs[e] = o
                returns[e] += r
                lengths[e] += 1
                if term or trunc:
                    alive[e] = False
                    terminated[e] = float(term)
            if not alive.any():
                break
        return GymResult(returns, lengths, terminated)
    finally:
        for env in envs:
            env.close()
