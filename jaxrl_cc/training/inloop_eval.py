"""Evaluation inside the training loop: deterministic episodes stepped as extra rows of the
training environments' batched step, so that evaluating does not stop training.

A separate evaluation (`jaxrl_cc.training.evaluate.evaluate`) steps E = `num_eval_episodes` environments
for `eval_steps` sequential steps while training waits; on a GPU that is latency-bound (about
10 to 15 s for 10 Walker2d episodes of 1,000 steps). Here the E evaluation environments are
appended to the batch of the step the training loop takes anyway (`merged_step`), where, at
training batch sizes, a few more rows cost next to nothing.

Cohorts. An episode takes `eval_steps` env steps, and one evaluation period (a chunk) steps the
environments `L` times, so `K = num_cohorts(eval_steps, L)` cohorts of E episodes are in flight:

* at the start of chunk c (`start`), slot `c % K` begins E fresh episodes with a snapshot of the
  actor parameters of that moment (training goes on with its own copy);
* every env step of the chunk steps all K x E episodes (`actions`, `merged_step`, `record`);
* at the end of chunk c, the cohort begun at the start of chunk c - K + 1 has taken K * L >=
  `eval_steps` steps; `result` returns its statistics, with the training env steps at which its
  parameters were taken, and `eval_valid` = 1 (0, and NaN statistics, while the first cohort is
  still running).

The statistics are those of `evaluate` with the same reset keys: the deterministic policy, fixed
episodes of `eval_steps` steps with a done mask (rewards count up to and including the step that
terminated or truncated an episode). The rows pass through the training envs' `AutoReset` step;
what it does after an episode has ended is masked out.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from jaxrl_cc.envs.wrappers import AutoReset, AutoResetState
from jaxrl_cc.envs import _mjx, perturb


def num_cohorts(eval_steps: int, steps_per_chunk: int) -> int:
    """Cohorts in flight when an episode takes `eval_steps` env steps and a chunk `steps_per_chunk`."""
    return max(1, math.ceil(eval_steps / steps_per_chunk))


@struct.dataclass
class Cohorts:
    """K cohorts of E evaluation episodes (leading axes [K, E] unless noted)."""

    env_state: AutoResetState
    params: Any  # actor parameters, leaves [K, ...]: each cohort's snapshot
    alive: jax.Array  # float32: the episode has not ended
    ret: jax.Array  # float32 undiscounted return so far
    length: jax.Array  # int32 steps counted
    term: jax.Array  # float32: ended by termination
    steps: jax.Array  # [K] int32 env steps the cohort has taken
    params_env_steps: jax.Array  # [K] int32 training env steps when its parameters were taken
    started: jax.Array  # int32 [] cohorts started so far


def _episodes(wrapped: AutoReset, keys: jax.Array, like: AutoResetState) -> AutoResetState:
    """E episodes reset as `evaluate` resets them (`env.reset(keys[i])`), with the perturbation
    structure of the training envs' state `like` (the nominal one, `wrapped.nominal()`, where they
    carry any: a randomized run's evaluation stays nominal)."""
    env, n = wrapped.env, keys.shape[0]
    if like.env_state.perturbation is None:
        es = jax.vmap(env.reset)(keys)
    else:
        es = jax.vmap(env.reset)(keys, perturb.batch(wrapped.nominal(), n))
    return jax.vmap(AutoReset.start)(es, jax.vmap(lambda k: jax.random.fold_in(k, 1))(keys))


def init(wrapped: AutoReset, actor_params: Any, like: AutoResetState, num_cohorts: int, num_episodes: int) -> Cohorts:
    """K idle cohorts (nothing counts until `start`)."""
    K, E = num_cohorts, num_episodes
    one = _episodes(wrapped, jax.random.split(jax.random.PRNGKey(0), E), like)
    stack = lambda x: jnp.broadcast_to(x, (K,) + jnp.shape(x))  # noqa: E731
    zeros = jnp.zeros((K, E), jnp.float32)
    return Cohorts(_mjx.batch_map(stack, one), jax.tree.map(stack, actor_params), zeros, zeros,
                   jnp.zeros((K, E), jnp.int32), zeros, jnp.zeros(K, jnp.int32), jnp.zeros(K, jnp.int32),
                   jnp.int32(0))


