"""What the off-policy agents (SAC, TD3/DDPG) share: the switches of their `Config` beyond the papers'
(`Switches`), the fresh actor-critic part of their `State`, the optimizer, and the observation
normalization carried in the actor's parameters."""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from jaxrl_cc.algos import normalize
from jaxrl_cc.algos._validate import check_n_step, check_networks, check_numeric, check_support
from jaxrl_cc.algos.networks import init_actor_critic


@struct.dataclass
class Switches:
    """The fields of `td3.Config` and `sac.Config` beyond their papers', each off by default (docs/algorithms.md).

    Numeric fields are pytree leaves (vmappable, sweepable); the others are static (each value is
    another compiled program).
    """

    weight_decay: float = 0.0  # AdamW's decoupled weight decay of actor and critics; 0 is Adam
    v_min: float = -10.0  # categorical critic: the lowest atom (with num_atoms >= 2)
    v_max: float = 10.0  # categorical critic: the highest atom
    hidden_sizes: tuple[int, ...] = struct.field(pytree_node=False, default=(256, 256))
    num_atoms: int = struct.field(pytree_node=False, default=0)  # 0: scalar critics; N >= 2: categorical (C51)
    critic_hidden_sizes: tuple[int, ...] | None = struct.field(pytree_node=False, default=None)  # None: hidden_sizes
    layer_norm: bool = struct.field(pytree_node=False, default=False)  # LayerNorm in every hidden layer
    n_step: int = struct.field(pytree_node=False, default=1)  # returns over n steps (jaxrl_cc.algos.buffer.n_step_transition)
    bf16: bool = struct.field(pytree_node=False, default=False)  # bf16 matrix products, float32 master weights
    normalize_obs: bool = struct.field(pytree_node=False, default=False)  # running mean/var of observations

    def check_switches(self) -> None:
        """Raise ValueError naming the first invalid one of these fields, its value and what is allowed."""
        check_numeric(self, {"weight_decay": (lambda v: v >= 0, ">= 0"), "v_min": (np.isfinite, "a finite number"),
                             "v_max": (np.isfinite, "a finite number")})
        check_networks(self)
        check_support(self)
        check_n_step(self)
        for name in ("bf16", "normalize_obs"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"Config.{name}={getattr(self, name)!r} is not allowed: must be a bool")


def fresh_actor_critic(
    actor: nn.Module, critic: nn.Module, key: jax.Array, obs_dim: int, act_dim: int, actor_lr: Any, critic_lr: Any
) -> dict[str, Any]:
    """The `State` fields SAC and TD3 share, fresh, by name (for `State(**fields, ...)`).

    `actor_params` and `critic_params` from `init_actor_critic` (`key` split once), target critics
    equal to the critics, the Adam states `actor_opt_state` and `critic_opt_state`, and `step` 0
    (int32 []). The optimizer's state does not depend on the learning rate or the weight decay, so
    they may be traced leaves.
    """
    actor_params, critic_params = init_actor_critic(actor, critic, key, obs_dim, act_dim)
    return {
        "actor_params": actor_params,
        "critic_params": critic_params,
        "target_critic_params": critic_params,
        "actor_opt_state": optimizer(actor_lr, 0.0).init(actor_params),
        "critic_opt_state": optimizer(critic_lr, 0.0).init(critic_params),
        "step": jnp.int32(0),
    }


def net(actor_params: Any) -> dict:
    """The actor network's own variables `{"params": ...}` (without the observation statistics)."""
    return {"params": actor_params["params"]}


def with_obs_norm(actor_params: Any, config: Any, obs_dim: int) -> Any:
    """With `config.normalize_obs`, the actor's parameters carry the running observation statistics
    (`"obs_norm"`, `jaxrl_cc.algos.normalize.RunningStats`), so that `act` and every policy export use them."""
    return {**actor_params, "obs_norm": normalize.init(obs_dim)} if config.normalize_obs else actor_params


def observe(actor_params: Any, obs: jax.Array, config: Any) -> jax.Array:
    """`obs [..., obs_dim]` as the networks see it: normalized by the actor's statistics with `normalize_obs`."""
    return normalize.normalize(actor_params["obs_norm"], obs) if config.normalize_obs else obs


def normalize_batch(state: Any, batch: Any, config: Any) -> tuple[Any, Any]:
    """With `normalize_obs`: merge `batch.obs [B, obs_dim]` into the running statistics, then normalize the
    batch's `obs` and `next_obs` with them (clip 10, `jaxrl_cc.algos.normalize`); otherwise both unchanged.

    The statistics follow the minibatches the critics learn from (the replay distribution) rather
    than the newest observations alone; each row drawn counts once per draw.
    """
    if not config.normalize_obs:
        return state, batch
    stats = normalize.update(state.actor_params["obs_norm"], batch.obs)
    batch = batch._replace(obs=normalize.normalize(stats, batch.obs), next_obs=normalize.normalize(stats, batch.next_obs))
    return state.replace(actor_params={**state.actor_params, "obs_norm": stats}), batch


def actor_step(actor_params: Any, grads: Any, opt_state: optax.OptState, lr: Any, weight_decay: Any,
               b1: Any = 0.9) -> tuple[Any, Any]:
    """`optimizer_step` on the actor network's variables (`net`); the observation statistics ride along."""
    new_net, opt_state = optimizer_step(net(actor_params), grads, opt_state, lr, weight_decay, b1)
    return {**actor_params, **new_net}, opt_state


def compute_dtype(config: Any) -> Any:
    """The networks' compute dtype: bfloat16 with `config.bf16` (float32 master weights), else None (float32)."""
    return jnp.bfloat16 if config.bf16 else None


def bootstrap_discount(batch: Any, config: Any) -> jax.Array:
    """The factor `[B]` of the bootstrap value in the critic target: `batch.discount` for n-step transitions
    (`jaxrl_cc.algos.buffer.n_step_transition`: gamma^m (1 - terminated)), else gamma * (1 - terminated)."""
    if batch.discount is not None:
        return batch.discount
    return config.gamma * (1.0 - batch.terminated)


def optimizer(lr: Any, weight_decay: Any, b1: Any = 0.9) -> optax.GradientTransformation:
    """Adam with decoupled weight decay (AdamW: Loshchilov & Hutter 2019, arXiv:1711.05101):
    p <- p - lr * (adam_direction + weight_decay * p), on every parameter. `weight_decay=0` is Adam
    (the decay adds no state, so the state is Adam's whatever the decay). `b1` is Adam's first-moment
    decay (CrossQ's 0.5); the state does not depend on it either."""
    return optax.adamw(lr, b1=b1, weight_decay=weight_decay)


def optimizer_step(params: Any, grads: Any, opt_state: optax.OptState, lr: Any, weight_decay: Any,
                   b1: Any = 0.9) -> tuple[Any, Any]:
    """One `optimizer(lr, weight_decay, b1)` step: `(new_params, new_opt_state)`."""
    updates, opt_state = optimizer(lr, weight_decay, b1).update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state


def every(period: int, step: jax.Array, fn: Any, state: Any) -> tuple[Any, dict]:
    """`fn(state) -> (state, metrics)` when `step % period == 0`, else `(state, zeros like fn's metrics)`.

    A `jax.lax.cond`, so the skipped branch computes nothing (while `step` is unbatched under vmap:
    `jaxrl_cc.training.train.state_axes`). The delayed actor updates of TD3 and SAC (`policy_delay`).
    """
    def skip(state: Any) -> tuple[Any, dict]:
        shapes = jax.eval_shape(fn, state)[1]
        return state, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)

    return jax.lax.cond(step % period == 0, fn, skip, state)
