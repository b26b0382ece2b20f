"""Functional evaluation: fixed-length `lax.scan` rollouts with a done mask, vmapped over episodes.

`evaluate(env, policy, params, key, num_episodes, num_steps, perturbation)` is a pure
function of its inputs, so it composes with `jax.vmap` over trained seeds (params with a
leading seed axis) and over perturbations, all in one compiled call:

    result = evaluate_grid(env, policy, params, key, perts, num_episodes=10, num_steps=1000)
    result.returns                      # [S seeds, P perturbations, E episodes]
    result = run_grid(...)              # the same, jitted once per shape, as host numpy arrays
    summarize(result)["mean_return"]    # [S, P]

Every cell of the grid uses the same `key`: the same initial states and noise draws for every
seed and perturbation (common random numbers), so severity 0 reproduces nominal exactly and
severity curves are smooth. `jaxrl_cc.envs.robustness` builds the perturbation grid.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxrl_cc.envs import perturb
from jaxrl_cc.envs.perturb import Perturbation


class EvalResult(NamedTuple):
    returns: jax.Array  # [E] undiscounted return of each episode
    lengths: jax.Array  # [E] int32 steps until terminated/truncated (num_steps if neither)
    terminated: jax.Array  # [E] float32: the episode ended by termination (fell), not by time


def _check_sizes(num_episodes: int, num_steps: int) -> None:
    for name, v in (("num_episodes", num_episodes), ("num_steps", num_steps)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"evaluate: {name} must be a positive int, got {v!r}")


def evaluate(
    env: Any,
    policy: Callable[..., jax.Array],
    params: Any,
    key: jax.Array,
    num_episodes: int,
    num_steps: int,
    perturbation: Perturbation | None = None,
    stochastic: bool = False,
    early_exit: bool = False,
) -> EvalResult:
    """Run `num_episodes` episodes of `policy(params, obs [obs_dim]) -> action` for at most `num_steps`.

    Every episode runs the full `num_steps` inside the scan (fixed shapes); rewards count
    only while the episode is alive, i.e. up to and including the step that terminated or
    truncated it. `perturbation` (leaves `[]` or `[E]`; absolute fields `[k]` or `[E, k]`) is applied to every episode.
    `stochastic=True` calls `policy(params, obs, key)` with a fresh key per episode and step
    (drawn from `key` apart from the reset keys, so the initial states are the same either way).
    `early_exit=True` runs a `lax.while_loop` instead, which stops once every episode has ended
    (under `vmap`, once every episode of the batch has): the same results, cheaper when policies
    fall early (training-time evaluation uses it), but not reverse-differentiable.
    """
    _check_sizes(num_episodes, num_steps)
    keys = jax.random.split(key, num_episodes)
    if perturbation is None:
        state = jax.vmap(env.reset)(keys)
    else:
        state = jax.vmap(env.reset)(keys, perturb.batch(perturbation, num_episodes))

    def body(carry, step_key):
        state, alive, ret, length, term = carry
        if stochastic:
            act_keys = jax.random.split(step_key, num_episodes)
            action = jax.vmap(policy, in_axes=(None, 0, 0))(params, state.obs, act_keys)
        else:
            action = jax.vmap(policy, in_axes=(None, 0))(params, state.obs)
        state = jax.vmap(env.step)(state, action)
        ret = ret + alive * state.reward
        length = length + alive.astype(jnp.int32)
        term = jnp.maximum(term, alive * state.terminated)
        alive = alive * (1.0 - jnp.maximum(state.terminated, state.truncated))
        return (state, alive, ret, length, term), None

    zeros = jnp.zeros(num_episodes, jnp.float32)
    init = (state, jnp.ones(num_episodes, jnp.float32), zeros, jnp.zeros(num_episodes, jnp.int32), zeros)
    step_keys = jax.random.split(jax.random.fold_in(key, 1), num_steps) if stochastic else None
    if early_exit:
        def cond(c):
            t, (_, alive, *_rest) = c
            return (t < num_steps) & jnp.any(alive > 0)

        def loop_body(c):
            t, carry = c
            return t + 1, body(carry, None if step_keys is None else step_keys[t])[0]

        _, (_, _, ret, length, term) = jax.lax.while_loop(cond, loop_body, (jnp.int32(0), init))
    else:
        (_, _, ret, length, term), _ = jax.lax.scan(body, init, step_keys, length=num_steps)
    return EvalResult(ret, length, term)


def evaluate_grid(
    env: Any,
    policy: Callable[..., jax.Array],
    params: Any,
    key: jax.Array,
    perturbations: Perturbation,
    num_episodes: int,
    num_steps: int,
    stochastic: bool = False,
) -> EvalResult:
    """`evaluate` for every seed x perturbation x episode: result leaves `[S, P, E]`.

    `params` has a leading seed axis S on every leaf (a vmapped TrainState's actor parameters);
    `perturbations` has leaves `[P]` (`robustness.grid`). Pure and vmapped, so under `jit`
    the whole grid is one compiled program. The same `key` drives every cell (see module docstring).
    """
    def one(p, pert):
        return evaluate(env, policy, p, key, num_episodes, num_steps, pert, stochastic)

    return jax.vmap(jax.vmap(one, in_axes=(None, 0)), in_axes=(0, None))(params, perturbations)


_grid_jit = jax.jit(evaluate_grid, static_argnames=("env", "num_episodes", "num_steps", "stochastic"))


def _checked(policy: Callable[..., jax.Array], perturbations: Perturbation, num_episodes: int,
             num_steps: int) -> jax.tree_util.Partial:
    """Validate a grid's sizes and perturbations (a clear error instead of NaNs); the policy as a `Partial`."""
    _check_sizes(num_episodes, num_steps)
    perturbations.validate()
    return policy if isinstance(policy, jax.tree_util.Partial) else jax.tree_util.Partial(policy)


def lower_grid(env: Any, policy: Callable[..., jax.Array], params: Any, key: jax.Array, perturbations: Perturbation,
               num_episodes: int, num_steps: int, stochastic: bool = False) -> Any:
    """Trace `evaluate_grid` for these arguments: `.compile()` it, then pass it to `run_grid(compiled=...)`.

    XLA compiles outside the GIL, so several runs' grids lowered here (in one thread) and compiled
    in threads overlap (`jaxrl_cc.study.evaluation.precompile_evaluations` does, on an accelerator:
    an MJX grid compiles for about a minute).
    """
    policy = _checked(policy, perturbations, num_episodes, num_steps)
    return _grid_jit.lower(env, policy, params, key, perturbations, num_episodes, num_steps, stochastic)


def run_grid(env: Any, policy: Callable[..., jax.Array], params: Any, key: jax.Array, perturbations: Perturbation,
             num_episodes: int, num_steps: int, stochastic: bool = False, compiled: Any = None) -> EvalResult:
    """Jitted `evaluate_grid` (compiled once per env object, policy function and shapes) -> numpy [S, P, E].

    Perturbations are validated first (a clear error instead of NaNs). `policy` may be a
    `jax.tree_util.Partial` (as `policy_io` builds): its bound arguments are then traced
    leaves, so one compilation serves every run with the same network shapes. `compiled`
    (`lower_grid(...).compile()` with arguments of the same shapes) is run instead of compiling here.
    """
    policy = _checked(policy, perturbations, num_episodes, num_steps)
    if compiled is None:
        out = _grid_jit(env, policy, params, key, perturbations, num_episodes, num_steps, stochastic)
    else:
        out = compiled(policy, params, key, perturbations)
    return EvalResult(*(np.asarray(x) for x in jax.device_get(out)))


def summarize(result: EvalResult) -> dict[str, np.ndarray]:
    """Per-cell statistics over the episode axis (the last): mean/std of return (std with ddof 0,
    over episodes), mean length, fraction of episodes that terminated (fell). Shapes `result.returns.shape[:-1]`."""
    returns = np.asarray(result.returns, np.float64)
    return {
        "mean_return": returns.mean(-1),
        "std_return": returns.std(-1),
        "mean_length": np.asarray(result.lengths, np.float64).mean(-1),
        "fall_rate": np.asarray(result.terminated, np.float64).mean(-1),
    }
