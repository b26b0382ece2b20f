"""Hopper, HalfCheetah, Ant and Humanoid: sizes, resets and options against Gymnasium's tasks, Humanoid's
solver and reward terms, the cross-check ids and the fast preset's support.

Their conformance with Gymnasium (one step teacher-forced, 20 steps open loop) on both MJX implementations is
tests/test_conformance.py.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_cc.evaluation import conformance as ref
from jaxrl_cc.envs import make_env

B = 16
CASES = {"hopper": "Hopper-v5", "halfcheetah": "HalfCheetah-v5", "ant": "Ant-v5", "humanoid": "Humanoid-v5"}


def test_sizes_resets_and_options_follow_gymnasium():
    import gymnasium as gym

    for name, env_id in CASES.items():
        env, genv = make_env(name), gym.make(env_id)
        assert (env.observation_size, env.action_size) == (genv.observation_space.shape[0], genv.action_space.shape[0])
        assert env.dt == pytest.approx(genv.unwrapped.dt) and env.max_episode_steps == genv.spec.max_episode_steps
        genv.close()
    cheetah = make_env("halfcheetah")
    qpos, qvel = jax.vmap(lambda k: cheetah._reset_state(*jax.random.split(k), 0.1))(
        jax.random.split(jax.random.PRNGKey(0), 4096))
    assert float(jnp.abs(qpos - cheetah.init_qpos).max()) <= 0.1  # uniform positions
    assert float(qvel.std()) == pytest.approx(0.1, rel=0.05) and float(jnp.abs(qvel).max()) > 0.2  # normal velocities
    with pytest.raises(ValueError, match=r"Hopper\(healthy_angle_range=\(0.2, -0.2\)\) needs finite low < high"):
        make_env("hopper", healthy_angle_range=(0.2, -0.2))
    with pytest.raises(ValueError, match=r"HalfCheetah\(frame_skip=0\) must be an int >= 1"):
        make_env("halfcheetah", frame_skip=0)


@pytest.mark.slow  # beside tests/test_conformance.py's check of Humanoid on Warp, its default
def test_humanoid_conformance_with_newton_in_place_of_pgs():
    """Humanoid-v5 one step from Gymnasium states (Gymnasium with its own PGS solver; MJX with Newton, on its
    default implementation): positions and velocities within float32 rounding, the com-based parts (cinert,
    cvel, actuator and contact forces, magnitudes up to ~2,000) within 0.1, each reward term within 1e-3,
    terminated equal."""
    env = make_env("humanoid")
    assert env.mj_model.opt.solver == 2  # mjSOL_NEWTON
    step = ref.batched_step(env)  # one program for reset and stepped states
    states = ref.collect_states(B, seed=5, env_id="Humanoid-v5", every=3)
    start = jax.vmap(env.reset_to)(jnp.asarray(states["qpos"], jnp.float32), jnp.asarray(states["qvel"], jnp.float32))
    out = jax.device_get(step(start, jnp.asarray(states["action"])))
    nq, nv = env.mj_model.nq - 2, env.mj_model.nv
    for i in range(B):
        g_obs, g_rew, g_term, g_info = ref.step_from(states["qpos"][i], states["qvel"][i], states["action"][i][None],
                                                     env_id="Humanoid-v5")
        err = np.abs(out.obs[i] - g_obs[0])
        assert err[:nq + nv].max() < 1e-3 and err[nq + nv:].max() < 0.1, (i, err[:nq + nv].max(), err[nq + nv:].max())
        np.testing.assert_allclose(out.reward[i], g_rew[0], atol=1e-3)
        for key in ("reward_forward", "reward_ctrl", "reward_contact", "reward_survive", "x_velocity"):
            np.testing.assert_allclose(out.info[key][i], g_info[0][key], atol=1e-3, err_msg=key)
        assert bool(out.terminated[i]) == bool(g_term[0])
    with pytest.raises(ValueError, match=r"Humanoid\(solver='pgs'\) is not allowed; allowed: newton, cg \(MJX has no PGS"):
        make_env("humanoid", solver="pgs")


def test_every_gymnasium_task_names_its_gymnasium_id_for_the_cross_check():
    from jaxrl_cc.study import interface

    ids = {name: interface.gymnasium_id(name) for name in ("walker2d", "hopper", "halfcheetah", "ant", "humanoid")}
    assert ids == {"walker2d": "Walker2d-v5", "hopper": "Hopper-v5", "halfcheetah": "HalfCheetah-v5", "ant": "Ant-v5",
                   "humanoid": "Humanoid-v5"}
    assert interface.gymnasium_id("point_mass") == ""


def test_the_fast_preset_sizes_its_support_to_the_task():
    import tyro

    from jaxrl_cc.runs import runner
    from jaxrl_cc.training import presets
    from jaxrl_cc.runs.spec import RunSpec

    for algo in ("td3", "sac"):
        assert (presets.algo_config(algo, "fast").v_min, presets.algo_config(algo, "fast").v_max) == (-20.0, 250.0)
        cheetah = presets.algo_config(algo, "fast", "halfcheetah")
        assert (cheetah.v_min, cheetah.v_max) == presets.FAST_SUPPORT["halfcheetah"] == (-50.0, 450.0)
    assert presets.algo_config("td3", "default", "halfcheetah") == presets.algo_config("td3", "default")
    plan = runner.resolve(tyro.cli(RunSpec, args=["--algo", "td3", "--preset", "fast", "--env", "hopper"]).validate())
    assert (plan.resolved["algo_config"]["v_min"], plan.resolved["algo_config"]["v_max"]) == (-20.0, 150.0)
