"""TD3 (Fujimoto, van Hoof & Meger 2018, "Addressing Function Approximation Error in
Actor-Critic Methods") as pure functions; DDPG is TD3 with its three fixes switched off.

The three fixes, each a `Config` field:
  1. clipped double-Q learning (Eq. 10): `twin_critics=True` bootstraps from the minimum of
     two target critics; `False` keeps ONE critic (`QEnsemble(num_critics=1)`).
  2. delayed policy updates (Section 5.2): the actor and both target networks are updated
     once every `policy_delay` critic updates; `1` updates them every step.
  3. target policy smoothing (Eq. 15): clipped Gaussian noise on the target action;
     `target_noise=0` switches it off.
`ddpg_config()` turns all three off ("OurDDPG" of the paper: Adam, tau=0.005, no delay).

A categorical critic (C51, Bellemare et al. 2017; FastTD3, Seo et al. 2025) replaces the scalar
one with `num_atoms` N >= 2: logits over N atoms from `v_min` to `v_max`, trained with the cross
entropy to the projected target distribution (`distributional_target`); Q is the distribution's
mean. `num_atoms=0` (the default) keeps the scalar critic of the paper.

Shapes: `batch` is a `jaxrl_cc.algos.buffer.Transition` with `obs [B, obs_dim]`,
`action [B, act_dim]`, `reward [B]`, `next_obs [B, obs_dim]`, `terminated [B]`, `truncated [B]`.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from jaxrl_cc.algos import distributional
from jaxrl_cc.algos._offpolicy import (Switches, actor_step, bootstrap_discount, compute_dtype, fresh_actor_critic,
                                       every, net, normalize_batch, observe, optimizer_step, with_obs_norm)
from jaxrl_cc.algos._validate import check_numeric, is_int
from jaxrl_cc.algos.buffer import Transition
from jaxrl_cc.algos.networks import DeterministicActor, QEnsemble

Params = Any
Metrics = dict[str, jax.Array]


@struct.dataclass
class Config(Switches):
    """TD3 hyperparameters; numeric fields are pytree leaves, so `jax.vmap` can sweep them. The switches
    beyond the paper (categorical critics, widths, LayerNorm, n-step, bf16, observation normalization,
    weight decay) are `_offpolicy.Switches`'; `per_env_noise` is TD3's own."""

    actor_lr: float = 3e-4  # Adam step size of the actor
    critic_lr: float = 3e-4  # Adam step size of the critics
    gamma: float = 0.99  # discount
    tau: float = 0.005  # Polyak step: target <- tau * online + (1 - tau) * target
    exploration_noise: float = 0.1  # std of Gaussian noise on the acting policy (the highest, with per_env_noise)
    exploration_noise_min: float = 0.001  # with per_env_noise: the lowest std of the envs' spread
    target_noise: float = 0.2  # std of target policy smoothing noise (fix 3); 0 switches it off
    target_noise_clip: float = 0.5  # smoothing noise is clipped to [-c, c]
    reward_scale: float = 1.0  # rewards are multiplied by this in the critic target
    twin_critics: bool = struct.field(pytree_node=False, default=True)  # fix 1: clipped double-Q
    policy_delay: int = struct.field(pytree_node=False, default=2)  # fix 2: 1 = update actor every step
    per_env_noise: bool = struct.field(pytree_node=False, default=False)  # FastTD3's spread of noise scales

    def validate(self) -> Config:
        """Raise `ValueError` naming the field, its value and what is allowed; return `self` if all are valid.

        Numeric fields are checked only when concrete (a traced, e.g. vmapped, value is skipped);
        a concrete array (a sweep over seeds) must be valid in every entry.
        """
        check_numeric(self, _ALLOWED)
        self.check_switches()
        for name in ("twin_critics", "per_env_noise"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"Config.{name}={getattr(self, name)!r} is not allowed: must be a bool")
        lo, hi = self.exploration_noise_min, self.exploration_noise
        if self.per_env_noise and not any(isinstance(v, jax.core.Tracer) for v in (lo, hi)):
            if not np.all(np.asarray(lo) <= np.asarray(hi)):
                raise ValueError(f"Config.exploration_noise_min={lo!r} is invalid with per_env_noise: must be "
                                 f"<= exploration_noise={hi!r}")
        delay = self.policy_delay
        if not (is_int(delay) and delay >= 1):
            raise ValueError(f"Config.policy_delay={delay!r} is not allowed: must be an int >= 1")
        return self


def ddpg_config(**overrides: Any) -> Config:
    """DDPG: TD3 with one critic, no policy delay and no target smoothing; `overrides` win."""
    return Config(**{"twin_critics": False, "policy_delay": 1, "target_noise": 0.0, **overrides})


_ALLOWED = {
    "actor_lr": (lambda v: v > 0, "> 0"),
    "critic_lr": (lambda v: v > 0, "> 0"),
    "gamma": (lambda v: (v >= 0) & (v < 1), "in [0, 1)"),
    "tau": (lambda v: (v > 0) & (v <= 1), "in (0, 1]"),
    "exploration_noise": (lambda v: v >= 0, ">= 0"),
    "exploration_noise_min": (lambda v: v >= 0, ">= 0"),
    "target_noise": (lambda v: v >= 0, ">= 0"),
    "target_noise_clip": (lambda v: v >= 0, ">= 0"),
    "reward_scale": (lambda v: v > 0, "> 0"),
}


@struct.dataclass
class State:
    actor_params: Params
    critic_params: Params  # leading axis num_critics (2 for TD3, 1 for DDPG) on every leaf
    target_actor_params: Params
    target_critic_params: Params
    actor_opt_state: optax.OptState
    critic_opt_state: optax.OptState
    step: jax.Array  # int32 [], number of critic updates done


def _actor(config: Config, act_dim: int) -> DeterministicActor:
    return DeterministicActor(config.hidden_sizes, act_dim, layer_norm=config.layer_norm, dtype=compute_dtype(config))


def _critic(config: Config) -> QEnsemble:
    return QEnsemble(config.critic_hidden_sizes or config.hidden_sizes, num_critics=2 if config.twin_critics else 1,
                     layer_norm=config.layer_norm, num_outputs=max(1, config.num_atoms), dtype=compute_dtype(config))


def _q_values(critic_out: jax.Array, config: Config) -> jax.Array:
    """Q [num_critics, B] from the critic's output: itself, or the mean of each categorical distribution."""
    if not config.num_atoms:
        return critic_out
    return distributional.mean(critic_out, distributional.support(config.num_atoms, config.v_min, config.v_max))


