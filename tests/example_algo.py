"""An algorithm added through the registry, as docs/algorithms.md describes: deterministic policy
gradient with one critic and no target networks (DDPG without its target networks, Silver et al. 2014,
"Deterministic Policy Gradient Algorithms", Eq. 7).

This module is the whole algorithm; `tests/test_registries.py` registers it with one line and
trains it with the runner, as any user's module would be.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from jaxrl_cc.algos.buffer import Transition
from jaxrl_cc.algos.networks import DeterministicActor, QEnsemble


@struct.dataclass
class Config:
    lr: float = 1e-3
    gamma: float = 0.9
    noise: float = 0.2
    hidden_sizes: tuple[int, ...] = struct.field(pytree_node=False, default=(32, 32))

    def validate(self) -> Config:
        if not isinstance(self.hidden_sizes, tuple) or not self.hidden_sizes:
            raise ValueError(f"Config.hidden_sizes={self.hidden_sizes!r} is invalid: a non-empty tuple of ints")
        return self


@struct.dataclass
class State:
    actor_params: Any
    critic_params: Any  # one critic: leaves [1, ...]
    actor_opt_state: optax.OptState
    critic_opt_state: optax.OptState
    step: jax.Array  # int32 [], updates done


def init(key: jax.Array, config: Config, obs_dim: int, act_dim: int) -> State:
    k_actor, k_critic = jax.random.split(key)
    obs, action = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
    actor = DeterministicActor(config.hidden_sizes, act_dim).init(k_actor, obs)
    critic = QEnsemble(config.hidden_sizes, 1).init(k_critic, obs, action)
    return State(actor, critic, optax.adam(config.lr).init(actor), optax.adam(config.lr).init(critic), jnp.int32(0))


def critic_loss(critic_params: Any, state: State, batch: Transition, key: jax.Array, config: Config):
    """mean_B (Q(s, a) - y)^2 with y = r + gamma (1 - terminated) Q(s', mu(s')) (no gradient through y)."""
    next_action = act(state.actor_params, batch.next_obs, key, config, True)
    next_q = QEnsemble(config.hidden_sizes, 1).apply(critic_params, batch.next_obs, next_action)[0]
    y = jax.lax.stop_gradient(batch.reward + config.gamma * (1.0 - batch.terminated) * next_q)
    q = QEnsemble(config.hidden_sizes, 1).apply(critic_params, batch.obs, batch.action)[0]
    loss = jnp.mean((q - y) ** 2)
    return loss, {"critic_loss": loss}


def actor_loss(actor_params: Any, state: State, batch: Transition, key: jax.Array, config: Config):
    """-mean_B Q(s, mu(s)) (the deterministic policy gradient)."""
    action = act(actor_params, batch.obs, key, config, True)
    loss = -jnp.mean(QEnsemble(config.hidden_sizes, 1).apply(state.critic_params, batch.obs, action)[0])
    return loss, {"actor_loss": loss}


def update(state: State, batch: Transition, key: jax.Array, config: Config):
    k_critic, k_actor = jax.random.split(key)
    g_critic, m_critic = jax.grad(critic_loss, has_aux=True)(state.critic_params, state, batch, k_critic, config)
    u, critic_opt = optax.adam(config.lr).update(g_critic, state.critic_opt_state)
    state = state.replace(critic_params=optax.apply_updates(state.critic_params, u), critic_opt_state=critic_opt)
    g_actor, m_actor = jax.grad(actor_loss, has_aux=True)(state.actor_params, state, batch, k_actor, config)
    u, actor_opt = optax.adam(config.lr).update(g_actor, state.actor_opt_state)
    state = state.replace(actor_params=optax.apply_updates(state.actor_params, u), actor_opt_state=actor_opt,
                          step=state.step + 1)
    return state, {**m_critic, **m_actor}


def act(actor_params: Any, obs: jax.Array, key: jax.Array, config: Config, deterministic: bool) -> jax.Array:
    action = DeterministicActor(config.hidden_sizes, DeterministicActor.action_size(actor_params)).apply(actor_params, obs)
    if deterministic:
        return action
    return jnp.clip(action + config.noise * jax.random.normal(key, action.shape), -1.0, 1.0)
