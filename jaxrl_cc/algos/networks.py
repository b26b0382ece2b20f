"""Networks shared by the agents: MLPs, a critic ensemble, tanh-Gaussian and deterministic actors.

All modules are `flax.linen` modules, so parameters are plain pytrees and every
forward pass is a pure function `module.apply(params, ...)`.

Shapes: `obs` is `[..., obs_dim]`, `action` is `[..., act_dim]` with actions in
[-1, 1] (Walker2d-v5's control range).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

LOG_STD_MIN = -5.0
LOG_STD_MAX = 2.0
# a Python float: a jnp constant here would start jax's backends (and take the GPU's memory) at import
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def _kernel_init(gain: float | None) -> Any:
    return nn.initializers.lecun_normal() if gain is None else nn.initializers.orthogonal(gain)


class BatchRenorm(nn.Module):
    """Batch Renormalization (Ioffe 2017, arXiv:1702.03275, Algorithm 1) over the last axis of `x [..., F]`.

    Training mode (`use_running_average=False`), with the batch's mean mu_B and variance sigma_B^2 over all
    axes but the last, and the running mu, sigma^2 (statistics of the collection `batch_stats`):

        r = stop_gradient(clip(sigma_B / sigma, 1 / rmax, rmax))
        d = stop_gradient(clip((mu_B - mu) / sigma, -dmax, dmax))
        y = scale * ((x - mu_B) / sigma_B * r + d) + bias
        mu <- momentum * mu + (1 - momentum) * mu_B,  sigma^2 <- momentum * sigma^2 + (1 - momentum) * sigma_B^2

    with sigma_B = sqrt(sigma_B^2 + epsilon), sigma = sqrt(sigma^2 + epsilon) and sigma_B^2 the biased batch
    variance. For the first `warmup_steps` training calls (the counter `steps` in `batch_stats`) r = 1 and
    d = 0: plain BatchNorm. After them rmax and dmax apply at once (stepped, not relaxed linearly), as in
    CrossQ's code (SBX's `BatchRenorm`: rmax 3, dmax 5, momentum 0.99, a warm-up of 100k updates).
    Evaluation mode (`use_running_average=True`) uses the running statistics, y = scale * (x - mu) / sigma
    + bias, and changes nothing. Statistics are float32 whatever `dtype`; initialization updates nothing.
    """

    use_running_average: bool = False
    momentum: float = 0.99
    epsilon: float = 1e-3
    warmup_steps: int = 100_000
    rmax: float = 3.0
    dmax: float = 5.0
    dtype: Any = None

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        features = x.shape[-1]
        mean = self.variable("batch_stats", "mean", lambda: jnp.zeros(features, jnp.float32))
        var = self.variable("batch_stats", "var", lambda: jnp.ones(features, jnp.float32))
        steps = self.variable("batch_stats", "steps", lambda: jnp.zeros((), jnp.int32))
        scale = self.param("scale", nn.initializers.ones, (features,), jnp.float32)
        bias = self.param("bias", nn.initializers.zeros, (features,), jnp.float32)
        x32 = x.astype(jnp.float32)
        sigma = jnp.sqrt(var.value + self.epsilon)
        if self.use_running_average:
            y = (x32 - mean.value) / sigma
        else:
            axes = tuple(range(x.ndim - 1))
            mu_b, var_b = jnp.mean(x32, axes), jnp.var(x32, axes)
            sigma_b = jnp.sqrt(var_b + self.epsilon)
            warm = steps.value >= self.warmup_steps
            r = jnp.where(warm, jnp.clip(sigma_b / sigma, 1.0 / self.rmax, self.rmax), 1.0)
            d = jnp.where(warm, jnp.clip((mu_b - mean.value) / sigma, -self.dmax, self.dmax), 0.0)
            y = (x32 - mu_b) / sigma_b * jax.lax.stop_gradient(r) + jax.lax.stop_gradient(d)
            if not self.is_initializing():
                mean.value = self.momentum * mean.value + (1.0 - self.momentum) * jax.lax.stop_gradient(mu_b)
                var.value = self.momentum * var.value + (1.0 - self.momentum) * jax.lax.stop_gradient(var_b)
                steps.value = steps.value + 1
        out = y * scale + bias
        return out if self.dtype is None else out.astype(self.dtype)


class MLP(nn.Module):
    """Fully connected network: `hidden_sizes` ReLU layers then a linear output of `out_dim`.

    With `layer_norm`, each hidden layer normalizes its pre-activations (LayerNorm: Ba, Kiros &
    Hinton 2016, arXiv:1607.06450, with a learned scale and offset) before the ReLU, as the critics
    of FastTD3 and FastSAC do.

    `dtype` is the dtype of the layers' computation (`jnp.bfloat16`: bf16 matrix products, as FastTD3's
    mixed precision); the parameters stay float32 (the master weights, which the optimizer updates)
    and the output is float32. None computes in the parameters' float32.

    `hidden_gain` and `out_gain` initialize the hidden and output kernels orthogonally with these gains
    (PPO's sqrt(2) and 0.01 or 1.0: [WM] Sec. 3.2); None keeps flax's LeCun normal. Biases start at zero.

    With `batch_renorm`, each hidden layer instead renormalizes its pre-activations over the batch
    (`BatchRenorm`, statistics in the `batch_stats` collection; CrossQ's critic): in training mode with
    `train` (batch statistics, the running ones updated: apply with `mutable=["batch_stats"]`), else with
    the running statistics. `renorm_warmup_steps` is `BatchRenorm.warmup_steps`.
    """

    hidden_sizes: Sequence[int]
    out_dim: int
    activation: str = "relu"
    layer_norm: bool = False
    dtype: Any = None
    hidden_gain: float | None = None
    out_gain: float | None = None
    batch_renorm: bool = False
    train: bool = False
    renorm_warmup_steps: int = 100_000

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        act = getattr(nn, self.activation)
        for size in self.hidden_sizes:
            x = nn.Dense(size, dtype=self.dtype, kernel_init=_kernel_init(self.hidden_gain))(x)
            if self.batch_renorm:
                x = BatchRenorm(not self.train, warmup_steps=self.renorm_warmup_steps, dtype=self.dtype)(x)
            x = act(nn.LayerNorm(dtype=self.dtype)(x) if self.layer_norm else x)
        out = nn.Dense(self.out_dim, dtype=self.dtype, kernel_init=_kernel_init(self.out_gain))(x)
        return out if self.dtype is None else out.astype(jnp.float32)

    @staticmethod
    def output_size(params: dict) -> int:
        """`out_dim` of an MLP from its own parameters (`{"Dense_0": ..., ..., "Dense_L": ...}`).

        The output layer is the Dense layer with the highest index; the width of its bias is `out_dim`.
        """
        dense = [name for name in params if name.startswith("Dense_")]
        last = max(dense, key=lambda name: int(name.rsplit("_", 1)[1]))
        return int(params[last]["bias"].shape[-1])


class QEnsemble(nn.Module):
    """`num_critics` independent Q-networks Q_i(s, a), parameters stacked on a leading axis.

    `__call__(obs [..., obs_dim], action [..., act_dim]) -> q [num_critics, ...]`, or with
    `num_outputs` N > 1 (a categorical critic's logits over N atoms) `[num_critics, ..., N]`.
    """

    hidden_sizes: Sequence[int]
    num_critics: int = 2
    num_outputs: int = 1
    layer_norm: bool = False
    dtype: Any = None  # the MLPs' compute dtype (None: float32)
    batch_renorm: bool = False  # MLP.batch_renorm: each critic keeps its own statistics
    train: bool = False  # MLP.train
    renorm_warmup_steps: int = 100_000

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        ensemble = nn.vmap(
            MLP,
            variable_axes={"params": 0, "batch_stats": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=0,
            axis_size=self.num_critics,
        )
        x = jnp.concatenate([obs, action], axis=-1)
        out = ensemble(self.hidden_sizes, self.num_outputs, layer_norm=self.layer_norm, dtype=self.dtype,
                       batch_renorm=self.batch_renorm, train=self.train,
                       renorm_warmup_steps=self.renorm_warmup_steps)(x)
        return out[..., 0] if self.num_outputs == 1 else out


class GaussianActor(nn.Module):
    """Pre-tanh Gaussian policy head: `obs [..., obs_dim] -> (mean, log_std)`, each `[..., act_dim]`.

    log_std is squashed smoothly into [LOG_STD_MIN, LOG_STD_MAX] (as in SAC reference code).
    """

    hidden_sizes: Sequence[int]
    act_dim: int
    layer_norm: bool = False
    dtype: Any = None  # the MLP's compute dtype (None: float32)

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        out = MLP(self.hidden_sizes, 2 * self.act_dim, layer_norm=self.layer_norm, dtype=self.dtype)(obs)
        mean, log_std = jnp.split(out, 2, axis=-1)
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (jnp.tanh(log_std) + 1.0)
        return mean, log_std

    @staticmethod
    def action_size(params: dict) -> int:
        """`act_dim` of a GaussianActor from its parameters (its MLP emits mean and log_std: 2 * act_dim)."""
        return MLP.output_size(params["params"]["MLP_0"]) // 2


class DeterministicActor(nn.Module):
    """Deterministic policy mu(s) = tanh(MLP(s)): `obs [..., obs_dim] -> action [..., act_dim]` in [-1, 1]."""

    hidden_sizes: Sequence[int]
    act_dim: int
    layer_norm: bool = False
    dtype: Any = None  # the MLP's compute dtype (None: float32)

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        return jnp.tanh(MLP(self.hidden_sizes, self.act_dim, layer_norm=self.layer_norm, dtype=self.dtype)(obs))

    @staticmethod
    def action_size(params: dict) -> int:
        """`act_dim` of a DeterministicActor from its parameters."""
        return MLP.output_size(params["params"]["MLP_0"])


def init_actor_critic(actor: nn.Module, critic: nn.Module, key: jax.Array, obs_dim: int, act_dim: int) -> tuple[Any, Any]:
    """Fresh `(actor_params, critic_params)` of an actor `obs -> ...` and a critic `(obs, action) -> q`.

    `key` is split once, the first half for the actor; the parameters depend only on the sizes.
    """
    actor_key, critic_key = jax.random.split(key)
    obs, action = jnp.zeros((1, obs_dim)), jnp.zeros((1, act_dim))
    return actor.init(actor_key, obs), critic.init(critic_key, obs, action)


def tanh_log_det_jacobian(u: jax.Array) -> jax.Array:
    """log |d tanh(u) / du| = log(1 - tanh(u)^2), summed over the last axis, computed stably.

    Uses log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)) (SAC paper, Appendix C, Eq. 21).
    `u [..., act_dim] -> [...]`.
    """
    return jnp.sum(2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u)), axis=-1)


def gaussian_log_prob(u: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """log N(u; mean, exp(log_std)^2) of a diagonal Gaussian, summed over the last axis -> `[...]`."""
    z = (u - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - _HALF_LOG_2PI, axis=-1)


def tanh_gaussian_sample(
    mean: jax.Array, log_std: jax.Array, key: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Reparameterized sample a = tanh(mean + std * eps) and its log-probability.

    log pi(a|s) = log N(u; mean, std) - sum_i log(1 - tanh(u_i)^2) (SAC paper, Eq. 21).
    Returns `(action [..., act_dim], log_prob [...])`; differentiable in mean and log_std.
    """
    eps = jax.random.normal(key, mean.shape, mean.dtype)
    u = mean + jnp.exp(log_std) * eps
    log_prob = gaussian_log_prob(u, mean, log_std) - tanh_log_det_jacobian(u)
    return jnp.tanh(u), log_prob