def init(key: jax.Array, config: Config, obs_dim: int, act_dim: int) -> State:
    """Fresh actor and critics, targets equal to them, Adam states and `step = 0`."""
    config.validate()
    shared = fresh_actor_critic(_actor(config, act_dim), _critic(config), key, obs_dim, act_dim,
                                config.actor_lr, config.critic_lr)
    shared["actor_params"] = with_obs_norm(shared["actor_params"], config, obs_dim)
    return State(**shared, target_actor_params=net(shared["actor_params"]))


def critic_target(state: State, batch: Transition, key: jax.Array, config: Config) -> jax.Array:
    """Bootstrapped target `y [B]` (Algorithm 1, Eqs. 10 and 15).

        a' = clip(mu_targ(s') + clip(eps, -c, c), -1, 1),   eps = target_noise * N(0, I) drawn
             as `target_noise * jax.random.normal(key, action.shape)`
        y  = reward_scale * r + gamma * (1 - terminated) * min_i Qtarg_i(s', a')

    With one critic the minimum is over one. A truncated transition still bootstraps from
    its final `next_obs`; only `terminated` stops bootstrapping. An n-step batch (`batch.discount`
    set, `jaxrl_cc.algos.buffer.n_step_transition`) replaces gamma * (1 - terminated) by its gamma^m (1 - terminated).
    """
    next_q = _critic(config).apply(state.target_critic_params, batch.next_obs,
                                   _smoothed_target_action(state, batch, key, config)).min(axis=0)
    return config.reward_scale * batch.reward + bootstrap_discount(batch, config) * next_q


