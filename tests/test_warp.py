"""MJX's Warp implementation (`impl="warp"`, MuJoCo Warp through warp-lang): options, each task's default, contact
forces, per-env perturbations under vmap giving the JAX implementation's steps, and the runner training on it.

Its conformance with Gymnasium, task by task beside the JAX implementation's, is tests/test_conformance.py.
These run where warp-lang is installed (mujoco-mjx's [warp] extra; Warp runs its kernels on the CPU too);
without it, only the option checks run.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_cc.envs import base, env_options, make_env
from jaxrl_cc.envs.perturb import Perturbation

try:
    import warp  # noqa: F401

    HAS_WARP = True
except ImportError:
    HAS_WARP = False
needs_warp = pytest.mark.skipif(not HAS_WARP, reason="warp-lang is not installed (pip install 'mujoco-mjx[warp]')")


def test_impl_options_are_checked_and_each_task_has_its_default():
    with pytest.raises(ValueError, match=r"Hopper\(impl='wrap'\) is not allowed; allowed: jax, warp"):
        make_env("hopper", impl="wrap")
    with pytest.raises(ValueError, match=r"naconmax=64\) sizes MuJoCo Warp's buffers; it needs impl='warp'"):
        make_env("walker2d", naconmax=64)
    assert {name: base.default_impl(name) for name in base.env_names()} == {
        "walker2d": "jax", "hopper": "jax", "halfcheetah": "jax", "ant": "warp", "humanoid": "warp", "point_mass": "jax"}
    if not HAS_WARP:
        with pytest.raises(ValueError, match=r"Ant\(impl='warp'\) needs warp-lang, which is not installed"):
            make_env("ant")


@needs_warp
def test_contact_forces_are_warps_own_after_the_step_and_zero_at_reset():
    """Ant on Warp (its default): `cfrc_ext` after a step with contacts is MuJoCo's, within float32 (Gymnasium's
    observation holds it, clipped); a fresh state's is zero, as after Gymnasium's reset. Warp compiled its
    kernels into the session's cache (tests/conftest.py: WARP_CACHE_PATH, a fresh folder as XLA's)."""
    import os

    from jaxrl_cc.evaluation import conformance as ref

    env = make_env("ant", naconmax=8 * 4)
    states = ref.collect_states(4, seed=2, env_id="Ant-v5", every=5)
    start = jax.vmap(env.reset_to)(jnp.asarray(states["qpos"], jnp.float32), jnp.asarray(states["qvel"], jnp.float32))
    assert float(jnp.abs(start.data.cfrc_ext).max()) == 0.0
    out = jax.jit(jax.vmap(env.step))(start, jnp.asarray(states["action"]))
    assert float(jnp.abs(out.data.cfrc_ext).max()) > 1.0  # contacts push on the legs
    np.testing.assert_allclose(np.asarray(out.obs), ref.gym_one_step(states, "Ant-v5")["obs"], atol=1e-3)
    folder = os.path.realpath(os.environ["WARP_CACHE_PATH"])
    assert os.path.realpath(warp.config.kernel_cache_dir).startswith(folder) and os.listdir(folder)


@needs_warp
@pytest.mark.slow  # Walker2d on both implementations: ~40 s on a 2-core CPU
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
    from jaxrl_cc.envs import _mjx

    env = make_env("point_mass")
    a, b = (jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(k), 4)) for k in (0, 1))
    pred = jnp.array([True, False, True, False])
    got = jax.vmap(_mjx.select)(pred, a, b)
    want = jax.vmap(lambda p, x, y: jax.tree.map(lambda u, v: jnp.where(p, u, v), x, y))(pred, a, b)
    for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert not _mjx.holds_vmap_leaf(a)


@needs_warp
@pytest.mark.parametrize("algo,env", [pytest.param("ppo", "walker2d", marks=pytest.mark.slow),  # ~40 s each
                                      pytest.param("sac", "walker2d", marks=pytest.mark.slow), ("sac", "ant")])
def test_the_runner_trains_and_resumes_on_warp(tmp_path, algo, env):
    """`--impl warp` through run.py (Ant: its default, without the flag): the run trains its vmapped programs on
    Warp (AutoReset, the separate evaluation for PPO, the in-loop one for SAC, checkpoints), records the
    implementation in config.json, and resumes on it (Walker2d's runs, with the slow tests: a resume costs as
    much again; `test_runs_without_impl_in_config_ran_jax_and_resume_so` checks what Ant's resumes read)."""
    from jaxrl_cc.runs import folder as runs
    from tests.test_sharding import _load_script

    run = _load_script("run")
    # (total, eval_every, resumed total) in whole evaluation periods (SAC: after its 256-step warm-up)
    total = {"ppo": ("1024", "512", "2048"), "sac": ("1280", "512", "2304")}[algo]
    out = str(tmp_path / algo)
    common = ["--algo", algo, "--env", env, "--preset", "tiny", "--num-seeds", "2", "--naconmax", "512",
              *(["--impl", "warp"] if env == "walker2d" else []),
              *(["--eval-in-loop"] if algo == "sac" else [])]  # evaluation rows stepped beside the training envs
    summary = run.main([*common, "--total-env-steps", total[0], "--eval-every", total[1], "--run-dir", out])
    cfg = runs.read_config(out)
    assert cfg["env_options"]["impl"] == "warp" and cfg["env_options"]["naconmax"] == 512
    assert len(summary["final_eval_return"]) == 2 and np.isfinite(summary["final_eval_return"]).all()
    if env == "ant":
        return
    resumed = run.main(["--resume", out, "--total-env-steps", total[2]])
    assert resumed["curve_env_steps"][-1] == int(total[2]) and np.isfinite(resumed["final_eval_return"]).all()
    assert runs.read_config(out)["env_options"]["impl"] == "warp"


def test_runs_without_impl_in_config_ran_jax_and_resume_so():
    """config.json names `impl` where it is not "jax" or the task's default is another; absent, a run ran "jax"
    (runs saved before the option), and is rebuilt so, on Ant too, whose default is Warp."""
    from jaxrl_cc.runs import folder as runs, runner

    assert env_options("ant", "highest") == {"physics_precision": "highest", "impl": "warp", "naconmax": None,
                                                    "njmax": None}
    assert env_options("ant", "highest", "jax") == {"physics_precision": "highest", "impl": "jax"}
    assert env_options("walker2d", "highest") == {"physics_precision": "highest"}
    old = {"env": "ant", "env_options": {"physics_precision": "highest"}}
    assert runs.saved_env_options(old) == {"physics_precision": "highest", "impl": "jax"}
    assert runs.saved_env_options({"env": "walker2d", "env_options": {"physics_precision": "highest"}}) == {
        "physics_precision": "highest"}

