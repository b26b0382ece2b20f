"""Hopper-v5 and HalfCheetah-v5 on MJX against Gymnasium's CPU tasks (float64), teacher-forced as for Walker2d
(tests/test_env.py): Gymnasium states loaded with `reset_to`, one step with Gymnasium's next action,
observation / reward / terminated / reward terms compared; then 20 steps open loop.

Tolerances: MJX runs in float32, Gymnasium in float64. One step of Hopper (RK4, dt 0.008) stays within
1e-3 on observations (clipped velocities) and 2e-4 on rewards, as Walker2d does. HalfCheetah (Euler,
timestep 0.01, dt 0.05) has unclipped velocities up to ~15 and a reward of dx / 0.05, so its
float32 rounding reaches a few 1e-4 on velocities: 2e-3 on observations, 1e-3 on rewards. Open loop,
errors compound; the bound grows by one tolerance per step.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_cc import conformance as ref
from jaxrl_cc.envs import make_env

B = 16
CASES = {
    # name: (Gymnasium id, obs tolerance, reward tolerance, reward terms compared)
    "hopper": ("Hopper-v5", 1e-3, 2e-4, ("reward_forward", "reward_ctrl", "reward_survive", "x_velocity")),
    "halfcheetah": ("HalfCheetah-v5", 2e-3, 1e-3, ("reward_forward", "reward_ctrl", "x_velocity")),
}
HEALTH_MARGIN = 1e-3


def _near_health_limit(env, qpos, qvel):
    """Hopper's health test within HEALTH_MARGIN of a bound (float32 may then decide otherwise)."""
    if not env.terminate_when_unhealthy:
        return False
    state = np.concatenate([qpos[2:], qvel])
    gaps = [abs(qpos[1] - env.healthy_z_range[0]), *(abs(qpos[2] - v) for v in env.healthy_angle_range),
            *(np.abs(state - v).min() for v in getattr(env, "healthy_state_range", ()))]
    return min(gaps) < HEALTH_MARGIN


@pytest.mark.slow  # each task's MJX step compiles in ~10 s on a 2-core CPU; Walker2d's conformance runs by default
@pytest.mark.parametrize("name", list(CASES))
def test_one_step_and_open_loop_conformance(name):
    check_conformance(make_env(name), *CASES[name], name=name)


def check_conformance(env, env_id, obs_atol, rew_atol, terms, name):
    """B Gymnasium states stepped once by `env`, then 20 steps open loop, against Gymnasium (module docstring)."""
    step = ref.batched_step(env)  # one program for reset and stepped states
    states = ref.collect_states(B, seed=5, env_id=env_id, every=5)
    assert (np.abs(states["action"]) > 1).any(), "some actions must lie outside [-1, 1]"
    start = jax.vmap(env.reset_to)(jnp.asarray(states["qpos"], jnp.float32), jnp.asarray(states["qvel"], jnp.float32))
    out = jax.device_get(step(start, jnp.asarray(states["action"])))
    for i in range(B):
        g_obs, g_rew, g_term, g_info = ref.step_from(states["qpos"][i], states["qvel"][i], states["action"][i][None],
                                                     env_id=env_id)
        np.testing.assert_allclose(out.obs[i], g_obs[0], atol=obs_atol, err_msg=f"{name} obs, state {i}")
        np.testing.assert_allclose(out.reward[i], g_rew[0], atol=rew_atol, err_msg=f"{name} reward, state {i}")
        for key in terms:
            np.testing.assert_allclose(out.info[key][i], g_info[0][key], atol=rew_atol, err_msg=f"{name} {key}")
        if not _near_health_limit(env, np.asarray(out.data.qpos[i], np.float64), np.asarray(out.data.qvel[i], np.float64)):
            assert bool(out.terminated[i]) == bool(g_term[0]), f"{name} terminated, state {i}"
    assert not out.truncated.any() and not out.info["nonfinite"].any()
    # open loop: 20 steps from one reset-noise state under the same actions, the batch's rows all alike
    rng = np.random.default_rng(7)
    qpos0 = np.asarray(env.init_qpos, np.float64) + rng.uniform(-5e-3, 5e-3, env.mj_model.nq)
    qvel0 = rng.uniform(-5e-3, 5e-3, env.mj_model.nv)
    actions = rng.uniform(-1.2, 1.2, (20, env.action_size)).astype(np.float32)
    g_obs, g_rew, g_term, _ = ref.step_from(qpos0, qvel0, actions, env_id=env_id)
    state = jax.vmap(env.reset_to)(jnp.tile(jnp.asarray(qpos0, jnp.float32), (B, 1)),
                                   jnp.tile(jnp.asarray(qvel0, jnp.float32), (B, 1)))
    for t in range(20):
        state = step(state, jnp.tile(jnp.asarray(actions[t]), (B, 1)))
        np.testing.assert_allclose(np.asarray(state.obs[0]), g_obs[t], atol=obs_atol * (1 + t), err_msg=f"{name} t={t}")
        np.testing.assert_allclose(float(state.reward[0]), g_rew[t], atol=rew_atol * (1 + t) * 5, err_msg=f"{name} t={t}")
        assert bool(state.terminated[0]) == bool(g_term[t])


