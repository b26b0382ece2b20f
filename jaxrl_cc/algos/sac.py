"""Soft Actor-Critic with automatic temperature, as pure functions over pytrees.

References (equation numbers as cited below):
  [SAC1] Haarnoja et al. 2018, "Soft Actor-Critic: Off-Policy Maximum Entropy Deep RL with a
         Stochastic Actor", arXiv:1801.01290.
  [SAC2] Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications", arXiv:1812.05905.

One `update` does a critic step (clipped double-Q soft TD, [SAC2] Eq. 5 / [SAC1] Eq. 7), an actor
step (reparameterized, [SAC1] Eq. 12 / [SAC2] Eq. 9), a temperature step ([SAC2] Eq. 18) and a
Polyak update of the target critics. Shapes: B is the batch size, N = `config.num_critics`.

`num_atoms` >= 2 makes the critics categorical (C51, Bellemare et al. 2017; as in FastSAC): logits
over atoms from `v_min` to `v_max`, trained by cross entropy to `distributional_target`; Q is each
distribution's mean. The default 0 keeps the scalar critics.

`crossq` is CrossQ ([CQ] Bhatt et al., ICLR 2024, arXiv:1902.05605): critics with Batch Renormalization
(`networks.BatchRenorm`) before each activation, one joint critic pass over (s, a) and (s', a') so both
halves share the batch statistics, no target critics (the next-state Q is that pass's, stop-gradient),
with `policy_delay` 3 and `adam_b1` 0.5 set by the `sample` preset (`jaxrl_cc.training.presets`).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from jaxrl_cc.algos import distributional, networks
from jaxrl_cc.algos._offpolicy import (Switches, actor_step, bootstrap_discount, compute_dtype, fresh_actor_critic,
                                       every, net, normalize_batch, observe, optimizer, optimizer_step,
                                       with_obs_norm)
from jaxrl_cc.algos._validate import check_numeric, is_int
from jaxrl_cc.algos.buffer import Transition

Metrics = dict[str, jax.Array]


@struct.dataclass
class Config(Switches):
    """SAC hyperparameters. Numeric fields are pytree leaves (vmappable); sizes are static. The switches
    beyond the papers (categorical critics, widths, LayerNorm, n-step, bf16, observation normalization,
    weight decay) are `_offpolicy.Switches`'."""

    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    alpha_lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005  # Polyak step: target <- tau * online + (1 - tau) * target
    init_alpha: float = 1.0
    target_entropy_scale: float = 1.0  # target entropy H_bar = -target_entropy_scale * act_dim
    reward_scale: float = 1.0
    adam_b1: float = 0.9  # Adam's first-moment decay of actor and critics (CrossQ: 0.5)
    num_critics: int = struct.field(pytree_node=False, default=2)
    policy_delay: int = struct.field(pytree_node=False, default=1)  # actor and alpha step every k-th update
    crossq: bool = struct.field(pytree_node=False, default=False)  # CrossQ's critics: BatchRenorm, joint pass, no targets
    renorm_warmup_steps: int = struct.field(pytree_node=False, default=100_000)  # BatchRenorm's warm-up (updates)

    def validate(self) -> Config:
        """Raise `ValueError` naming the first invalid field; return `self` if all are valid.

        Traced values (inside `jit` / `vmap`) are skipped; concrete arrays are checked elementwise.
        """
        rules = {
            "actor_lr": (lambda x: x > 0, "> 0"),
            "critic_lr": (lambda x: x > 0, "> 0"),
            "alpha_lr": (lambda x: x > 0, "> 0"),
            "gamma": (lambda x: (0 <= x) & (x < 1), "in [0, 1)"),
            "tau": (lambda x: (0 < x) & (x <= 1), "in (0, 1]"),
            "init_alpha": (lambda x: x > 0, "> 0"),
            "target_entropy_scale": (np.isfinite, "a finite number"),
            "reward_scale": (lambda x: x > 0, "> 0"),
            "adam_b1": (lambda x: (0 <= x) & (x < 1), "in [0, 1)"),
        }
        check_numeric(self, rules)
        self.check_switches()
        if not (is_int(self.num_critics) and self.num_critics >= 1):
            raise ValueError(f"Config.num_critics={self.num_critics!r} is invalid: must be an int >= 1")
        if not (is_int(self.policy_delay) and self.policy_delay >= 1):
            raise ValueError(f"Config.policy_delay={self.policy_delay!r} is not allowed: must be an int >= 1")
        if not isinstance(self.crossq, bool):
            raise ValueError(f"Config.crossq={self.crossq!r} is not allowed: must be a bool")
        if not (is_int(self.renorm_warmup_steps) and self.renorm_warmup_steps >= 0):
            raise ValueError(f"Config.renorm_warmup_steps={self.renorm_warmup_steps!r} is not allowed: must be an int >= 0")
        if self.crossq and self.num_atoms:
            raise ValueError(f"Config.crossq=True does not support num_atoms={self.num_atoms}: CrossQ's critics are scalar")
        return self


