"""Ring replay buffer as a pytree on the device: `init / add / sample`.

The buffer is a `BufferState` (a NamedTuple of arrays), so it can be vmapped over
seeds, donated through `jax.jit`, and checkpointed like any other state. The
capacity is always explicit; `check_capacity` compares the bytes it needs against
the memory of the device before anything is allocated.
"""

from __future__ import annotations

import os
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class Transition(NamedTuple):
    """One environment transition (leading axes are batch axes, e.g. `[N]` or `[T, B]`).

    `terminated` stops bootstrapping; `truncated` (time limit) does not: the critic
    target bootstraps from `next_obs`, which is the *final* observation of the
    episode, never the first observation of the next one.
    """

    obs: jax.Array  # [..., obs_dim]
    action: jax.Array  # [..., act_dim]
    reward: jax.Array  # [...]
    next_obs: jax.Array  # [..., obs_dim]
    terminated: jax.Array  # [...] float32 in {0, 1}
    truncated: jax.Array  # [...] float32 in {0, 1}
    discount: jax.Array | None = None
    """[...] the factor of the bootstrap value of `next_obs` in the target, set by `n_step_transition`;
    None (what the buffer stores) means one step: `gamma * (1 - terminated)`."""


class BufferState(NamedTuple):
    data: Any  # pytree of arrays [capacity, ...]
    insert_pos: jax.Array  # int32 [], next row to write
    size: jax.Array  # int32 [], number of valid rows (<= capacity)


def transition_nbytes(example: Any) -> int:
    """Bytes of one row of a transition pytree (leaves without the leading axis)."""
    return int(sum(np.dtype(x.dtype).itemsize * int(np.prod(x.shape)) for x in jax.tree.leaves(example)))


def available_device_bytes(device: jax.Device | None = None) -> int:
    """Free memory of `device` in bytes (accelerator memory stats, or host RAM for CPU)."""
    device = device or jax.local_devices()[0]  # this process's (another process's has no memory stats here)
    stats = device.memory_stats() if hasattr(device, "memory_stats") else None
    if stats and "bytes_limit" in stats:
        return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - exotic platforms
        return 1 << 62


def check_capacity(capacity: int, example: Any, copies: int = 1, fraction: float = 0.8) -> int:
    """Raise a clear error if `copies` buffers of `capacity` rows would not fit in memory.

    Returns the number of bytes the buffers need.
    """
    if not isinstance(capacity, (int, np.integer)) or capacity <= 0:
        raise ValueError(f"buffer capacity must be a positive int, got capacity={capacity!r}")
    need = int(capacity) * transition_nbytes(example) * int(copies)
    have = available_device_bytes()
    if need > fraction * have:
        raise MemoryError(
            f"replay buffer of capacity={capacity} x {copies} copies needs {need / 2**30:.2f} GiB, "
            f"but only {have / 2**30:.2f} GiB is available on {jax.devices()[0].platform} "
            f"(allowed: at most {fraction:.0%} of it); lower buffer_size or num_seeds"
        )
    return need


def init(capacity: int, example: Any) -> BufferState:
    """Empty buffer with rows shaped like `example` (a pytree of single-row arrays)."""
    if not isinstance(capacity, (int, np.integer)) or capacity <= 0:
        raise ValueError(f"buffer capacity must be a positive int, got capacity={capacity!r}")
    data = jax.tree.map(lambda x: jnp.zeros((int(capacity),) + jnp.shape(x), jnp.asarray(x).dtype), example)
    return BufferState(data=data, insert_pos=jnp.int32(0), size=jnp.int32(0))


def capacity_of(state: BufferState) -> int:
    return int(jax.tree.leaves(state.data)[0].shape[0])


def add(state: BufferState, batch: Any) -> BufferState:
    """Write `batch` (pytree of `[N, ...]`) at the ring position, wrapping around.

    N must not exceed the capacity (rows would overwrite each other in one write).
    """
    capacity = capacity_of(state)
    n = jax.tree.leaves(batch)[0].shape[0]
    if n > capacity:
        raise ValueError(f"cannot add {n} rows to a buffer of capacity {capacity}")
    idx = (state.insert_pos + jnp.arange(n)) % capacity
    data = jax.tree.map(lambda buf, x: buf.at[idx].set(x.astype(buf.dtype)), state.data, batch)
    return BufferState(
        data=data,
        insert_pos=(state.insert_pos + n) % capacity,
        size=jnp.minimum(state.size + n, capacity),
    )


def sample(state: BufferState, key: jax.Array, batch_size: int) -> Any:
    """Uniformly sample `batch_size` rows (with replacement) from the valid part -> pytree `[batch_size, ...]`.

    Sampling from an empty buffer is a logic error of the caller; the training loop only
    samples after its warm-up has filled at least `batch_size` rows.
    """
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(state.size, 1))
    return jax.tree.map(lambda buf: buf[idx], state.data)


def sample_sequences(state: BufferState, key: jax.Array, batch_size: int, n: int, stride: int) -> Any:
    """`batch_size` runs of `n` successive steps of one environment -> pytree `[batch_size, n, ...]`.

    The loop adds the `stride` (= num_envs) transitions of each vectorized step together, so env e's
    step t sits `stride` rows after its step t - 1 (modulo the capacity). A run starts at a row drawn
    uniformly among those with n - 1 later steps already written: its age (rows since it was written)
    is in [(n - 1) * stride, size - 1]. The buffer must hold more than (n - 1) * stride rows.
    """
    capacity = capacity_of(state)
    lo = (n - 1) * stride
    age = jax.random.randint(key, (batch_size,), lo, jnp.maximum(state.size, lo + 1))
    start = state.insert_pos - 1 - age
    idx = (start[:, None] + stride * jnp.arange(n)[None, :]) % capacity  # [B, n]
    return jax.tree.map(lambda buf: buf[idx], state.data)


def n_step_transition(seq: Transition, gamma: Any) -> Transition:
    """Collapse runs `seq` (leaves `[B, n, ...]`) into n-step transitions `[B, ...]` (Sutton & Barto, Sec. 7.1).

    With m the steps up to and including the first that ends its episode (terminated or truncated),
    or n if none does:

        reward   = sum_{k < m} gamma^k r_k
        next_obs = next_obs_{m-1}          (the episode's final observation if it ended there)
        discount = gamma^m (1 - terminated_{m-1})

    so a return never crosses an episode end, a truncated run bootstraps from its final observation,
    and a terminated one does not bootstrap. `obs` and `action` are the first step's.
    """
    done = jnp.maximum(seq.terminated, seq.truncated)  # [B, n]
    n = done.shape[1]
    alive = jnp.cumprod(jnp.concatenate([jnp.ones_like(done[:, :1]), 1.0 - done[:, :-1]], axis=1), axis=1)
    powers = jnp.asarray(gamma, jnp.float32) ** jnp.arange(n + 1, dtype=jnp.float32)  # gamma^0 .. gamma^n
    reward = jnp.sum(alive * powers[:n] * seq.reward, axis=1)
    m = jnp.sum(alive, axis=1).astype(jnp.int32)  # in 1..n
    last = lambda x: jnp.take_along_axis(x, (m - 1).reshape((-1,) + (1,) * (x.ndim - 1)), axis=1)[:, 0]
    terminated = last(seq.terminated)
    return Transition(obs=seq.obs[:, 0], action=seq.action[:, 0], reward=reward, next_obs=last(seq.next_obs),
                      terminated=terminated, truncated=last(seq.truncated), discount=powers[m] * (1.0 - terminated))
