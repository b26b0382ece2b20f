"""MJX's Warp implementation (`impl="warp"`, MuJoCo Warp through warp-lang) against Gymnasium, as the JAX one is.

The same teacher-forced check as tests/test_locomotion.py (and Walker2d's in tests/test_env.py) with the
env built on Warp: Gymnasium states loaded with `reset_to`, one step, then 20 steps open loop, within the
JAX implementation's tolerances; and per-env perturbations under vmap giving the JAX implementation's
steps. These run where warp-lang is installed (mujoco-mjx's [warp] extra; Warp runs its kernels on the
CPU too); without it, only the option checks run. Ant and Humanoid read contact forces, which MJX
computes with impl="jax" only: refused, with the reason.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_cc.envs import make_env
from jaxrl_cc.perturb import Perturbation
from tests.test_locomotion import B, CASES, check_conformance

try:
    import warp  # noqa: F401

    HAS_WARP = True
except ImportError:
    HAS_WARP = False
needs_warp = pytest.mark.skipif(not HAS_WARP, reason="warp-lang is not installed (pip install 'mujoco-mjx[warp]')")
WARP_CASES = {**CASES, "walker2d": ("Walker2d-v5", 1e-3, 2e-4, ("reward_forward", "reward_ctrl", "reward_survive"))}


def test_impl_options_are_checked():
    with pytest.raises(ValueError, match=r"Hopper\(impl='wrap'\) is not allowed; allowed: jax, warp"):
        make_env("hopper", impl="wrap")
    with pytest.raises(ValueError, match=r"naconmax=64\) sizes MuJoCo Warp's buffers; it needs impl='warp'"):
        make_env("walker2d", naconmax=64)
    with pytest.raises(ValueError, match=r"Ant\(impl='warp'\): the task reads contact forces"):
        make_env("ant", impl="warp")
    if not HAS_WARP:
        with pytest.raises(ValueError, match=r"Hopper\(impl='warp'\) needs warp-lang, which is not installed"):
            make_env("hopper", impl="warp")


@needs_warp
@pytest.mark.parametrize("name", sorted(WARP_CASES))
def test_warp_physics_conforms_to_gymnasium(name):
    env = make_env(name, impl="warp", naconmax=8 * B)
    assert env.impl == "warp" and "impl='warp'" in repr(env)
    check_conformance(env, *WARP_CASES[name], name=name)


@needs_warp
def test_per_env_perturbations_step_as_with_jax():
    n = 4
    pert = Perturbation(mass_scale=jnp.linspace(0.5, 1.5, n), friction_scale=jnp.linspace(0.3, 1.0, n),
                        actuator_scale=jnp.full(n, 0.8))
    pert = jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x, jnp.float32), (n,)) if jnp.ndim(x) == 0 else x, pert)
    out = {}
    for impl, kw in (("jax", {}), ("warp", {"impl": "warp", "naconmax": 8 * n})):
        env = make_env("walker2d", **kw)

        def roll(keys, pert):
            s = jax.vmap(env.reset)(keys, pert)

            def body(s, k):
                s = jax.vmap(env.step)(s, jax.random.uniform(k, (n, env.action_size), minval=-1, maxval=1))
                return s, (s.obs, s.reward)

            return jax.lax.scan(body, s, jax.random.split(jax.random.PRNGKey(1), 20))[1]

        out[impl] = jax.device_get(jax.jit(roll)(jax.random.split(jax.random.PRNGKey(0), n), pert))
    # 20 steps of random actions: float32 on both sides, different solver arithmetic
    np.testing.assert_allclose(out["warp"][0], out["jax"][0], atol=2e-3)
    np.testing.assert_allclose(out["warp"][1], out["jax"][1], atol=2e-4)
    assert np.abs(np.diff(out["jax"][1][-1])).max() > 1e-3  # the perturbations differ per env, and matter


def test_select_keeps_the_stepped_states_shared_buffers_and_is_where_elsewhere():
    """`_mjx.select` (AutoReset's choice between the reset and the stepped state): `jnp.where` on every leaf of an
    ordinary state, bit for bit; no shared field without Warp."""
    from jaxrl_cc import _mjx

    env = make_env("point_mass")
    a, b = (jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(k), 4)) for k in (0, 1))
    pred = jnp.array([True, False, True, False])
    got = jax.vmap(_mjx.select)(pred, a, b)
    want = jax.vmap(lambda p, x, y: jax.tree.map(lambda u, v: jnp.where(p, u, v), x, y))(pred, a, b)
    for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert not _mjx.holds_vmap_leaf(a)


@needs_warp
@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_the_runner_trains_and_resumes_on_warp(tmp_path, algo):
    """`--impl warp` through run.py: the run trains its vmapped programs on Warp (AutoReset, the separate
    evaluation for PPO, the in-loop one for SAC, checkpoints), records the implementation in config.json,
    and resumes on it."""
    from jaxrl_cc import runs
    from tests.test_sharding import _load_script

    run = _load_script("run")
    # (total, eval_every, resumed total) in whole evaluation periods (SAC: after its 256-step warm-up)
    total = {"ppo": ("1024", "512", "2048"), "sac": ("1280", "512", "2304")}[algo]
    out = str(tmp_path / algo)
    common = ["--algo", algo, "--preset", "tiny", "--num-seeds", "2", "--impl", "warp", "--naconmax", "512",
              *(["--eval-in-loop"] if algo == "sac" else [])]  # evaluation rows stepped beside the training envs
    summary = run.main([*common, "--total-env-steps", total[0], "--eval-every", total[1], "--run-dir", out])
    cfg = runs.read_config(out)
    assert cfg["env_options"]["impl"] == "warp" and cfg["env_options"]["naconmax"] == 512
    assert len(summary["final_eval_return"]) == 2 and np.isfinite(summary["final_eval_return"]).all()
    resumed = run.main(["--resume", out, "--total-env-steps", total[2]])
    assert resumed["curve_env_steps"][-1] == int(total[2]) and np.isfinite(resumed["final_eval_return"]).all()
    assert runs.read_config(out)["env_options"]["impl"] == "warp"
