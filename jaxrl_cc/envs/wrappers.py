"""Training wrappers: auto-reset that keeps the final observation, and episode statistics.

`AutoReset(env)` has the same `reset(key, perturbation)` / `step(state, action)` shape as
the environment, for one environment (vmap for batches). When a step ends an episode
(terminated or truncated), the returned state already holds a fresh episode, while

* `final_obs` is the last observation of the ended episode (what a truncated
  transition must bootstrap from), and `obs` is the first observation of the new one;
* `reward`, `terminated`, `truncated` are those of the step just taken;
* `episode_done` is 1 and `last_return` / `last_length` hold that episode's statistics.

The perturbation of an environment is kept across its resets, unless the wrapper randomizes:
`AutoReset(env, sampler)` (`jaxrl_cc.envs.randomize`) draws a fresh one at every reset, the first
included, from a key folded from the reset key (`DRAW_STREAM`), so the reset keys themselves, and
every other random stream, are those of the wrapper without randomization.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxrl_cc.envs import _mjx, perturb, randomize
from jaxrl_cc.envs.base import Env, EnvState
from jaxrl_cc.envs.perturb import Perturbation

DRAW_STREAM = 0x5A
"""A reset with key k draws its perturbation with `fold_in(k, DRAW_STREAM)`."""


@struct.dataclass
class AutoResetState:
    env_state: EnvState  # the live episode (fresh after an auto-reset)
    obs: jax.Array  # [obs_dim] observation to act on next
    final_obs: jax.Array  # [obs_dim] observation reached by the last step (before any reset)
    reward: jax.Array  # [] reward of the last step
    terminated: jax.Array  # [] float32 of the last step
    truncated: jax.Array  # [] float32 of the last step
    episode_done: jax.Array  # [] float32: the last step ended an episode
    episode_return: jax.Array  # [] running return of the live episode
    episode_length: jax.Array  # [] int32 running length of the live episode
    last_return: jax.Array  # [] return of the most recently finished episode (NaN before the first)
    last_length: jax.Array  # [] int32 length of the most recently finished episode (0 before the first)
    nonfinite: jax.Array  # [] float32: the last step hit a non-finite physics state
    key: jax.Array


class AutoReset:
    """Wrap an `Env` so that ended episodes restart inside `step` (see module docstring); with `randomization`
    (a `randomize.Sampler`), every reset draws the environment's perturbation from it."""

    def __init__(self, env: Env, randomization: randomize.Sampler | None = None):
        self.env = env
        self.randomization = randomization
        self.observation_size = env.observation_size
        self.action_size = env.action_size

    def _draw(self, reset_key: jax.Array) -> Perturbation:
        return randomize.draw(self.randomization, jax.random.fold_in(reset_key, DRAW_STREAM))

    def nominal(self) -> Perturbation:
        """The nominal perturbation with the structure of the ones this wrapper's resets give (the neutral one
        without randomization)."""
        return perturb.neutral() if self.randomization is None else self.randomization.nominal

    def reset(self, key: jax.Array, perturbation: Perturbation | None = None) -> AutoResetState:
        """A new episode; with randomization and no `perturbation` given, under a freshly drawn one."""
        k_env, key = jax.random.split(key)
        if perturbation is None and self.randomization is not None:
            perturbation = self._draw(k_env)
        return self.start(self.env.reset(k_env, perturbation), key)

    @staticmethod
    def start(es: EnvState, key: jax.Array) -> AutoResetState:
        """The wrapper's state for an episode that starts at `es`; `key` drives its later resets."""
        zero = jnp.float32(0.0)
        return AutoResetState(
            env_state=es,
            obs=es.obs,
            final_obs=es.obs,
            reward=zero,
            terminated=zero,
            truncated=zero,
            episode_done=zero,
            episode_return=zero,
            episode_length=jnp.int32(0),
            last_return=jnp.float32(jnp.nan),
            last_length=jnp.int32(0),
            nonfinite=zero,
            key=key,
        )

    def step(self, state: AutoResetState, action: jax.Array) -> AutoResetState:
        key, k_reset = jax.random.split(state.key)
        stepped = self.env.step(state.env_state, action)
        done = jnp.maximum(stepped.terminated, stepped.truncated)
        pert = stepped.perturbation if self.randomization is None else self._draw(k_reset)
        fresh = self.env.reset(k_reset, pert)
        live = _mjx.select(done > 0, fresh, stepped)  # MuJoCo Warp's shared contact buffers: stepped's
        ep_return = state.episode_return + stepped.reward
        ep_length = state.episode_length + 1
        return AutoResetState(
            env_state=live,
            obs=live.obs,
            final_obs=stepped.obs,
            reward=stepped.reward,
            terminated=stepped.terminated,
            truncated=stepped.truncated,
            episode_done=done,
            episode_return=jnp.where(done > 0, 0.0, ep_return),
            episode_length=jnp.where(done > 0, 0, ep_length).astype(jnp.int32),
            last_return=jnp.where(done > 0, ep_return, state.last_return),
            last_length=jnp.where(done > 0, ep_length, state.last_length).astype(jnp.int32),
            nonfinite=stepped.info["nonfinite"],
            key=key,
        )
