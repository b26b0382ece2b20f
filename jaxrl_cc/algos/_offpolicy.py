"""What the off-policy agents (SAC, TD3/DDPG) share: the fresh actor-critic part of their `State`."""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from jaxrl_cc.networks import init_actor_critic


def fresh_actor_critic(
    actor: nn.Module, critic: nn.Module, key: jax.Array, obs_dim: int, act_dim: int, actor_lr: Any, critic_lr: Any
) -> dict[str, Any]:
    """The `State` fields SAC and TD3 share, fresh, by name (for `State(**fields, ...)`).

    `actor_params` and `critic_params` from `init_actor_critic` (`key` split once), target critics
    equal to the critics, the Adam states `actor_opt_state` and `critic_opt_state`, and `step` 0
    (int32 []). Adam's state does not depend on the learning rate, so the rates may be traced leaves.
    """
    actor_params, critic_params = init_actor_critic(actor, critic, key, obs_dim, act_dim)
    return {
        "actor_params": actor_params,
        "critic_params": critic_params,
        "target_critic_params": critic_params,
        "actor_opt_state": optax.adam(actor_lr).init(actor_params),
        "critic_opt_state": optax.adam(critic_lr).init(critic_params),
        "step": jnp.int32(0),
    }