@struct.dataclass
class State:
    actor_params: Any
    critic_params: Any  # stacked over critics: leaves [N, ...]
    target_critic_params: Any  # None with `crossq` (no target critics)
    log_alpha: jax.Array  # float32 []
    actor_opt_state: optax.OptState
    critic_opt_state: optax.OptState
    alpha_opt_state: optax.OptState
    step: jax.Array  # int32 [], number of updates done
    critic_batch_stats: Any = None  # with `crossq`: the critics' BatchRenorm statistics (mean, var, steps)


def _actor(config: Config, act_dim: int) -> networks.GaussianActor:
    return networks.GaussianActor(config.hidden_sizes, act_dim, layer_norm=config.layer_norm,
                                  dtype=compute_dtype(config))


def _critic(config: Config, train: bool = False) -> networks.QEnsemble:
    """The critics; with `crossq` BatchRenorm ones, in training mode with `train` (else evaluation mode)."""
    return networks.QEnsemble(config.critic_hidden_sizes or config.hidden_sizes, config.num_critics,
                              num_outputs=max(1, config.num_atoms), layer_norm=config.layer_norm,
                              dtype=compute_dtype(config), batch_renorm=config.crossq, train=train,
                              renorm_warmup_steps=config.renorm_warmup_steps)


def critic_variables(critic_params: Any, state: State) -> dict:
    """The critics' flax variables: `critic_params`, with `crossq` the BatchRenorm statistics of `state` too."""
    if state.critic_batch_stats is None:
        return critic_params
    return {**critic_params, "batch_stats": state.critic_batch_stats}


def _support(config: Config) -> jax.Array:
    return distributional.support(config.num_atoms, config.v_min, config.v_max)


def _q_values(critic_out: jax.Array, config: Config) -> jax.Array:
    """Q [N, B] from the critics' output: itself, or the mean of each categorical distribution."""
    return distributional.mean(critic_out, _support(config)) if config.num_atoms else critic_out


def target_entropy(config: Config, act_dim: int) -> jax.Array | float:
    """H_bar = -target_entropy_scale * act_dim ([SAC2] Sec. 5 uses -dim(A))."""
    return -config.target_entropy_scale * act_dim


def init(key: jax.Array, config: Config, obs_dim: int, act_dim: int) -> State:
    """Fresh networks (target critics = online critics), log_alpha = log(init_alpha), step 0.

    With `crossq`: no target critics (None) and the BatchRenorm statistics in `critic_batch_stats`
    (running mean 0, variance 1, counter 0), apart from the parameters the optimizer updates."""
    config.validate()
    shared = fresh_actor_critic(_actor(config, act_dim), _critic(config), key, obs_dim, act_dim,
                                config.actor_lr, config.critic_lr)
    shared["actor_params"] = with_obs_norm(shared["actor_params"], config, obs_dim)
    if config.crossq:
        critic_params = {"params": shared["critic_params"]["params"]}
        shared.update(critic_params=critic_params, target_critic_params=None,
                      critic_opt_state=optimizer(config.critic_lr, 0.0).init(critic_params),
                      critic_batch_stats=shared["critic_params"]["batch_stats"])
    log_alpha = jnp.log(jnp.asarray(config.init_alpha, jnp.float32))
    # Adam's state does not depend on the learning rate, so it may be a traced leaf here.
    return State(**shared, log_alpha=log_alpha, alpha_opt_state=optimizer(config.alpha_lr, 0.0).init(log_alpha))


