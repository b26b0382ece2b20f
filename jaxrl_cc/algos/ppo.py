"""Proximal Policy Optimization (and A2C as a configuration of it) as pure functions over pytrees.

References (equation numbers as cited below):
  [PPO] Schulman et al. 2017, "Proximal Policy Optimization Algorithms", arXiv:1707.06347.
  [GAE] Schulman et al. 2016, "High-Dimensional Continuous Control Using Generalized Advantage
        Estimation", arXiv:1506.02438.
  [A3C] Mnih et al. 2016, "Asynchronous Methods for Deep Reinforcement Learning", arXiv:1602.01783.
  [WM]  Andrychowicz et al. 2021, "What Matters in On-Policy Reinforcement Learning?", arXiv:2006.05990.

Policy: a diagonal Gaussian N(mean(s), exp(log_std)^2) with a state-independent `log_std`
parameter (as in [PPO] Sec. 6.1). Actions are sampled *unsquashed*; the environment receives
clip(u, -1, 1) (Walker2d's control range, which MuJoCo would also clamp), while the rollout keeps
the raw sample u, so that log-probabilities and the entropy are those of the Gaussian, before
the clip (the convention of CleanRL and Stable-Baselines3). Clipping before `env.step` also keeps
Walker2d's control cost, computed on the action it receives, on actions in [-1, 1].

Value: a separate MLP V(s). One Adam optimizer over both networks, with the gradient clipped
by its global norm over actor and critic together (`optax.clip_by_global_norm`).

Observations are normalized with running statistics (`jaxrl_cc.algos.normalize`) kept in `State`.
The statistics used to act during a rollout are the ones every loss of the following `update`
uses, so the probability ratio is exactly 1 at the first minibatch; `update` merges the
rollout's observations into the statistics only after its last gradient step.

Shapes: T = rollout length, B = number of environments, N = T * B / num_minibatches.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from jaxrl_cc.algos import networks
from jaxrl_cc.algos import normalize
from jaxrl_cc.algos._validate import check_numeric, is_int, is_sizes

Metrics = dict[str, jax.Array]
_HALF_LOG_2PI_E = 0.5 * math.log(2.0 * math.pi * math.e)
_ACTIVATIONS = ("tanh", "relu", "swish", "silu", "elu", "gelu")


@struct.dataclass
class Config:
    """PPO hyperparameters. Numeric fields are pytree leaves (vmappable); sizes and switches are static."""

    lr: float = 3e-4
    """Adam step size (actor and critic share one optimizer)"""
    gamma: float = 0.99
    """discount"""
    gae_lambda: float = 0.95
    """GAE lambda ([GAE] Eq. 16); 1 gives n-step returns to the end of the rollout"""
    clip_eps: float = 0.2
    """surrogate clip range epsilon ([PPO] Eq. 7); unused when `clip_surrogate` is False"""
    vf_coef: float = 0.5
    """weight c1 of the value loss ([PPO] Eq. 9)"""
    ent_coef: float = 0.0
    """weight c2 of the entropy bonus ([PPO] Eq. 9)"""
    max_grad_norm: float = 0.5
    """global-norm gradient clip over actor and critic together"""
    vf_clip: float = 0.0
    """value clip range around the rollout's values (PPO2 style); 0 switches value clipping off"""
    reward_scale: float = 1.0
    """rewards are multiplied by this before GAE (so the critic learns scaled returns)"""
    init_log_std: float = 0.0
    """initial value of the state-independent log standard deviation"""
    hidden_sizes: tuple[int, ...] = struct.field(pytree_node=False, default=(64, 64))
    """policy MLP hidden layers"""
    value_hidden_sizes: tuple[int, ...] | None = struct.field(pytree_node=False, default=None)
    """value MLP hidden layers; None = `hidden_sizes`"""
    activation: str = struct.field(pytree_node=False, default="tanh")
    """hidden activation, a `flax.linen` function name"""
    num_epochs: int = struct.field(pytree_node=False, default=10)
    """passes over each rollout"""
    num_minibatches: int = struct.field(pytree_node=False, default=32)
    """minibatches per pass; T * B must be divisible by it"""
    normalize_advantages: bool = struct.field(pytree_node=False, default=True)
    """standardize advantages within each minibatch"""
    normalize_observations: bool = struct.field(pytree_node=False, default=True)
    """running mean/var observation normalization (clip 10)"""
    clip_surrogate: bool = struct.field(pytree_node=False, default=True)
    """True: clipped surrogate L^CLIP ([PPO] Eq. 7); False: unclipped L^CPI ([PPO] Eq. 6), for A2C"""

    def validate(self) -> Config:
        """Raise `ValueError` naming the first invalid field; return `self` if all are valid.

        Traced values (inside `jit` / `vmap`) are skipped; concrete arrays are checked elementwise.
        """
        rules = {
            "lr": (lambda x: x > 0, "> 0"),
            "gamma": (lambda x: (0 <= x) & (x < 1), "in [0, 1)"),
            "gae_lambda": (lambda x: (0 <= x) & (x <= 1), "in [0, 1]"),
            "clip_eps": (lambda x: x > 0, "> 0"),
            "vf_coef": (lambda x: x >= 0, ">= 0"),
            "ent_coef": (lambda x: x >= 0, ">= 0"),
            "max_grad_norm": (lambda x: x > 0, "> 0"),
            "vf_clip": (lambda x: x >= 0, ">= 0 (0 = off)"),
            "reward_scale": (lambda x: x > 0, "> 0"),
            "init_log_std": (np.isfinite, "a finite number"),
        }
        check_numeric(self, rules)
        for name in ("hidden_sizes", "value_hidden_sizes"):
            sizes = getattr(self, name)
            if not (is_sizes(sizes) or (name == "value_hidden_sizes" and sizes is None)):
                raise ValueError(f"Config.{name}={sizes!r} is invalid: must be a non-empty tuple of positive ints"
                                 + (" or None" if name == "value_hidden_sizes" else ""))
        if self.activation not in _ACTIVATIONS:
            raise ValueError(f"Config.activation={self.activation!r} is invalid: allowed: {', '.join(_ACTIVATIONS)}")
        for name in ("num_epochs", "num_minibatches"):
            value = getattr(self, name)
            if not (is_int(value) and value >= 1):
                raise ValueError(f"Config.{name}={value!r} is invalid: must be an int >= 1")
        for name in ("normalize_advantages", "normalize_observations", "clip_surrogate"):
            value = getattr(self, name)
            if not isinstance(value, (bool, np.bool_)):
                raise ValueError(f"Config.{name}={value!r} is invalid: must be True or False")
        return self


