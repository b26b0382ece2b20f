"""Running observation statistics as a pytree: `init / update / normalize`, all pure functions.

`RunningStats` holds the mean, the population variance (ddof = 0, as `np.var`) and the number of
observations seen, in float32. `update` merges a batch with the parallel formula of Chan, Golub
and LeVeque (1979) (Welford's update generalized to a batch), so one call with all rows equals
any split of the rows into successive calls, up to rounding:

    n = n_a + n_b,   delta = mean_b - mean_a
    mean = mean_a + delta * n_b / n
    M2   = M2_a + M2_b + delta^2 * n_a * n_b / n,      var = M2 / n     (M2 = var * count)

Before the first update (count 0) the stats are mean 0, var 1, so `normalize` is the identity
up to the clip. Every leaf is an array, so the state vmaps over seeds and checkpoints like any other.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


CLIP, EPS = 10.0, 1e-8
"""`normalize`'s defaults: the clip of the normalized observation and the variance's epsilon."""


class RunningStats(NamedTuple):
    mean: jax.Array  # float32 [obs_dim]
    var: jax.Array  # float32 [obs_dim], population variance of everything seen
    count: jax.Array  # float32 [], number of rows seen (float32 keeps counts beyond 2^31)


def init(obs_dim: int) -> RunningStats:
    """Stats of nothing: mean 0, var 1, count 0 (normalize is then the identity)."""
    return RunningStats(jnp.zeros(obs_dim, jnp.float32), jnp.ones(obs_dim, jnp.float32), jnp.float32(0.0))


def update(state: RunningStats, batch: jax.Array) -> RunningStats:
    """Merge `batch [N, obs_dim]` (N >= 1, static) into `state` (Chan et al. parallel combination)."""
    batch = jnp.asarray(batch, jnp.float32)
    if batch.ndim != 2 or batch.shape[-1] != state.mean.shape[-1] or batch.shape[0] < 1:
        raise ValueError(f"normalize.update: batch must be [N >= 1, {state.mean.shape[-1]}], got {batch.shape}")
    n_b = jnp.float32(batch.shape[0])
    mean_b = jnp.mean(batch, axis=0)
    var_b = jnp.mean(jnp.square(batch - mean_b), axis=0)  # two-pass within the batch: no cancellation
    n = state.count + n_b
    delta = mean_b - state.mean
    w_b = n_b / n
    mean = state.mean + delta * w_b
    # M2 / n written with weights in [0, 1]: nothing grows like count^2 in float32.
    var = state.var * (1.0 - w_b) + var_b * w_b + jnp.square(delta) * (1.0 - w_b) * w_b
    return RunningStats(mean, var, n)


def normalize(state: RunningStats, obs: jax.Array, clip: float = CLIP, eps: float = EPS) -> jax.Array:
    """clip((obs - mean) / sqrt(var + eps), -clip, clip); `obs [..., obs_dim]`, same shape out."""
    z = (obs - state.mean) * jax.lax.rsqrt(state.var + eps)
    return jnp.clip(z, -clip, clip)
