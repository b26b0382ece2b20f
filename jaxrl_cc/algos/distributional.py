"""Categorical return distributions for the off-policy critics (C51).

Reference: Bellemare, Dabney & Munos 2017, "A Distributional Perspective on Reinforcement
Learning" (arXiv:1707.06887): a critic outputs logits over N fixed atoms
z_j = v_min + j * (v_max - v_min) / (N - 1), j = 0..N-1; its Q-value is the mean of that
distribution. The Bellman target r + gamma z_j of each atom is clipped to [v_min, v_max] and
its probability split between the two neighbouring atoms (the projection Phi of Eq. 7,
Algorithm 1). FastTD3 (Seo et al. 2025) and FastSAC use it with N = 101.

Shapes: B is the batch, N the number of atoms; leading axes (e.g. critics) broadcast.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def support(num_atoms: int, v_min: jax.Array, v_max: jax.Array) -> jax.Array:
    """The atoms `z [N]`, evenly spaced from `v_min` to `v_max` (both included)."""
    if num_atoms < 2:
        raise ValueError(f"num_atoms={num_atoms!r} is not allowed: a categorical support needs >= 2 atoms")
    frac = jnp.arange(num_atoms, dtype=jnp.float32) / (num_atoms - 1)
    return v_min + frac * (v_max - v_min)


def mean(logits: jax.Array, z: jax.Array) -> jax.Array:
    """The expected value `sum_j softmax(logits)_j z_j` of `logits [..., N]`: `[...]`."""
    return jnp.sum(jax.nn.softmax(logits, axis=-1) * z, axis=-1)


def lower_mean_probs(logits: jax.Array, z: jax.Array) -> jax.Array:
    """Clipped double Q over distributions (FastTD3): per sample, the probabilities `[B, N]` of the
    critic whose distribution has the lower mean, from the critics' `logits [C, B, N]`."""
    lower = jnp.argmin(mean(logits, z), axis=0)  # [B]
    return jnp.take_along_axis(jax.nn.softmax(logits, axis=-1), lower[None, :, None], axis=0)[0]


def project(next_probs: jax.Array, reward: jax.Array, discount: jax.Array, z: jax.Array) -> jax.Array:
    """Phi T z: the target distribution `[B, N]` on the support `z [N]` (Eq. 7, Algorithm 1).

    Atom j of `next_probs [B, N]` moves to Tz_j = clip(reward + discount * z_j, v_min, v_max)
    (`reward [B]`, `discount [B]`: gamma, or 0 where the episode terminated); its probability goes
    to the two atoms around Tz_j, in proportion to closeness, all of it to one atom when Tz_j
    sits on it. Rows of the result sum to the rows of `next_probs`. No gradient flows through it.
    """
    num_atoms = z.shape[-1]
    v_min, v_max = z[0], z[-1]
    delta = (v_max - v_min) / (num_atoms - 1)
    tz = jnp.clip(reward[:, None] + discount[:, None] * z[None, :], v_min, v_max)  # [B, N]
    b = (tz - v_min) / delta  # fractional index of each moved atom, in [0, N - 1]
    lower = jnp.clip(jnp.floor(b), 0, num_atoms - 1)
    upper = jnp.clip(lower + 1, 0, num_atoms - 1)
    w_upper = b - lower  # 0 when b lands on an atom (then everything stays on `lower`)
    rows = jnp.broadcast_to(jnp.arange(tz.shape[0])[:, None], tz.shape)
    out = jnp.zeros_like(next_probs)
    out = out.at[rows, lower.astype(jnp.int32)].add((1.0 - w_upper) * next_probs)  # a scatter: O(B N) memory
    out = out.at[rows, upper.astype(jnp.int32)].add(w_upper * next_probs)
    return jax.lax.stop_gradient(out)


def cross_entropy(logits: jax.Array, target_probs: jax.Array) -> jax.Array:
    """`-sum_j p_j log softmax(logits)_j` of `logits [..., N]` against `target_probs [..., N]`: `[...]`."""
    return -jnp.sum(target_probs * jax.nn.log_softmax(logits, axis=-1), axis=-1)