def a2c_config(**overrides: Any) -> Config:
    """A2C ([A3C] Algorithm S3, synchronous) as a PPO `Config`; `overrides` win.

    Exactly these fields differ from `Config()`:
      * `num_epochs=1`, `num_minibatches=1`: one gradient step per rollout, on all T * B samples;
      * `clip_surrogate=False`, `vf_clip=0`: no clipping. The step is taken at the parameters that
        collected the rollout (ratio = 1), where the gradient of the unclipped surrogate
        -mean(ratio * A) is the policy gradient -mean(A * grad log pi(a|s));
      * `gae_lambda=1`: the advantage of step t is the n-step return
        sum_{k<n} gamma^k r_{t+k} + gamma^n V(s_{t+n}) - V(s_t) with n = T - t (to the end of the
        rollout), or shorter when the episode ends first: no bootstrap after termination, and
        V(final observation) after truncation -- [A3C]'s "longest available n-step return";
      * `normalize_advantages=False` (raw advantages, as in [A3C] and Stable-Baselines3's A2C).
    Unchanged: Adam (where [A3C] and SB3 use RMSProp), the loss weights, gradient clipping,
    observation normalization. A2C's usual short rollouts (e.g. T = 5) are an OnPolicyTrainConfig setting.
    """
    fields = dict(num_epochs=1, num_minibatches=1, clip_surrogate=False, vf_clip=0.0, gae_lambda=1.0,
                  normalize_advantages=False)
    return Config(**{**fields, **overrides})


