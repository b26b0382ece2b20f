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

Episodes run in lockstep through `jaxrl_cc.deploy.play` (the loop of the JAX-free runner): one
batched policy call per step for all of them (on the CPU, in float32 as in training), then one
`env.step` per live episode. `initial_states` starts each
episode from a given MuJoCo state instead of Gymnasium's random reset, e.g. the initial
states of the MJX evaluation, so the two simulators are compared on the same episodes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl_cc.deploy import play


GymResult = play.GymResult  # returns [E] float64, lengths [E] int32, terminated [E] float32
load_state = play.load_state  # put a Gymnasium MuJoCo env in (qpos, qvel) and return its observation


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
    play.check_counts(episodes, max_steps)
    if key is not None and params is None:
        raise ValueError("evaluate_on_gymnasium: a stochastic policy (key given) needs params, got params=None")
    act = _batched_policy(policy_fn, params, stochastic=key is not None)
    return play.play(act if key is None else _keyed(act, key, episodes), env_id, episodes, seed, max_steps,
                     initial_states)


def _keyed(act: Callable[..., np.ndarray], key: jax.Array, episodes: int) -> Callable[[np.ndarray], np.ndarray]:
    """`obs [E, obs_dim] -> action` of a stochastic `act(obs, keys [E])`: each step's key split from the
    last one's, then one per episode."""
    carry = {"key": key}

    def step(obs: np.ndarray) -> np.ndarray:
        carry["key"], step_key = jax.random.split(carry["key"])
        return act(obs, jax.random.split(step_key, episodes))

    return step