def test_sizes_resets_and_options_follow_gymnasium():
    import gymnasium as gym

    for name, (env_id, *_) in CASES.items():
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


def _contact_during_step(env_id, qpos, qvel, action):
    """Whether MuJoCo (C, float64) has a contact at any physics step of one env step from (qpos, qvel)."""
    import gymnasium as gym
    import mujoco

    genv = gym.make(env_id)
    u = genv.unwrapped
    ref.load_state(genv, qpos, qvel)
    u.data.ctrl[:] = action
    touched = False
    for _ in range(u.frame_skip):
        mujoco.mj_step(u.model, u.data)
        touched |= u.data.ncon > 0
    genv.close()
    return touched


@pytest.mark.slow  # Ant's MJX step compiles in ~90 s on a 2-core CPU
def test_ant_conformance_and_where_mjx_departs_from_mujoco():
    """Ant-v5 one step from Gymnasium states: within float32 rounding where no contact arises during the
    step; where one does, MJX's own step departs from MuJoCo's (the same gap with MJX alone, outside
    jaxrl_cc: docs/environment.md), bounded here by what was measured (positions 5.4e-3, velocities 0.45,
    clipped contact forces 1.0, the width of their clip, rewards 0.064, on 11 of 16 states)."""
    env = make_env("ant")
    step = ref.batched_step(env)  # one program for reset and stepped states
    states = ref.collect_states(B, seed=5, env_id="Ant-v5", every=5)
    start = jax.vmap(env.reset_to)(jnp.asarray(states["qpos"], jnp.float32), jnp.asarray(states["qvel"], jnp.float32))
    out = jax.device_get(step(start, jnp.asarray(states["action"])))
    free, contact_err = 0, []
    for i in range(B):
        g_obs, g_rew, g_term, g_info = ref.step_from(states["qpos"][i], states["qvel"][i], states["action"][i][None],
                                                     env_id="Ant-v5")
        err = np.abs(out.obs[i] - g_obs[0])
        if not _contact_during_step("Ant-v5", states["qpos"][i], states["qvel"][i], states["action"][i]):
            free += 1
            assert err.max() < 1e-4, (i, err.max())
            np.testing.assert_allclose(out.reward[i], g_rew[0], atol=1e-5)
        else:
            contact_err.append((err[:13].max(), err[13:27].max(), err[27:].max(), abs(out.reward[i] - g_rew[0])))
        assert bool(out.terminated[i]) == bool(g_term[0])
    assert 0 < free < B  # both kinds of states were checked
    pos, vel, force, rew = np.max(contact_err, axis=0)
    print(f"Ant, {len(contact_err)} states with a contact: max error pos {pos:.2g}, vel {vel:.2g}, forces {force:.2g}, "
          f"reward {rew:.2g}")
    assert pos < 0.01 and vel < 1.0 and force <= 1.0 + 1e-6 and rew < 0.5


@pytest.mark.slow  # Humanoid's MJX step compiles in ~3 minutes on a 2-core CPU
def test_humanoid_conformance_with_newton_in_place_of_pgs():
    """Humanoid-v5 one step from Gymnasium states (Gymnasium with its own PGS solver; MJX with Newton):
    positions and velocities within float32 rounding, the com-based parts (cinert, cvel, actuator and
    contact forces, magnitudes up to ~100) within 0.1, rewards within 1e-3, terminated equal."""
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
    with pytest.raises(ValueError, match=r"Humanoid\(solver='pgs'\) is not allowed; allowed: newton, cg \(MJX has no PGS\)"):
        make_env("humanoid", solver="pgs")


def test_every_gymnasium_task_names_its_gymnasium_id_for_the_cross_check():
    from jaxrl_cc.study import interface

    ids = {name: interface.gymnasium_id(name) for name in ("walker2d", "hopper", "halfcheetah", "ant", "humanoid")}
    assert ids == {"walker2d": "Walker2d-v5", "hopper": "Hopper-v5", "halfcheetah": "HalfCheetah-v5", "ant": "Ant-v5",
                   "humanoid": "Humanoid-v5"}
    assert interface.gymnasium_id("point_mass") == ""


def test_the_fast_preset_sizes_its_support_to_the_task():
    import tyro

    from jaxrl_cc import presets, runner
    from jaxrl_cc.spec import RunSpec

    for algo in ("td3", "sac"):
        assert (presets.algo_config(algo, "fast").v_min, presets.algo_config(algo, "fast").v_max) == (-20.0, 250.0)
        cheetah = presets.algo_config(algo, "fast", "halfcheetah")
        assert (cheetah.v_min, cheetah.v_max) == presets.FAST_SUPPORT["halfcheetah"] == (-50.0, 450.0)
    assert presets.algo_config("td3", "default", "halfcheetah") == presets.algo_config("td3", "default")
    plan = runner.resolve(tyro.cli(RunSpec, args=["--algo", "td3", "--preset", "fast", "--env", "hopper"]).validate())
    assert (plan.resolved["algo_config"]["v_min"], plan.resolved["algo_config"]["v_max"]) == (-20.0, 150.0)