# --------------------------------------------------------------------------- networks


class GaussianPolicy(nn.Module):
    """`obs [..., obs_dim] -> (mean [..., act_dim], log_std [act_dim])`; log_std is a free parameter."""

    hidden_sizes: Sequence[int]
    act_dim: int
    activation: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        # orthogonal kernels, the mean's output at gain 0.01: a nearly state-independent initial policy [WM] Sec. 3.2
        mean = networks.MLP(self.hidden_sizes, self.act_dim, self.activation, hidden_gain=math.sqrt(2.0), out_gain=0.01)(obs)
        log_std = self.param("log_std", nn.initializers.zeros, (self.act_dim,))
        return mean, log_std

    @staticmethod
    def action_size(params: dict) -> int:
        """`act_dim` of a GaussianPolicy from its parameters: the length of its free `log_std`."""
        return int(params["params"]["log_std"].shape[-1])


class ValueNet(nn.Module):
    """`obs [..., obs_dim] -> V(s) [...]`."""

    hidden_sizes: Sequence[int]
    activation: str = "tanh"

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return networks.MLP(self.hidden_sizes, 1, self.activation, hidden_gain=math.sqrt(2.0), out_gain=1.0)(obs)[..., 0]


def _policy_net(config: Config, act_dim: int) -> GaussianPolicy:
    return GaussianPolicy(config.hidden_sizes, act_dim, config.activation)


def _value_net(config: Config) -> ValueNet:
    return ValueNet(config.value_hidden_sizes or config.hidden_sizes, config.activation)


# --------------------------------------------------------------------------- state


class ActorParams(NamedTuple):
    """Everything `act` needs: the policy network's parameters and the observation statistics."""

    net: Any
    obs_norm: normalize.RunningStats


class Rollout(NamedTuple):
    """T steps of B environments, leaves `[T, B, ...]`, as collected by `jaxrl_cc.training.train_onpolicy`.

    `action` is the raw (pre-clip) Gaussian sample and `log_prob` its log-density under the
    acting policy; `value` = V(obs) and `next_value` = V(final observation reached by the step),
    i.e. of the wrapper's `final_obs`, never of the next episode's first observation.
    `obs` is raw (unnormalized).
    """

    obs: jax.Array  # [T, B, obs_dim]
    action: jax.Array  # [T, B, act_dim]
    log_prob: jax.Array  # [T, B]
    value: jax.Array  # [T, B]
    next_value: jax.Array  # [T, B]
    reward: jax.Array  # [T, B] (unscaled)
    terminated: jax.Array  # [T, B] float32 in {0, 1}
    truncated: jax.Array  # [T, B] float32 in {0, 1}


class Batch(NamedTuple):
    """A flat minibatch for `loss`, leaves `[N, ...]`."""

    obs: jax.Array  # [N, obs_dim] raw
    action: jax.Array  # [N, act_dim] raw Gaussian sample
    log_prob: jax.Array  # [N] log-density under the acting policy
    value: jax.Array  # [N] V(obs) under the acting critic
    advantage: jax.Array  # [N] GAE advantage (not yet standardized)
    target: jax.Array  # [N] value target = advantage + value (the lambda-return)


@struct.dataclass
class State:
    params: Any  # {"actor": GaussianPolicy params, "critic": ValueNet params}
    opt_state: optax.OptState
    obs_norm: normalize.RunningStats
    step: jax.Array  # int32 [], number of `update` calls (identical across seeds)

    @property
    def actor_params(self) -> ActorParams:
        """What `act` takes (so that `act(state.actor_params, ...)` works as for SAC and TD3)."""
        return ActorParams(self.params["actor"], self.obs_norm)