def soft_td_target(state: State, batch: Transition, key: jax.Array, config: Config) -> jax.Array:
    """Clipped double-Q soft TD target `[B]` ([SAC2] Eqs. 3 and 5; [SAC1] Eq. 8).

    y = reward_scale * r + gamma * (1 - terminated) * (min_i Qtarg_i(s', a') - alpha * log pi(a'|s')),
    a' ~ pi(.|s') drawn with `key`. Only `terminated` stops bootstrapping: a `truncated` (time-limit)
    row bootstraps from `next_obs`, the true final observation, so `batch.truncated` is not used.
    An n-step batch (`batch.discount` set) replaces gamma * (1 - terminated) by its gamma^m (1 - terminated).
    """
    mean, log_std = _actor(config, batch.action.shape[-1]).apply(net(state.actor_params), batch.next_obs)
    next_action, next_log_prob = networks.tanh_gaussian_sample(mean, log_std, key)
    next_q = _critic(config).apply(state.target_critic_params, batch.next_obs, next_action)  # [N, B]
    soft_value = jnp.min(next_q, axis=0) - jnp.exp(state.log_alpha) * next_log_prob
    y = config.reward_scale * batch.reward + bootstrap_discount(batch, config) * soft_value
    return jax.lax.stop_gradient(y)


def critic_loss(
    critic_params: Any, state: State, batch: Transition, key: jax.Array, config: Config
) -> tuple[jax.Array, Metrics]:
    """Soft Bellman residual J_Q ([SAC2] Eq. 5, [SAC1] Eq. 7), summed over the N critics.

    loss = sum_i mean_B 0.5 * (Q_i(s, a) - y)^2 with Q `[N, B]` and y `[B]` from `soft_td_target`
    (no gradient through y). Summing keeps each critic's gradient independent of N. Categorical
    critics (`num_atoms` >= 2) instead sum the mean cross entropy of each critic's logits
    `[N, B, atoms]` to `distributional_target`. With `crossq`, `crossq_critic_loss` (its metrics).
    """
    if config.crossq:
        loss, (metrics, _) = crossq_critic_loss(critic_params, state, batch, key, config)
        return loss, metrics
    out = _critic(config).apply(critic_params, batch.obs, batch.action)  # [N, B], or [N, B, atoms]
    if config.num_atoms:
        target = distributional_target(state, batch, key, config)  # [B, atoms]
        loss = jnp.sum(jnp.mean(distributional.cross_entropy(out, target), axis=-1))
        return loss, {"critic_loss": loss, "q_mean": jnp.mean(_q_values(out, config)),
                      "target_q_mean": jnp.mean(target @ _support(config))}
    y = soft_td_target(state, batch, key, config)
    loss = jnp.sum(jnp.mean(0.5 * (out - y) ** 2, axis=-1))
    return loss, {"critic_loss": loss, "q_mean": jnp.mean(out), "target_q_mean": jnp.mean(y)}


def crossq_critic_loss(
    critic_params: Any, state: State, batch: Transition, key: jax.Array, config: Config
) -> tuple[jax.Array, tuple[Metrics, Any]]:
    """CrossQ's critic loss ([CQ] Sec. 3, Algorithm 1): one joint pass, no target critics.

    With a' ~ pi(.|s') drawn with `key`, the critics run once in training mode on the concatenated batch
    [(s, a); (s', a')] `[2B, ...]`, so both halves are normalized with the same batch statistics; the
    first half is Q(s, a) `[N, B]`, the second Q(s', a') `[N, B]` (stop-gradient) in
    y = reward_scale * r + gamma * (1 - terminated) * (min_i Q_i(s', a') - alpha * log pi(a'|s')).
    loss = sum_i mean_B 0.5 * (Q_i(s, a) - y)^2. Returns `(loss, (metrics, new_batch_stats))`: the
    running statistics after this pass.
    """
    mean, log_std = _actor(config, batch.action.shape[-1]).apply(net(state.actor_params), batch.next_obs)
    next_action, next_log_prob = networks.tanh_gaussian_sample(mean, log_std, key)
    obs = jnp.concatenate([batch.obs, batch.next_obs])
    action = jnp.concatenate([batch.action, jax.lax.stop_gradient(next_action)])
    out, updated = _critic(config, train=True).apply(critic_variables(critic_params, state), obs, action,
                                                     mutable=["batch_stats"])
    q, next_q = jnp.split(out, 2, axis=-1)  # [N, B] each
    soft_value = jnp.min(jax.lax.stop_gradient(next_q), axis=0) - jnp.exp(state.log_alpha) * next_log_prob
    y = jax.lax.stop_gradient(config.reward_scale * batch.reward + bootstrap_discount(batch, config) * soft_value)
    loss = jnp.sum(jnp.mean(0.5 * (q - y) ** 2, axis=-1))
    metrics = {"critic_loss": loss, "q_mean": jnp.mean(q), "target_q_mean": jnp.mean(y)}
    return loss, (metrics, updated["batch_stats"])