def _smoothed_target_action(state: State, batch: Transition, key: jax.Array, config: Config) -> jax.Array:
    """a' [B, act_dim] = clip(mu_targ(s') + clip(target_noise * N(0, I), -c, c), -1, 1) (Eq. 15)."""
    next_action = _actor(config, batch.action.shape[-1]).apply(state.target_actor_params, batch.next_obs)
    eps = config.target_noise * jax.random.normal(key, next_action.shape, next_action.dtype)
    eps = jnp.clip(eps, -config.target_noise_clip, config.target_noise_clip)
    return jnp.clip(next_action + eps, -1.0, 1.0)


def distributional_target(state: State, batch: Transition, key: jax.Array, config: Config) -> jax.Array:
    """The categorical critic's target distribution `[B, num_atoms]` (C51's Phi T z, FastTD3's clipped double Q).

    With a' as in `critic_target`, each target critic gives a distribution over the atoms z at
    (s', a'); per sample the one with the lower mean is kept (clipped double Q over the
    distributions), its atoms moved to reward_scale * r + gamma * (1 - terminated) * z and
    projected back onto z (`distributional.project`). Only `terminated` stops bootstrapping.
    """
    logits = _critic(config).apply(state.target_critic_params, batch.next_obs,
                                   _smoothed_target_action(state, batch, key, config))  # [C, B, N]
    z = distributional.support(config.num_atoms, config.v_min, config.v_max)
    discount = bootstrap_discount(batch, config)
    return distributional.project(distributional.lower_mean_probs(logits, z), config.reward_scale * batch.reward,
                                  discount, z)


def critic_loss(
    critic_params: Params, state: State, batch: Transition, key: jax.Array, config: Config
) -> tuple[jax.Array, Metrics]:
    """Sum over critics of the mean squared error to `critic_target` (`key` is its smoothing noise),
    or with a categorical critic of the mean cross entropy to `distributional_target`.

    The target uses only target networks, so no gradient flows into it.
    """
    out = _critic(config).apply(critic_params, batch.obs, batch.action)  # [num_critics, B] or [num_critics, B, N]
    if config.num_atoms:
        target = distributional_target(state, batch, key, config)  # [B, N]
        loss = jnp.sum(jnp.mean(distributional.cross_entropy(out, target), axis=-1))
        z = distributional.support(config.num_atoms, config.v_min, config.v_max)
        return loss, {"critic_loss": loss, "q": jnp.mean(_q_values(out, config)), "target_q": jnp.mean(target @ z)}
    y = critic_target(state, batch, key, config)
    loss = jnp.sum(jnp.mean((out - y) ** 2, axis=-1))
    return loss, {"critic_loss": loss, "q": jnp.mean(out), "target_q": jnp.mean(y)}


def actor_loss(
    actor_params: Params, state: State, batch: Transition, key: jax.Array, config: Config
) -> tuple[jax.Array, Metrics]:
    """Deterministic policy gradient loss `-mean_B Q_1(s, mu(s))` through the FIRST critic (Eq. 1).

    `actor_params` are the network's variables (`_offpolicy.net`) and `batch` is as the networks see
    it (normalized by `update` with `normalize_obs`).

    The policy is deterministic, so `key` is not used: it is there so that every algorithm's
    losses take `(params, state, batch, key, config)` in the same order.
    """
    action = _actor(config, batch.action.shape[-1]).apply(actor_params, batch.obs)
    q1 = _q_values(_critic(config).apply(state.critic_params, batch.obs, action), config)[0]
    loss = -jnp.mean(q1)
    return loss, {"actor_loss": loss}


def _actor_and_target_step(state: State, batch: Transition, key: jax.Array, config: Config) -> tuple[State, Metrics]:
    """One actor Adam(W) step on `actor_loss`, then Polyak updates of both target networks."""
    grads, metrics = jax.grad(actor_loss, has_aux=True)(net(state.actor_params), state, batch, key, config)
    actor_params, actor_opt_state = actor_step(state.actor_params, grads, state.actor_opt_state, config.actor_lr,
                                               config.weight_decay)
    state = state.replace(
        actor_params=actor_params,
        actor_opt_state=actor_opt_state,
        target_actor_params=optax.incremental_update(net(actor_params), state.target_actor_params, config.tau),
        target_critic_params=optax.incremental_update(state.critic_params, state.target_critic_params, config.tau),
    )
    return state, metrics


