"""MJX's RK4 stages compiled rolled (`jaxrl_cc.envs._mjx.set_rk4_unroll`): the same states bit for bit as MJX's
own unrolled stages, on a small RK4 model (a damped, driven double pendulum), and the setting reaches
the traced program."""

import jax
import jax.extend
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxrl_cc.envs import _mjx
from jaxrl_cc.envs._mjx import mjx

XML = """
<mujoco>
  <option integrator="RK4" timestep="0.01"/>
  <worldbody>
    <body pos="0 0 1">
      <joint name="a" type="hinge" axis="0 1 0" damping="0.1"/>
      <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.05"/>
      <body pos="0.5 0 0">
        <joint name="b" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0.6 0 0" size="0.05"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor joint="a" gear="5"/></actuator>
</mujoco>
"""


def _scan_unrolls(fn, *args):
    """The `unroll` of every scan in the jaxpr of `fn(*args)`, nested ones included."""
    found = []

    def walk(jaxpr):
        for eqn in jaxpr.eqns:
            if eqn.primitive.name == "scan":
                found.append(eqn.params["unroll"])
            for sub in jax.extend.core.jaxprs_in_params(eqn.params):
                walk(sub)

    walk(jax.make_jaxpr(fn)(*args).jaxpr)
    return found


def test_rolled_rk4_stages_give_the_same_states_bit_for_bit():
    m = mjx.put_model(mujoco.MjModel.from_xml_string(XML))
    d = mjx.make_data(m).replace(qpos=jnp.array([0.3, -0.5]), ctrl=jnp.array([0.7]))

    def rollout():  # a new function each time: jit caches its traces by the function
        return lambda d: jax.lax.scan(lambda d, _: (mjx.step(m, d), d.qpos), d, None, length=10)[1]

    def unrolls():
        return _scan_unrolls(lambda m, d: mjx.step(m, d), m, d)

    before = _mjx.rk4_unroll()
    try:
        assert _mjx.set_rk4_unroll(1) == 1
        assert 3 not in unrolls()
        rolled = np.asarray(jax.jit(rollout())(d))
        _mjx.set_rk4_unroll(3)
        assert 3 in unrolls()
        unrolled = np.asarray(jax.jit(rollout())(d))
    finally:
        _mjx.set_rk4_unroll(before)
    assert np.abs(rolled).max() > 0.1 and np.isfinite(rolled).all()
    np.testing.assert_array_equal(rolled, unrolled)
    with pytest.raises(ValueError, match="rk4 unroll=0 is not allowed"):
        _mjx.set_rk4_unroll(0)


def test_walker2d_integrates_with_rk4_rolled_by_default():
    from jaxrl_cc.envs.walker2d import Walker2d

    assert Walker2d().mj_model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert _mjx.rk4_unroll() == 1