def _optimizer(config: Config) -> optax.GradientTransformation:
    # eps=1e-5 as in the PPO reference implementations (baselines PPO2, CleanRL).
    return optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optax.adam(config.lr, eps=1e-5))


def init(key: jax.Array, config: Config, obs_dim: int, act_dim: int) -> State:
    """Fresh networks (log_std = `init_log_std`), empty observation statistics, step 0."""
    config.validate()
    k_actor, k_critic = jax.random.split(key)
    obs = jnp.zeros((1, obs_dim))
    actor = _policy_net(config, act_dim).init(k_actor, obs)
    log_std = jnp.full((act_dim,), config.init_log_std, jnp.float32)
    actor = {"params": {**actor["params"], "log_std": log_std}}
    params = {"actor": actor, "critic": _value_net(config).init(k_critic, obs)}
    # Neither clip_by_global_norm's nor Adam's state depends on the (possibly traced) hyperparameters.
    return State(params, _optimizer(config).init(params), normalize.init(obs_dim), jnp.int32(0))


# --------------------------------------------------------------------------- policy and value


def _maybe_normalize(obs_norm: normalize.RunningStats, obs: jax.Array, config: Config) -> jax.Array:
    return normalize.normalize(obs_norm, obs) if config.normalize_observations else obs


def distribution(actor_params: ActorParams, obs: jax.Array, config: Config) -> tuple[jax.Array, jax.Array]:
    """Gaussian of the policy at raw `obs [..., obs_dim]`: `(mean [..., act_dim], log_std [act_dim])`."""
    x = _maybe_normalize(actor_params.obs_norm, obs, config)
    return _policy_net(config, GaussianPolicy.action_size(actor_params.net)).apply(actor_params.net, x)


def sample(actor_params: ActorParams, obs: jax.Array, key: jax.Array, config: Config) -> tuple[jax.Array, jax.Array]:
    """Raw (pre-clip) action u ~ N(mean, std^2) and log N(u; mean, std) -> `([..., act_dim], [...])`."""
    mean, log_std = distribution(actor_params, obs, config)
    u = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape, mean.dtype)
    return u, networks.gaussian_log_prob(u, mean, log_std)


def act(
    actor_params: ActorParams, obs: jax.Array, key: jax.Array, config: Config, deterministic: bool = False
) -> jax.Array:
    """Action in [-1, 1], `obs [..., obs_dim] -> [..., act_dim]`: clip(mean) if `deterministic`.

    Otherwise clip(u) of a sample u drawn with `key` (unused when deterministic). The observation
    statistics inside `actor_params` are applied. `deterministic` is a Python bool (static under jit).
    """
    if deterministic:
        mean, _ = distribution(actor_params, obs, config)
        return jnp.clip(mean, -1.0, 1.0)
    return jnp.clip(sample(actor_params, obs, key, config)[0], -1.0, 1.0)


def value(state: State, obs: jax.Array, config: Config) -> jax.Array:
    """V(s) of raw `obs [..., obs_dim]` -> `[...]` (statistics in `state` applied)."""
    return _value_net(config).apply(state.params["critic"], _maybe_normalize(state.obs_norm, obs, config))


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """Entropy of a diagonal Gaussian, sum_i (log_std_i + 0.5 log(2 pi e)), over the last axis.

    This is the entropy of the pre-clip Gaussian; the clipped action the environment receives
    has a mixed distribution (atoms at +-1) whose entropy this is not.
    """
    return jnp.sum(log_std + _HALF_LOG_2PI_E, axis=-1)


# --------------------------------------------------------------------------- advantages and losses