def distributional_target(state: State, batch: Transition, key: jax.Array, config: Config) -> jax.Array:
    """The categorical critics' soft target distribution `[B, num_atoms]` (C51's Phi T z with SAC's entropy term).

    With a' ~ pi(.|s') drawn with `key` as in `soft_td_target`, the target critic whose distribution
    at (s', a') has the lower mean is kept per sample (`distributional.lower_mean_probs`), its atoms
    moved to reward_scale * r + gamma * (1 - terminated) * (z - alpha * log pi(a'|s')) and projected
    back onto the support. Only `terminated` stops bootstrapping.
    """
    mean, log_std = _actor(config, batch.action.shape[-1]).apply(net(state.actor_params), batch.next_obs)
    next_action, next_log_prob = networks.tanh_gaussian_sample(mean, log_std, key)
    logits = _critic(config).apply(state.target_critic_params, batch.next_obs, next_action)  # [N, B, atoms]
    discount = bootstrap_discount(batch, config)
    shifted = config.reward_scale * batch.reward - discount * jnp.exp(state.log_alpha) * next_log_prob
    z = _support(config)
    return distributional.project(distributional.lower_mean_probs(logits, z), jax.lax.stop_gradient(shifted),
                                  discount, z)


def actor_loss(
    actor_params: Any, state: State, batch: Transition, key: jax.Array, config: Config
) -> tuple[jax.Array, Metrics]:
    """Reparameterized policy loss J_pi ([SAC1] Eq. 12, [SAC2] Eqs. 7-9).

    loss = mean_B [alpha * log pi(a|s) - min_i Q_i(s, a)], a = tanh(mean + std * eps), eps ~ N(0, I)
    drawn with `key`; log pi includes the tanh correction ([SAC1] Appendix C, Eq. 21). alpha is
    held fixed (stop-gradient). Gradients reach `actor_params` only; the critics are
    `state.critic_params`. Metric `entropy` = -mean_B log pi(a|s). `actor_params` are the network's
    variables (`_offpolicy.net`), `batch` as the networks see it (normalized by `update` with `normalize_obs`).
    With `crossq` the critics run in evaluation mode (the running statistics, left unchanged), as CrossQ's
    JAX code (SBX's `crossq.py`, `train=False` in the actor update) does.
    """
    mean, log_std = _actor(config, batch.action.shape[-1]).apply(actor_params, batch.obs)
    action, log_prob = networks.tanh_gaussian_sample(mean, log_std, key)  # [B, act_dim], [B]
    critic = critic_variables(state.critic_params, state)
    q = _q_values(_critic(config).apply(critic, batch.obs, action), config)  # [N, B]
    alpha = jax.lax.stop_gradient(jnp.exp(state.log_alpha))
    loss = jnp.mean(alpha * log_prob - jnp.min(q, axis=0))
    return loss, {"actor_loss": loss, "entropy": -jnp.mean(log_prob)}


def alpha_loss(log_alpha: jax.Array, log_prob: jax.Array, target_entropy: jax.Array) -> jax.Array:
    """Temperature loss -mean(log_alpha * stop_grad(log_prob + H_bar)), log_prob `[B]` (or `[]`).

    [SAC2] Eq. 18, J(alpha) = E[-alpha log pi - alpha H_bar], written with log_alpha in place of
    alpha (as Stable-Baselines3 does): its gradient in log_alpha, entropy - H_bar, is Eq. 18's
    divided by alpha, so alpha falls while the entropy is above the target and rises below it.
    """
    return -jnp.mean(log_alpha * jax.lax.stop_gradient(log_prob + target_entropy))