def update(state: State, batch: Transition, key: jax.Array, config: Config) -> tuple[State, Metrics]:
    """One critic step; every `policy_delay`-th call also one actor step and the target updates.

    The actor step and both Polyak updates run when `(state.step + 1) % policy_delay == 0`,
    i.e. after critic updates number policy_delay, 2 * policy_delay, ... (Algorithm 1). They
    use the freshly updated critic. A `jax.lax.cond` keeps the actor gradient from being
    computed on the other steps; then `actor_loss` is reported as 0 and `actor_updated` as 0,
    so average `actor_loss` weighted by `actor_updated`.

    Under `jax.vmap` over seeds the step counter must stay unbatched for the cond to stay a
    real cond: vmapping a whole training run (init + updates in one function) does that,
    since `step` starts as a constant and is only incremented. If the predicate were batched
    (e.g. a state from a plain `jax.vmap(init)`, whose `step` is broadcast to `[num_seeds]`),
    vmap would turn the cond into a select that computes both branches every step; map such
    a state with `step` on axis `None`, e.g. `in_axes=State(..., step=None)`.

    `key` is consumed by the target policy smoothing noise. Metrics are float scalars. With
    `normalize_obs` the batch's observations first update the running statistics and are then
    normalized by them (`_offpolicy.normalize_batch`): the losses see the batch as the networks do.
    """
    config.validate()
    state, batch = normalize_batch(state, batch, config)
    # the critic's smoothing noise uses `key` itself; the actor's key is derived apart (its loss
    # draws nothing), so the noise stream is the same as with a critic-only key
    k_actor = jax.random.fold_in(key, 1)
    grads, critic_metrics = jax.grad(critic_loss, has_aux=True)(state.critic_params, state, batch, key, config)
    critic_params, critic_opt_state = optimizer_step(state.critic_params, grads, state.critic_opt_state,
                                                     config.critic_lr, config.weight_decay)
    state = state.replace(
        critic_params=critic_params,
        critic_opt_state=critic_opt_state,
        step=state.step + 1,
    )

    apply_actor = state.step % config.policy_delay == 0
    state, actor_metrics = every(config.policy_delay, state.step,
                                 lambda s: _actor_and_target_step(s, batch, k_actor, config), state)
    return state, {**critic_metrics, **actor_metrics, "actor_updated": apply_actor.astype(jnp.float32)}


def exploration_std(config: Config, obs: jax.Array) -> Any:
    """The acting noise's std per row of `obs [N, obs_dim]`, shaped `[N, 1]` (or `[]` for one `obs [obs_dim]`).

    `exploration_noise` for every row; with `per_env_noise`, FastTD3's spread of scales over the
    environments: row i of N gets lo + (hi - lo) * i / (N - 1), lo = `exploration_noise_min`,
    hi = `exploration_noise`. FastTD3 draws each env's std from U[lo, hi] at its resets; the evenly
    spaced scales give the batch the same spread without a per-env state (the loop's rows are its
    envs, so each env keeps its scale). A single observation gets the middle of the range.
    """
    if not config.per_env_noise:
        return config.exploration_noise
    lo, hi = config.exploration_noise_min, config.exploration_noise
    if obs.ndim < 2:
        return jnp.asarray(0.5 * (lo + hi))
    frac = jnp.linspace(0.0, 1.0, obs.shape[0]) if obs.shape[0] > 1 else jnp.full((1,), 0.5)
    return (lo + (hi - lo) * frac)[:, None]


def act(actor_params: Params, obs: jax.Array, key: jax.Array, config: Config, deterministic: bool) -> jax.Array:
    """`obs [..., obs_dim] -> action [..., act_dim]`: mu(s), or clip(mu(s) + N(0, std^2), -1, 1) with the std
    of `exploration_std`."""
    action = _actor(config, DeterministicActor.action_size(actor_params)).apply(net(actor_params),
                                                                              observe(actor_params, obs, config))
    if deterministic:
        return action
    noise = exploration_std(config, obs) * jax.random.normal(key, action.shape, action.dtype)
    return jnp.clip(action + noise, -1.0, 1.0)