def gae(
    rewards: jax.Array,
    values: jax.Array,
    next_values: jax.Array,
    terminated: jax.Array,
    truncated: jax.Array,
    gamma: jax.Array | float,
    lam: jax.Array | float,
) -> tuple[jax.Array, jax.Array]:
    """GAE(gamma, lambda) advantages and lambda-returns, all `[T, B]` ([GAE] Eqs. 11-16).

    delta_t = r_t + gamma * (1 - terminated_t) * next_values_t - values_t
    A_t     = delta_t + gamma * lam * (1 - done_t) * A_{t+1},   done_t = max(terminated_t, truncated_t),
    A_T = 0 (the last step of the rollout bootstraps through next_values_{T-1} alone);
    returns = A + values (the regression target of the critic).

    `next_values_t` must be V of the observation the step reached *before* any auto-reset (the
    wrapper's `final_obs`): on a truncated step (time limit) it is the value of the final
    observation, bootstrapped; on a terminated step it is ignored (terminated wins when both
    flags are set). The recursion is cut at every episode end, so no advantage mixes episodes.
    """
    dtype = jnp.result_type(rewards, jnp.float32)
    not_term = 1.0 - terminated.astype(dtype)
    not_done = 1.0 - jnp.maximum(terminated, truncated).astype(dtype)
    deltas = rewards + gamma * not_term * next_values - values

    def body(next_adv, xs):
        delta, nd = xs
        adv = delta + gamma * lam * nd * next_adv
        return adv, adv

    _, advantages = jax.lax.scan(body, jnp.zeros_like(deltas[0]), (deltas, not_done), reverse=True)
    return advantages, advantages + values


def policy_loss(
    log_prob: jax.Array,
    old_log_prob: jax.Array,
    advantages: jax.Array,
    clip_eps: jax.Array | float,
    clip_surrogate: bool = True,
) -> tuple[jax.Array, Metrics]:
    """Negated surrogate objective, all inputs `[N]`; `advantages` as given (standardize before).

    clipped ([PPO] Eq. 7):  -mean(min(r A, clip(r, 1 - eps, 1 + eps) A)),  r = exp(log_prob - old_log_prob)
    unclipped ([PPO] Eq. 6): -mean(r A)   (A2C: at r = 1 its gradient is -mean(A grad log pi))
    Metrics: `approx_kl` = mean((r - 1) - log r) (an unbiased, non-negative KL(old || new)
    estimator), `clip_fraction` = fraction with |r - 1| > eps.
    """
    log_ratio = log_prob - old_log_prob
    ratio = jnp.exp(log_ratio)
    surrogate = ratio * advantages
    if clip_surrogate:
        surrogate = jnp.minimum(surrogate, jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps) * advantages)
    loss = -jnp.mean(surrogate)
    metrics = {
        "approx_kl": jax.lax.stop_gradient(jnp.mean((ratio - 1.0) - log_ratio)),
        "clip_fraction": jax.lax.stop_gradient(jnp.mean((jnp.abs(ratio - 1.0) > clip_eps).astype(jnp.float32))),
    }
    return loss, metrics


def value_loss(
    values: jax.Array, old_values: jax.Array, targets: jax.Array, vf_clip: jax.Array | float
) -> jax.Array:
    """0.5 * mean((V - target)^2), all `[N]`; with `vf_clip > 0` the pessimistic clipped form

    0.5 * mean(max((V - target)^2, (V_old + clip(V - V_old, -vf_clip, vf_clip) - target)^2))
    (baselines PPO2). `vf_clip = 0` switches clipping off (a traced value selects the branch).
    """
    unclipped = jnp.square(values - targets)
    v_clipped = old_values + jnp.clip(values - old_values, -vf_clip, vf_clip)
    clipped = jnp.maximum(unclipped, jnp.square(v_clipped - targets))
    return 0.5 * jnp.mean(jnp.where(vf_clip > 0, clipped, unclipped))


