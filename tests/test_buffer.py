import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_cc.algos import buffer as rb


def _rows(start, n):
    x = jnp.arange(start, start + n, dtype=jnp.float32)
    return rb.Transition(x[:, None] * jnp.ones((1, 3)), x[:, None] * jnp.ones((1, 2)), x, x[:, None] + jnp.zeros((1, 3)), x * 0, x * 0)


def test_add_wraps_around_and_keeps_newest():
    buf = rb.init(5, jax.tree.map(lambda x: x[0], _rows(0, 1)))
    buf = rb.add(buf, _rows(0, 3))
    assert int(buf.size) == 3 and int(buf.insert_pos) == 3
    buf = rb.add(buf, _rows(3, 4))  # 7 rows into capacity 5: rows 5, 6 overwrite 0, 1
    assert int(buf.size) == 5 and int(buf.insert_pos) == 2
    np.testing.assert_array_equal(np.asarray(buf.data.reward), [5, 6, 2, 3, 4])


def test_sample_only_valid_rows_and_uniform():
    buf = rb.init(100, jax.tree.map(lambda x: x[0], _rows(0, 1)))
    buf = rb.add(buf, _rows(1, 10))  # rewards 1..10, rows 10..99 are empty zeros
    batch = jax.jit(rb.sample, static_argnums=2)(buf, jax.random.PRNGKey(0), 5000)
    r = np.asarray(batch.reward)
    assert r.min() >= 1 and r.max() <= 10
    counts = np.bincount(r.astype(int), minlength=11)[1:]
    assert counts.min() > 400 and counts.max() < 600  # uniform: 500 +- 100
    np.testing.assert_array_equal(np.asarray(batch.obs[:, 0]), r)  # rows stay aligned across fields


def test_add_under_jit_with_donation():
    add = jax.jit(rb.add, donate_argnums=0)
    buf = rb.init(8, jax.tree.map(lambda x: x[0], _rows(0, 1)))
    for i in range(5):
        buf = add(buf, _rows(3 * i, 3))
    assert int(buf.size) == 8 and int(buf.insert_pos) == 15 % 8


def test_capacity_is_checked_against_memory():
    example = jax.tree.map(lambda x: x[0], _rows(0, 1))
    with pytest.raises(MemoryError, match="capacity=1000000000000"):
        rb.check_capacity(10**12, example)
    with pytest.raises(ValueError, match="capacity"):
        rb.init(0, example)
    assert rb.check_capacity(1000, example, copies=2) == 1000 * 2 * rb.transition_nbytes(example)
