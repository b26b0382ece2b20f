"""Walker2d-v5 on MJX: conformance against Gymnasium's CPU env, semantics, jit/vmap, errors.

Tolerances (float32 MJX vs float64 MuJoCo): one env step is 4 RK4 steps of 0.002 s, each
with 4 constraint solves. float32 rounding is ~1.2e-7 relative; velocities reach ~10 and
joint accelerations ~1e3, so one step leaves ~1e-5 absolute error in qvel and ~1e-7 in
qpos; the contact solver (tolerance 1e-8, its iterations counted differently in float32)
adds ~1e-5. We observed at most ~1e-4 on the observation and ~4e-6 on the reward, and
allow OBS_ATOL = 1e-3 (10x margin) and REWARD_ATOL = 2e-4: reward = dx/dt with dt=0.008,
so a 1e-6 error in x already costs 1.25e-4.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxrl_cc.envs import perturb
from jaxrl_cc.envs.point_mass import PointMass
from jaxrl_cc.envs.walker2d import Walker2d
from jaxrl_cc.envs.wrappers import AutoReset
from tests import gym_reference as ref

B = 16  # every batched call in this file uses this batch size -> one compilation
OBS_ATOL = 1e-3
REWARD_ATOL = 2e-4
HEALTH_MARGIN = 1e-3


def _neutral(n=B):
    """The neutral Perturbation for n envs: every batched state of this file carries one, so nominal
    and perturbed steps are one compiled program (neutral equals no perturbation bit for bit:
    tests/test_robustness.py::test_severity_zero_equals_nominal_exactly)."""
    return jax.tree.map(lambda x: jnp.full((n,), x), perturb.neutral())


def _reset_batch(env, qpos, qvel):
    return jax.vmap(env.reset_to)(jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32), _neutral(len(qpos)))


def _random_batch(env, key):
    return jax.vmap(env.reset)(jax.random.split(key, B), _neutral())


def _near_health_limit(qpos, env):
    z, angle = qpos[1], qpos[2]
    limits = [*env.healthy_z_range]
    alimits = [*env.healthy_angle_range]
    return min(abs(z - v) for v in limits) < HEALTH_MARGIN or min(abs(angle - v) for v in alimits) < HEALTH_MARGIN


@pytest.fixture(scope="module")
def states():
    return ref.collect_states(2 * B, seed=3)


def test_one_step_conformance(walker, batched_step, states):
    """States from Gymnasium rollouts, loaded with reset_to, stepped once with the same action."""
    assert (np.abs(states["action"]) > 1).any(), "some actions must lie outside [-1, 1]"
    n_unhealthy = 0
    for start in range(0, 2 * B, B):
        sl = slice(start, start + B)
        out = batched_step(_reset_batch(walker, states["qpos"][sl], states["qvel"][sl]), jnp.asarray(states["action"][sl]))
        for i in range(B):
            j = start + i
            g_obs, g_rew, g_term, g_info = ref.step_from(states["qpos"][j], states["qvel"][j], states["action"][j][None])
            np.testing.assert_allclose(np.asarray(out.obs[i]), g_obs[0], atol=OBS_ATOL, err_msg=f"obs, state {j}")
            np.testing.assert_allclose(float(out.reward[i]), g_rew[0], atol=REWARD_ATOL, err_msg=f"reward, state {j}")
            for key in ("reward_forward", "reward_ctrl", "reward_survive", "x_velocity"):
                np.testing.assert_allclose(float(out.info[key][i]), g_info[0][key], atol=REWARD_ATOL, err_msg=key)
            qpos_after = np.concatenate([[g_info[0]["x_position"]], g_obs[0][:8]])
            if not _near_health_limit(qpos_after, walker):
                assert bool(out.terminated[i]) == bool(g_term[0]), f"terminated, state {j}"
            n_unhealthy += int(g_term[0])
    assert not bool(out.truncated.any())


def test_open_loop_20_steps(walker, batched_step):
    """20 steps from the same reset state under the same actions stay together."""
    rng = np.random.default_rng(7)
    qpos0 = np.asarray(walker.init_qpos) + rng.uniform(-5e-3, 5e-3, 9)
    qvel0 = rng.uniform(-5e-3, 5e-3, 9)
    actions = rng.uniform(-1.2, 1.2, (20, 6)).astype(np.float32)
    g_obs, g_rew, g_term, _ = ref.step_from(qpos0, qvel0, actions)
    state = _reset_batch(walker, np.tile(qpos0, (B, 1)), np.tile(qvel0, (B, 1)))
    for t in range(20):
        state = batched_step(state, jnp.tile(jnp.asarray(actions[t]), (B, 1)))
        # Errors compound over the horizon: allow 1e-3 per step of drift.
        np.testing.assert_allclose(np.asarray(state.obs[0]), g_obs[t], atol=OBS_ATOL * (1 + t), err_msg=f"t={t}")
        np.testing.assert_allclose(float(state.reward[0]), g_rew[t], atol=REWARD_ATOL * (1 + t) * 5, err_msg=f"t={t}")
        assert bool(state.terminated[0]) == bool(g_term[t])


def test_reward_is_sum_of_terms_and_survive_zero_when_unhealthy(walker, batched_step, states):
    qpos = np.array(states["qpos"][:B])
    qvel = np.array(states["qvel"][:B])
    qpos[: B // 2, 1] = 0.5  # torso below healthy_z_range: unhealthy after one step
    out = batched_step(_reset_batch(walker, qpos, qvel), jnp.asarray(states["action"][:B]))
    total = out.info["reward_forward"] + out.info["reward_survive"] + out.info["reward_ctrl"]
    # equal up to float32 rounding of the sum (XLA may fuse the additions in another order)
    np.testing.assert_allclose(np.asarray(out.reward), np.asarray(total), rtol=0, atol=4e-7)
    ctrl = -walker.ctrl_cost_weight * np.sum(np.square(states["action"][:B]), axis=-1)  # unclipped action
    np.testing.assert_allclose(np.asarray(out.info["reward_ctrl"]), ctrl, rtol=1e-6)
    assert np.all(np.asarray(out.info["reward_survive"][: B // 2]) == 0.0)
    assert np.all(np.asarray(out.terminated[: B // 2]) == 1.0)
    healthy = np.asarray(jax.vmap(walker.is_healthy)(out.data.qpos))
    np.testing.assert_array_equal(np.asarray(out.info["reward_survive"]), healthy.astype(np.float32))


def test_health_limits_are_strict(walker):
    qpos = np.asarray(walker.init_qpos).copy()
    for idx, value, healthy in ((1, 0.8, False), (1, 0.8001, True), (1, 2.0, False), (2, 1.0, False), (2, -1.0, False), (2, 0.999, True)):
        q = qpos.copy()
        q[idx] = value
        assert bool(walker.is_healthy(jnp.asarray(q))) == healthy, (idx, value)


def test_truncation_at_exactly_1000_steps(batched_step, walker):
    state = _random_batch(walker, jax.random.PRNGKey(0))
    state = state.replace(step_count=jnp.full((B,), 998, jnp.int32))
    zeros = jnp.zeros((B, 6))
    s999 = batched_step(state, zeros)
    assert not bool(s999.truncated.any()) and np.all(np.asarray(s999.step_count) == 999)
    s1000 = batched_step(s999, zeros)
    assert bool(s1000.truncated.all()) and np.all(np.asarray(s1000.step_count) == 1000)
    assert not bool(s1000.terminated.any()), "standing still for one step must stay healthy"


def test_reset_is_deterministic_and_within_noise(walker):
    keys = jax.random.split(jax.random.PRNGKey(1), 64)
    a = jax.vmap(walker.reset)(keys)
    b = jax.vmap(walker.reset)(keys)
    np.testing.assert_array_equal(np.asarray(a.obs), np.asarray(b.obs))
    dq = np.asarray(a.data.qpos) - np.asarray(walker.init_qpos)
    dv = np.asarray(a.data.qvel)
    s = walker.reset_noise_scale
    assert np.all(np.abs(dq) <= s) and np.all(np.abs(dv) <= s)
    assert np.abs(dq).max() > 0.5 * s, "noise must actually be applied"
    assert not np.allclose(np.asarray(a.obs[0]), np.asarray(a.obs[1]))
    assert a.obs.shape == (64, 17)


def test_batched_step_equals_per_env_steps(walker, batched_step, single_step, states):
    sl = slice(0, B)
    state = _reset_batch(walker, states["qpos"][sl], states["qvel"][sl])
    out = batched_step(state, jnp.asarray(states["action"][sl]))
    single = single_step
    for i in (0, 5, B - 1):
        one = single(jax.tree.map(lambda x: x[i], state), jnp.asarray(states["action"][i]))
        np.testing.assert_allclose(np.asarray(one.obs), np.asarray(out.obs[i]), atol=1e-5)
        np.testing.assert_allclose(float(one.reward), float(out.reward[i]), atol=1e-5)


def test_step_traced_once_per_shape(batched_step, walker):
    from tests.conftest import TRACES

    state = _random_batch(walker, jax.random.PRNGKey(0))
    for _ in range(3):
        state = batched_step(state, jnp.zeros((B, 6)))
    # every test in this file steps B environments through the same compiled function
    assert TRACES and max(TRACES.values()) == 1, TRACES


def test_every_program_that_steps_the_walker_reuses_one_trace_of_the_physics(monkeypatch):
    """`Walker2d.step` traces its body once per input signature, not once per calling program
    (warm-up, training and evaluation each call it; one trace of MJX's step takes seconds)."""
    bodies = []
    body = Walker2d._step
    monkeypatch.setattr(Walker2d, "_step", lambda self, s, a: bodies.append(1) or body(self, s, a))
    env = Walker2d()  # wraps the patched body
    s, a = jax.eval_shape(env.reset, jax.random.PRNGKey(0)), jnp.zeros(6)
    one_step = jax.eval_shape(lambda s, a: env.step(s, a).obs, s, a)
    in_a_scan = jax.eval_shape(lambda s, a: jax.lax.scan(lambda c, _: (env.step(c, a), c.obs), s, None, length=3)[1], s, a)
    two = jax.tree.map(lambda x: jax.ShapeDtypeStruct((2, *x.shape), x.dtype), s)
    batched = jax.eval_shape(jax.vmap(lambda s, a: env.step(s, a).reward), two, jnp.zeros((2, 6)))
    assert one_step.shape == (17,) and in_a_scan.shape == (3, 17) and batched.shape == (2,)
    assert len(bodies) == 1, f"{len(bodies)} traces of the step's body for one signature"
    with pytest.raises(ValueError, match="action must have shape"):  # the clear error still comes first
        jax.eval_shape(env.step, s, jnp.zeros(5))


def test_perturbations(walker, batched_step, states):
    sl = slice(0, B)
    base = _reset_batch(walker, states["qpos"][sl], states["qvel"][sl])
    mass = jnp.ones(B).at[B // 2 :].set(2.0)
    with_pert = base.replace(perturbation=base.perturbation.replace(mass_scale=mass))
    out_p = batched_step(with_pert, jnp.asarray(states["action"][sl]))
    out_0 = batched_step(base, jnp.asarray(states["action"][sl]))
    # the environments left at scale 1 are the nominal ones: a perturbation is per environment
    np.testing.assert_array_equal(np.asarray(out_p.obs[: B // 2]), np.asarray(out_0.obs[: B // 2]))
    np.testing.assert_array_equal(np.asarray(out_p.reward[: B // 2]), np.asarray(out_0.reward[: B // 2]))
    # doubling the masses really changes the dynamics
    diff = np.abs(np.asarray(out_p.obs[B // 2 :]) - np.asarray(out_0.obs[B // 2 :])).max(axis=-1)
    assert np.all(diff > 1e-3), diff


# ------------------------------------------------------------------ each Perturbation field on one step
@pytest.fixture(scope="module")
def nominal(walker, batched_step, states):
    """B Gymnasium states (neutral perturbation, a key per env), their actions and the nominal step."""
    base = _reset_batch(walker, states["qpos"][:B], states["qvel"][:B])
    base = base.replace(rng=jax.random.split(jax.random.PRNGKey(11), B))
    action = jnp.asarray(states["action"][:B])
    return base, action, batched_step(base, action)


def _perturbed(state, **fields):
    """`state` with these Perturbation fields set in every env (leaves stay `[B]` float32: one program)."""
    return state.replace(perturbation=state.perturbation.replace(
        **{k: jnp.full((B,), v, jnp.float32) for k, v in fields.items()}))


def _same_physics(a, b) -> bool:
    """The MJX data of two batched states are equal bit for bit."""
    return all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a.data), jax.tree.leaves(b.data)))


def test_neutral_perturbation_adds_no_scaling_noise_or_force(walker, nominal):
    """Where a perturbation enters the step (the model, the control, the torso force, the
    observation), the neutral one changes nothing; `test_robustness` checks the reset."""
    _, action, out = nominal
    model = perturb.apply_to_model(walker.model, perturb.neutral())
    for name in ("body_mass", "body_inertia", "geom_friction", "actuator_gear"):
        np.testing.assert_array_equal(getattr(model, name), getattr(walker.model, name), err_msg=name)
    np.testing.assert_array_equal(out.data.ctrl, action)
    assert not np.asarray(out.data.xfrc_applied).any()
    clean = jnp.concatenate([out.data.qpos[:, 1:], jnp.clip(out.data.qvel, -10.0, 10.0)], axis=-1)
    np.testing.assert_array_equal(out.obs, clean)


def test_friction_acts_through_the_contacts(walker, batched_step, nominal, states):
    base, action, out = nominal
    slippery = batched_step(_perturbed(base, friction_scale=0.1), action)
    change = np.abs(np.asarray(slippery.data.qvel) - np.asarray(out.data.qvel)).max(axis=-1)
    data = mujoco.MjData(walker.mj_model)
    touching = np.zeros(B, bool)
    for i in range(B):
        data.qpos[:], data.qvel[:] = states["qpos"][i], states["qvel"][i]
        mujoco.mj_forward(walker.mj_model, data)
        touching[i] = data.ncon > 0
    assert change[touching].max() > 0.1, change  # a foot sliding on a floor with a tenth of the friction
    # an env in the air for the whole step is untouched; each such env started without a contact
    assert (change == 0).any() and not touching[change == 0].any(), (change, touching)


def test_actuator_scale_scales_the_joint_torques(batched_step, nominal):
    base, action, out = nominal
    weak = batched_step(_perturbed(base, actuator_scale=0.5), action)
    # Walker2d's motors apply gear * clip(ctrl) to their joints: half the gear, half the torque
    np.testing.assert_allclose(weak.data.qfrc_actuator, 0.5 * np.asarray(out.data.qfrc_actuator), rtol=1e-6, atol=0)
    np.testing.assert_array_equal(weak.data.ctrl, out.data.ctrl)
    assert np.abs(np.asarray(weak.data.qvel) - np.asarray(out.data.qvel)).max(axis=-1).min() > 1e-2


def test_obs_noise_changes_the_observation_only(batched_step, nominal):
    base, action, out = nominal
    noisy = batched_step(_perturbed(base, obs_noise=0.1), action)
    assert _same_physics(noisy, out)
    for a, b in ((noisy.reward, out.reward), (noisy.terminated, out.terminated), (noisy.info, out.info)):
        chex.assert_trees_all_equal(a, b)
    noise = np.asarray(noisy.obs) - np.asarray(out.obs)
    assert (noise != 0).all() and 0.07 < noise.std() < 0.13, noise.std()  # N(0, 0.1^2) on each of B x 17


def test_action_noise_changes_the_applied_control_not_the_control_cost(batched_step, nominal):
    base, action, out = nominal
    shaky = batched_step(_perturbed(base, action_noise=0.3), action)
    noise = np.asarray(shaky.data.ctrl) - np.asarray(action)
    assert (noise != 0).all() and 0.2 < noise.std() < 0.4, noise.std()  # N(0, 0.3^2) on each of B x 6
    # the control cost is the agent's own action's
    np.testing.assert_array_equal(shaky.info["reward_ctrl"], out.info["reward_ctrl"])
    assert np.abs(np.asarray(shaky.data.qvel) - np.asarray(out.data.qvel)).max(axis=-1).min() > 1e-2


def test_a_push_shoves_the_torso_on_its_scheduled_steps_only(walker, batched_step, nominal):
    base, action, out = nominal
    impulse = 5.0
    # push_rate * dt = 1: every step is a push of +-impulse / dt along x on the torso, nothing else
    pushed = batched_step(_perturbed(base, push_impulse=impulse, push_rate=1.0 / walker.dt), action)
    force = np.asarray(pushed.data.xfrc_applied)
    fx = force[:, walker.push_body, 0]
    np.testing.assert_allclose(np.abs(fx), impulse / walker.dt, rtol=1e-6)
    assert np.count_nonzero(force) == B and (fx > 0).any() and (fx < 0).any()
    # the torso's x velocity moves the push's way, by more than the whole robot's share (23.7 kg)
    dv = np.asarray(pushed.data.qvel[:, 0]) - np.asarray(out.data.qvel[:, 0])
    assert np.all(np.sign(dv) == np.sign(fx)) and np.abs(dv).min() > impulse / 23.7, dv
    # push_rate 0: nothing is ever scheduled, the step is the nominal one
    assert _same_physics(batched_step(_perturbed(base, push_impulse=impulse, push_rate=0.0), action), out)
    # push_rate * dt = 1/2: each env's key schedules its own push; the envs not pushed are nominal
    half = batched_step(_perturbed(base, push_impulse=impulse, push_rate=0.5 / walker.dt), action)
    fired = np.asarray(half.data.xfrc_applied[:, walker.push_body, 0]) != 0
    moved = np.abs(np.asarray(half.data.qvel) - np.asarray(out.data.qvel)).max(axis=-1) > 0
    assert 0 < fired.sum() < B
    np.testing.assert_array_equal(moved, fired)


def test_init_noise_leaves_the_step_alone(batched_step, nominal):
    """It widens the reset distribution only (`test_robustness::test_neutral_reset_equals_no_perturbation`)."""
    base, action, out = nominal
    assert _same_physics(batched_step(_perturbed(base, init_noise=9.0), action), out)


def test_perturbation_validation():
    with pytest.raises(ValueError, match="mass_scale"):
        perturb.Perturbation(mass_scale=-1.0).validate()
    with pytest.raises(ValueError, match="obs_noise"):
        perturb.Perturbation(obs_noise=-0.1).validate()


def test_nonfinite_state_terminates_and_is_flagged(walker, batched_step, states):
    qvel = np.array(states["qvel"][:B])
    qvel[0, 3] = np.nan
    out = batched_step(_reset_batch(walker, states["qpos"][:B], qvel), jnp.asarray(states["action"][:B]))
    assert float(out.info["nonfinite"][0]) == 1.0 and float(out.terminated[0]) == 1.0
    assert np.all(np.isfinite(np.asarray(out.obs))) and np.all(np.isfinite(np.asarray(out.reward)))
    assert np.all(np.asarray(out.info["nonfinite"][1:]) == 0.0)


def test_extreme_and_non_finite_actions_do_not_poison_walker2d(walker, batched_step, states):
    """±1e6 is clamped by the actuators' ctrlrange (Gymnasium's control cost still counts the raw
    action, so the reward is hugely negative and finite); NaN and inf end the episode through the
    non-finite guard, with a finite observation and a zero reward, and so does 1e30, finite but
    squared past float32 in the control cost; the other envs step on untouched."""
    actions = np.array(states["action"][:B])
    actions[0], actions[1], actions[2], actions[3], actions[4] = 1e6, -1e6, np.nan, np.inf, 1e30
    out = batched_step(_reset_batch(walker, states["qpos"][:B], states["qvel"][:B]), jnp.asarray(actions))
    obs, reward = np.asarray(out.obs), np.asarray(out.reward)
    assert np.isfinite(obs).all() and np.isfinite(reward).all()
    assert reward[0] < -1e8 and reward[1] < -1e8  # ctrl cost 1e-3 * 6 * 1e12
    nonfinite = np.asarray(out.info["nonfinite"])
    assert nonfinite[2] == 1.0 and out.terminated[2] == 1.0
    assert nonfinite[3] == 1.0 and out.terminated[3] == 1.0 and reward[2] == reward[3] == 0.0
    assert nonfinite[4] == 1.0 and out.terminated[4] == 1.0 and reward[4] == 0.0
    assert (nonfinite[5:] == 0).all()


@pytest.mark.parametrize(
    "kwargs, exc, pattern",
    [
        ({"ctrl_cost_weight": -1.0}, ValueError, "ctrl_cost_weight"),
        ({"healthy_z_range": (2.0, 0.8)}, ValueError, "healthy_z_range"),
        ({"frame_skip": 0}, ValueError, "frame_skip"),
        ({"reset_noise_scale": "big"}, TypeError, "reset_noise_scale"),
        ({"terminate_when_unhealthy": 1}, TypeError, "terminate_when_unhealthy"),
        ({"max_episode_steps": -5}, ValueError, "max_episode_steps"),
        ({"frobnicate": 1}, TypeError, "frobnicate"),
    ],
)
def test_bad_options_are_named(kwargs, exc, pattern):
    with pytest.raises(exc, match=pattern):
        Walker2d(**kwargs)


def test_bad_actions_are_named(walker):
    state = walker.reset(jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        walker.step(state, jnp.zeros(5))
    with pytest.raises(TypeError, match="float"):
        walker.step(state, jnp.zeros(6, jnp.int32))


def test_gymnasium_options_change_semantics():
    env = Walker2d(exclude_current_positions_from_observation=False, healthy_reward=2.0)
    s = env.reset(jax.random.PRNGKey(0))
    assert s.obs.shape == (18,) and env.observation_size == 18
    assert float(s.obs[0]) == float(s.data.qpos[0])


def test_auto_reset_keeps_final_obs_and_counts_episodes():
    """AutoReset is env-agnostic: checked on PointMass (a program that compiles in a second)."""
    env = PointMass(max_episode_steps=1000, speed=0.1)
    wrapped = AutoReset(env)
    step = jax.jit(jax.vmap(wrapped.step))
    s = jax.vmap(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), B))
    # two steps before the 1000-step limit (the counter is what the limit reads)
    s = s.replace(env_state=s.env_state.replace(step_count=jnp.full((B,), 998, jnp.int32)))
    actions = jnp.full((B, 2), 0.5)
    rewards = []
    for _ in range(2):
        prev = s
        s = step(s, actions)
        rewards.append(np.asarray(s.reward))
    assert np.all(np.asarray(s.truncated) == 1.0) and np.all(np.asarray(s.terminated) == 0.0)
    assert np.all(np.asarray(s.episode_done) == 1.0)
    # the final observation is what stepping the ended episode produced, not the new episode's first
    direct = jax.vmap(env.step)(prev.env_state, actions)
    np.testing.assert_array_equal(np.asarray(s.final_obs), np.asarray(direct.obs))
    assert not np.allclose(np.asarray(s.obs), np.asarray(s.final_obs), atol=1e-3)
    assert np.all(np.asarray(s.env_state.step_count) == 0) and np.all(np.asarray(s.last_length) == 2)
    np.testing.assert_allclose(np.asarray(s.last_return), rewards[0] + rewards[1], rtol=1e-6)
    assert np.all(np.asarray(s.episode_return) == 0.0)


def test_brax_adapter_steps_as_our_env_under_brax_training_wrappers():
    """The adapter is env-agnostic (checked on PointMass): a Brax-API step equals our step, and
    Brax's training wrappers (episode limit, auto-reset) run on it. `BraxWalker2d` is the same
    adapter around Walker2d."""
    from brax.envs.wrappers import training

    from jaxrl_cc.envs.brax_adapter import BraxEnv, BraxWalker2d, brax_env

    ours = PointMass(max_episode_steps=None)
    adapter = BraxEnv(ours)
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    actions = jnp.asarray([[0.3, -0.2], [1.0, 0.5]])
    got = jax.vmap(adapter.step)(jax.vmap(adapter.reset)(keys), actions)
    want = jax.vmap(ours.step)(jax.vmap(ours.reset)(keys), actions)
    np.testing.assert_array_equal(np.asarray(got.obs), np.asarray(want.obs))
    np.testing.assert_array_equal(np.asarray(got.reward), np.asarray(want.reward))
    np.testing.assert_array_equal(np.asarray(got.done), np.asarray(want.terminated))
    wrapped = training.wrap(adapter, episode_length=2)
    state = jax.jit(wrapped.reset)(keys)
    step = jax.jit(wrapped.step)
    state = step(step(state, jnp.zeros((2, 2))), jnp.zeros((2, 2)))
    assert state.obs.shape == (2, 2) and "nonfinite" in state.metrics
    np.testing.assert_array_equal(np.asarray(state.info["truncation"]), [1.0, 1.0])
    walker = BraxWalker2d()
    assert walker.env.max_episode_steps is None and (walker.observation_size, walker.action_size) == (17, 6)
    with pytest.raises(ValueError, match="max_episode_steps=None"):
        BraxEnv(PointMass(max_episode_steps=50))
    for name, sizes in (("hopper", (11, 3)), ("halfcheetah", (17, 6)), ("ant", (105, 8)), ("humanoid", (348, 17))):
        task = brax_env(name)
        assert task.env.max_episode_steps is None and (task.observation_size, task.action_size) == sizes, name
    with pytest.raises(ValueError, match="pass episode_length to the Brax trainer"):
        brax_env("hopper", max_episode_steps=10)