def start(c: Cohorts, wrapped: AutoReset, actor_params: Any, key: jax.Array, env_steps: jax.Array,
          like: AutoResetState) -> Cohorts:
    """Begin the next cohort: E episodes reset with `jax.random.split(key, E)` (as `evaluate`),
    the deterministic policy of `actor_params`, taken at `env_steps` training env steps."""
    K, E = c.alive.shape
    slot = c.started % K
    fresh = _episodes(wrapped, jax.random.split(key, E), like)

    def put(full, new):
        return full.at[slot].set(new)

    return c.replace(env_state=_mjx.batch_map(put, c.env_state, fresh), params=jax.tree.map(put, c.params, actor_params),
                     alive=put(c.alive, 1.0), ret=put(c.ret, 0.0), length=put(c.length, 0), term=put(c.term, 0.0),
                     steps=put(c.steps, 0), params_env_steps=put(c.params_env_steps, env_steps), started=c.started + 1)


def actions(c: Cohorts, act: Callable[[Any, jax.Array], jax.Array]) -> jax.Array:
    """`act(params, obs [E, obs_dim]) -> [E, act_dim]` of every cohort's own parameters: [K * E, act_dim]."""
    a = jax.vmap(act)(c.params, c.env_state.obs)
    return a.reshape((-1,) + a.shape[2:])


def merged_step(step: Callable, train_state: AutoResetState, train_action: jax.Array, c: Cohorts,
                eval_action: jax.Array) -> tuple[AutoResetState, AutoResetState]:
    """One `jax.vmap(step)` over the B training rows and the K * E evaluation rows:
    (training envs' new state [B], evaluation envs' new state [K, E])."""
    K, E = c.alive.shape
    B = train_action.shape[0]
    # (MuJoCo Warp's shared contact buffers: the training state's, then the merged step's for both)
    flat = _mjx.batch_map(lambda x: x.reshape((K * E,) + x.shape[2:]), c.env_state)
    both = _mjx.batch_map(lambda a, b: jnp.concatenate([a, b]), train_state, flat)
    out = jax.vmap(step)(both, jnp.concatenate([train_action, eval_action]))
    return (_mjx.batch_map(lambda x: x[:B], out),
            _mjx.batch_map(lambda x: x[B:].reshape((K, E) + x.shape[1:]), out))


def record(c: Cohorts, stepped: AutoResetState, eval_steps: int) -> Cohorts:
    """Count one step of every cohort: a living episode's reward, until `eval_steps` steps."""
    counting = c.alive * (c.steps < eval_steps)[:, None]
    done = jnp.maximum(stepped.terminated, stepped.truncated)
    return c.replace(env_state=stepped, ret=c.ret + counting * stepped.reward,
                     length=c.length + counting.astype(jnp.int32), term=jnp.maximum(c.term, counting * stepped.terminated),
                     alive=c.alive * (1.0 - counting * done), steps=c.steps + 1)


def result(c: Cohorts, eval_steps: int) -> dict[str, jax.Array]:
    """The statistics of the cohort that completes at the end of this chunk (module docstring):
    scalars `eval_return` (mean over its E episodes), `eval_return_std`, `eval_length`,
    `eval_params_env_steps` and `eval_valid`."""
    K = c.alive.shape[0]
    slot = (c.started - K) % K
    valid = (c.started >= K) & (c.steps[slot] >= eval_steps)
    ret = c.ret[slot]

    def masked(x):  # NaN until a cohort has completed
        return jnp.where(valid, x, jnp.nan)

    return {"eval_return": masked(jnp.mean(ret)), "eval_return_std": masked(jnp.std(ret)),
            "eval_length": masked(jnp.mean(c.length[slot].astype(jnp.float32))),
            "eval_params_env_steps": c.params_env_steps[slot], "eval_valid": valid.astype(jnp.float32)}