def update(state: State, batch: Transition, key: jax.Array, config: Config) -> tuple[State, Metrics]:
    """One critic step; then, every `policy_delay`-th update, one actor step (on the new critics) and one
    alpha step; then Polyak targets (none with `crossq`).

    The alpha step uses the actor step's log pi (the pre-step policy, same samples), entering
    through `entropy`: `alpha_loss` is linear in log_prob, so its batch mean gives the same value.
    Metric `alpha` is the temperature used by this update's losses (before the alpha step).
    `key` is split into `(critic_key, actor_key)` for the critic's a' and the actor's a. With
    `normalize_obs` the batch first updates the running observation statistics and is normalized by
    them (`_offpolicy.normalize_batch`). With `policy_delay` k > 1 the actor and alpha steps run after
    updates k, 2k, ... (`_offpolicy.every`, as TD3's); otherwise their metrics are 0 and
    `actor_updated` (only reported when k > 1) is 0. Adam's b1 of actor and critics is `adam_b1`.
    """
    critic_key, actor_key = jax.random.split(key)
    state, batch = normalize_batch(state, batch, config)

    if config.crossq:
        critic_grads, (critic_metrics, batch_stats) = jax.grad(crossq_critic_loss, has_aux=True)(
            state.critic_params, state, batch, critic_key, config)
        state = state.replace(critic_batch_stats=batch_stats)
    else:
        critic_grads, critic_metrics = jax.grad(critic_loss, has_aux=True)(
            state.critic_params, state, batch, critic_key, config
        )
    critic_params, critic_opt_state = optimizer_step(
        state.critic_params, critic_grads, state.critic_opt_state, config.critic_lr, config.weight_decay,
        config.adam_b1
    )
    state = state.replace(critic_params=critic_params, critic_opt_state=critic_opt_state, step=state.step + 1)

    def actor_and_alpha(state: State) -> tuple[State, Metrics]:
        return _actor_alpha_step(state, batch, actor_key, config)

    if config.policy_delay == 1:
        state, actor_metrics = actor_and_alpha(state)
    else:
        state, actor_metrics = every(config.policy_delay, state.step, actor_and_alpha, state)
        actor_metrics["actor_updated"] = (state.step % config.policy_delay == 0).astype(jnp.float32)
    if not config.crossq:
        state = state.replace(target_critic_params=optax.incremental_update(
            critic_params, state.target_critic_params, config.tau))
    return state, {**critic_metrics, **actor_metrics}


def _actor_alpha_step(state: State, batch: Transition, key: jax.Array, config: Config) -> tuple[State, Metrics]:
    """One actor step (`actor_loss`, sampling with `key`) and one alpha step on its log pi."""
    actor_grads, actor_metrics = jax.grad(actor_loss, has_aux=True)(
        net(state.actor_params), state, batch, key, config
    )
    actor_params, actor_opt_state = actor_step(
        state.actor_params, actor_grads, state.actor_opt_state, config.actor_lr, config.weight_decay, config.adam_b1
    )
    h_bar = target_entropy(config, batch.action.shape[-1])
    alpha_value, alpha_grad = jax.value_and_grad(alpha_loss)(
        state.log_alpha, -actor_metrics["entropy"], h_bar
    )
    log_alpha, alpha_opt_state = optimizer_step(  # Adam: the temperature is not decayed
        state.log_alpha, alpha_grad, state.alpha_opt_state, config.alpha_lr, 0.0
    )
    metrics = {**actor_metrics, "alpha_loss": alpha_value, "alpha": jnp.exp(state.log_alpha)}
    return state.replace(actor_params=actor_params, actor_opt_state=actor_opt_state, log_alpha=log_alpha,
                         alpha_opt_state=alpha_opt_state), metrics


def act(
    actor_params: Any, obs: jax.Array, key: jax.Array, config: Config, deterministic: bool = False
) -> jax.Array:
    """Action in [-1, 1], `obs [..., obs_dim] -> [..., act_dim]`; tanh(mean) if `deterministic`.

    Otherwise a sample tanh(mean + std * eps) drawn with `key` (unused when deterministic).
    `deterministic` is a Python bool: mark it static under `jit`.
    """
    mean, log_std = _actor(config, networks.GaussianActor.action_size(actor_params)).apply(
        net(actor_params), observe(actor_params, obs, config))
    if deterministic:
        return jnp.tanh(mean)
    return networks.tanh_gaussian_sample(mean, log_std, key)[0]