def loss(params: Any, state: State, batch: Batch, config: Config) -> tuple[jax.Array, Metrics]:
    """[PPO] Eq. 9 as a loss: policy_loss + vf_coef * value_loss - ent_coef * entropy.

    `params` = {"actor", "critic"} (the differentiated argument); `state` supplies the
    observation statistics. Advantages are standardized within the minibatch if
    `config.normalize_advantages`.
    """
    actor = ActorParams(params["actor"], state.obs_norm)
    mean, log_std = distribution(actor, batch.obs, config)
    log_prob = networks.gaussian_log_prob(batch.action, mean, log_std)
    adv = batch.advantage
    if config.normalize_advantages:
        adv = (adv - jnp.mean(adv)) / (jnp.std(adv) + 1e-8)
    pi_loss, pi_metrics = policy_loss(log_prob, batch.log_prob, adv, config.clip_eps, config.clip_surrogate)
    v = _value_net(config).apply(params["critic"], _maybe_normalize(state.obs_norm, batch.obs, config))
    v_loss = value_loss(v, batch.value, batch.target, config.vf_clip)
    entropy = gaussian_entropy(log_std)
    total = pi_loss + config.vf_coef * v_loss - config.ent_coef * entropy
    return total, {"loss": total, "policy_loss": pi_loss, "value_loss": v_loss, "entropy": entropy, **pi_metrics}


def check_batch_size(num_samples: int, config: Config) -> None:
    """Raise `ValueError` unless `num_samples` (T * B) splits into `config.num_minibatches` equal parts."""
    if num_samples % config.num_minibatches:
        raise ValueError(
            f"Config.num_minibatches={config.num_minibatches} must divide the rollout size "
            f"rollout_length * num_envs = {num_samples}"
        )


def update(state: State, rollout: Rollout, key: jax.Array, config: Config) -> tuple[State, Metrics]:
    """GAE on `rollout` (`[T, B]`), then `num_epochs` x `num_minibatches` gradient steps.

    Advantages and targets are computed once, from the rollout's values, with rewards scaled by
    `reward_scale`. Each epoch draws a fresh permutation of the T * B samples (from `key`, split
    per epoch; no shuffle when `num_minibatches == 1`). Each step: `loss` gradient, clipped to
    global norm `max_grad_norm`, Adam step. Afterwards the rollout's observations are merged into
    the running statistics. Metrics are means over all steps; `grad_norm` is before clipping.
    """
    t, b = rollout.reward.shape
    n = t * b
    check_batch_size(n, config)
    m = config.num_minibatches
    adv, target = gae(config.reward_scale * rollout.reward, rollout.value, rollout.next_value,
                      rollout.terminated, rollout.truncated, config.gamma, config.gae_lambda)
    flat = Batch(rollout.obs, rollout.action, rollout.log_prob, rollout.value, adv, target)
    flat = jax.tree.map(lambda x: x.reshape(n, *x.shape[2:]), flat)
    optimizer = _optimizer(config)

    def sgd_step(carry, mb):
        params, opt_state = carry
        grads, metrics = jax.grad(loss, has_aux=True)(params, state, mb, config)
        metrics["grad_norm"] = optax.tree.norm(grads)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), metrics

    def epoch(carry, k):
        data = jax.tree.map(lambda x: x[jax.random.permutation(k, n)], flat) if m > 1 else flat
        minibatches = jax.tree.map(lambda x: x.reshape(m, n // m, *x.shape[1:]), data)
        return jax.lax.scan(sgd_step, carry, minibatches)

    (params, opt_state), metrics = jax.lax.scan(
        epoch, (state.params, state.opt_state), jax.random.split(key, config.num_epochs)
    )
    obs_norm = normalize.update(state.obs_norm, flat.obs) if config.normalize_observations else state.obs_norm
    metrics = jax.tree.map(jnp.mean, metrics)
    metrics["value_mean"] = jnp.mean(rollout.value)
    metrics["target_mean"] = jnp.mean(target)
    new_state = state.replace(params=params, opt_state=opt_state, obs_norm=obs_norm, step=state.step + 1)
    return new_state, metrics
