"""Gradients flow through MJX's physics (what notebooks/04_grad_through_mjx.ipynb builds on, on Walker2d): on the
small RK4 model of tests/test_rk4.py, forward-mode derivatives of a 10-step rollout equal central differences."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxrl_cc.envs._mjx import mjx
from tests.test_rk4 import XML


def test_jvp_of_a_rollout_equals_central_differences():
    m = mjx.put_model(mujoco.MjModel.from_xml_string(XML))
    d = mjx.make_data(m).replace(qpos=jnp.array([0.3, -0.5]))

    def final_state(ctrl):  # [1] -> qpos and qvel after 10 steps (0.1 s) under a constant control
        end = jax.lax.scan(lambda d, _: (mjx.step(m, d), None), d.replace(ctrl=ctrl), None, length=10)[0]
        return jnp.concatenate([end.qpos, end.qvel])

    along = jax.jit(lambda u, v: jax.jvp(final_state, (u,), (v,)))  # one program: the state and its tangent
    u, v, h = jnp.array([0.7]), jnp.array([1.0]), 1e-2
    state, tangent = along(u, v)
    central = (np.asarray(along(u + h * v, v)[0]) - np.asarray(along(u - h * v, v)[0])) / (2 * h)
    assert np.isfinite(tangent).all() and np.abs(tangent).max() > 1e-2  # the control moves the pendulum
    np.testing.assert_allclose(tangent, central, rtol=1e-3, atol=1e-5)  # seen: within 2e-5 relative
