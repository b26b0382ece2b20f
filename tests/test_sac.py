"""SAC: hand-computed losses (numpy forward passes), tanh-Gaussian density, jit/vmap, temperature, Polyak."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import ndtr

from jaxrl_cc.algos import networks
from jaxrl_cc.algos import sac
from jaxrl_cc.algos.buffer import Transition

OBS_DIM, ACT_DIM, B = 3, 2, 5
CFG = sac.Config(hidden_sizes=(4,), gamma=0.9, reward_scale=2.0, init_alpha=0.7, tau=0.1)
TERMINATED_ROW, TRUNCATED_ROW = 1, 2

# Compiled once for the whole file (numeric Config fields are traced, so they never retrace;
# the trace counter turns an accidental retrace into a failure).
INIT = jax.jit(sac.init, static_argnums=(2, 3))
UPDATE = jax.jit(chex.assert_max_traces(sac.update, n=1))


def make_state(config=CFG, seed=0):
    """Initialized state with random (not init-scheme) params and target critics unlike the online ones."""
    rng = np.random.default_rng(seed)
    state = INIT(jax.random.key(seed), config, OBS_DIM, ACT_DIM)
    rand = lambda tree: jax.tree.map(lambda x: jnp.asarray(0.7 * rng.normal(size=x.shape), jnp.float32), tree)
    return state.replace(
        actor_params=rand(state.actor_params),
        critic_params=rand(state.critic_params),
        target_critic_params=rand(state.critic_params),
    )


def make_batch(seed=1):
    rng = np.random.default_rng(seed)
    f32 = lambda x: jnp.asarray(x, jnp.float32)
    terminated, truncated = np.zeros(B), np.zeros(B)
    terminated[TERMINATED_ROW] = truncated[TRUNCATED_ROW] = 1.0
    return Transition(
        obs=f32(rng.normal(size=(B, OBS_DIM))),
        action=f32(rng.uniform(-1, 1, size=(B, ACT_DIM))),
        reward=f32(rng.normal(size=B)),
        next_obs=f32(rng.normal(size=(B, OBS_DIM))),
        terminated=f32(terminated),
        truncated=f32(truncated),
    )


# --- numpy reference forward passes (float64) -------------------------------------------------


def np_mlp(layers, x):
    names = sorted(layers, key=lambda name: int(name.split("_")[1]))
    for i, name in enumerate(names):
        x = x @ np.asarray(layers[name]["kernel"], np.float64) + np.asarray(layers[name]["bias"], np.float64)
        if i < len(names) - 1:
            x = np.maximum(x, 0.0)
    return x


def np_critic(params, obs, action):
    """-> [N, B]"""
    mlp = params["params"]["VmapMLP_0"]
    n = mlp["Dense_0"]["bias"].shape[0]
    x = np.concatenate([np.asarray(obs, np.float64), np.asarray(action, np.float64)], axis=-1)
    per_critic = [{k: {kk: v[i] for kk, v in layer.items()} for k, layer in mlp.items()} for i in range(n)]
    return np.stack([np_mlp(layers, x)[..., 0] for layers in per_critic])


def np_actor_sample(params, obs, key):
    """Reparameterized tanh-Gaussian sample with the textbook log-density -> (action [B, A], log_prob [B])."""
    mean, raw = np.split(np_mlp(params["params"]["MLP_0"], np.asarray(obs, np.float64)), 2, axis=-1)
    lo, hi = networks.LOG_STD_MIN, networks.LOG_STD_MAX
    std = np.exp(lo + 0.5 * (hi - lo) * (np.tanh(raw) + 1))
    eps = np.asarray(jax.random.normal(key, mean.shape), np.float64)  # the draw the library makes with `key`
    u = mean + std * eps
    gaussian_log_pdf = -0.5 * eps**2 - np.log(std) - 0.5 * np.log(2 * np.pi)
    log_prob = np.sum(gaussian_log_pdf - np.log(1.0 - np.tanh(u) ** 2), axis=-1)
    return np.tanh(u), log_prob


def np_td_target(state, batch, key, config):
    next_action, next_log_prob = np_actor_sample(state.actor_params, batch.next_obs, key)
    next_q = np_critic(state.target_critic_params, batch.next_obs, next_action).min(axis=0)
    alpha = np.exp(float(state.log_alpha))
    not_terminated = 1.0 - np.asarray(batch.terminated)
    return config.reward_scale * np.asarray(batch.reward) + config.gamma * not_terminated * (
        next_q - alpha * next_log_prob
    )


# --- losses -----------------------------------------------------------------------------------


def test_td_target_and_critic_loss_match_hand_computation():
    state, batch, key = make_state(), make_batch(), jax.random.key(3)
    expected_y = np_td_target(state, batch, key, CFG)
    y = sac.soft_td_target(state, batch, key, CFG)
    np.testing.assert_allclose(y, expected_y, rtol=1e-5, atol=1e-5)

    # Termination stops bootstrapping (no Q, no entropy term); truncation does not.
    r = np.asarray(batch.reward)
    assert y[TERMINATED_ROW] == np.float32(CFG.reward_scale) * r[TERMINATED_ROW]
    assert abs(y[TRUNCATED_ROW] - CFG.reward_scale * r[TRUNCATED_ROW]) > 1e-2

    q = np_critic(state.critic_params, batch.obs, batch.action)
    expected_loss = np.sum(np.mean(0.5 * (q - expected_y) ** 2, axis=-1))
    loss, metrics = sac.critic_loss(state.critic_params, state, batch, key, CFG)
    np.testing.assert_allclose(loss, expected_loss, rtol=1e-5)
    np.testing.assert_allclose(metrics["q_mean"], q.mean(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(metrics["target_q_mean"], expected_y.mean(), rtol=1e-5, atol=1e-6)


def test_actor_loss_matches_hand_computation_and_holds_alpha_fixed():
    state, batch, key = make_state(), make_batch(), jax.random.key(4)
    action, log_prob = np_actor_sample(state.actor_params, batch.obs, key)
    min_q = np_critic(state.critic_params, batch.obs, action).min(axis=0)
    expected = np.mean(np.exp(float(state.log_alpha)) * log_prob - min_q)

    loss, metrics = sac.actor_loss(state.actor_params, state, batch, key, CFG)
    np.testing.assert_allclose(loss, expected, rtol=1e-5)
    np.testing.assert_allclose(metrics["entropy"], -log_prob.mean(), rtol=1e-5)

    with_alpha = lambda log_alpha: state.replace(log_alpha=log_alpha)
    alpha_grad = jax.grad(lambda la: sac.actor_loss(state.actor_params, with_alpha(la), batch, key, CFG)[0])(
        state.log_alpha
    )
    assert alpha_grad == 0.0
    actor_grads = jax.grad(lambda p: sac.actor_loss(p, state, batch, key, CFG)[0])(state.actor_params)
    assert any(np.abs(g).max() > 0 for g in jax.tree.leaves(actor_grads))


def test_alpha_loss_value_and_gradients():
    log_alpha, log_prob, h_bar = jnp.float32(0.3), jnp.array([-1.0, 0.5, 2.0]), -2.0
    # -(0.3 * mean([-3, -1.5, 0])) = 0.45
    np.testing.assert_allclose(sac.alpha_loss(log_alpha, log_prob, h_bar), 0.45, rtol=1e-6)
    d_log_alpha, d_log_prob = jax.grad(sac.alpha_loss, argnums=(0, 1))(log_alpha, log_prob, h_bar)
    # entropy -0.5 is above the target -2: positive gradient, so a descent step lowers alpha
    np.testing.assert_allclose(d_log_alpha, 1.5, rtol=1e-6)
    np.testing.assert_array_equal(d_log_prob, 0.0)
    assert sac.target_entropy(CFG, ACT_DIM) == -ACT_DIM


def test_update_metrics_match_losses_on_split_keys():
    state, batch, key = make_state(), make_batch(), jax.random.key(14)
    critic_key, actor_key = jax.random.split(key)
    new_state, metrics = UPDATE(state, batch, key, CFG)

    critic_value, critic_metrics = sac.critic_loss(state.critic_params, state, batch, critic_key, CFG)
    np.testing.assert_allclose(metrics["critic_loss"], critic_value, rtol=1e-5)
    np.testing.assert_allclose(metrics["target_q_mean"], critic_metrics["target_q_mean"], rtol=1e-5)
    # The actor step sees the critics after their step, and the old temperature.
    after_critic_step = state.replace(critic_params=new_state.critic_params)
    actor_value, _ = sac.actor_loss(state.actor_params, after_critic_step, batch, actor_key, CFG)
    np.testing.assert_allclose(metrics["actor_loss"], actor_value, rtol=1e-5)
    _, log_prob = np_actor_sample(state.actor_params, batch.obs, actor_key)
    np.testing.assert_allclose(metrics["entropy"], -log_prob.mean(), rtol=1e-5)
    expected_alpha_loss = -float(state.log_alpha) * np.mean(log_prob + sac.target_entropy(CFG, ACT_DIM))
    np.testing.assert_allclose(metrics["alpha_loss"], expected_alpha_loss, rtol=1e-5)
    np.testing.assert_allclose(metrics["alpha"], CFG.init_alpha, rtol=1e-6)


# --- tanh-Gaussian density --------------------------------------------------------------------


def _squashed_cdf(a, mean, std):
    """P(tanh(u) <= a) for u ~ N(mean, std^2), float64."""
    return ndtr((np.arctanh(a) - mean) / std)


def test_tanh_gaussian_log_prob_1d_matches_numerical_change_of_variables():
    mean, std = 0.3, 0.6
    n = 64
    a, log_prob = networks.tanh_gaussian_sample(
        jnp.full((n, 1), mean), jnp.full((n, 1), np.log(std)), jax.random.key(5)
    )
    a = np.asarray(a[:, 0], np.float64)
    h = 1e-6
    density = (_squashed_cdf(a + h, mean, std) - _squashed_cdf(a - h, mean, std)) / (2 * h)
    np.testing.assert_allclose(log_prob, np.log(density), atol=2e-4)


def test_tanh_gaussian_log_prob_2d_matches_mixed_partial_of_joint_cdf():
    mean, std = np.array([0.3, -0.5]), np.array([0.6, 0.9])
    n = 64
    a, log_prob = networks.tanh_gaussian_sample(
        jnp.tile(mean, (n, 1)), jnp.tile(np.log(std), (n, 1)), jax.random.key(6)
    )
    a = np.asarray(a, np.float64)
    joint_cdf = lambda a0, a1: _squashed_cdf(a0, mean[0], std[0]) * _squashed_cdf(a1, mean[1], std[1])
    h = 1e-4
    a0, a1 = a[:, 0], a[:, 1]
    density = (
        joint_cdf(a0 + h, a1 + h)
        - joint_cdf(a0 + h, a1 - h)
        - joint_cdf(a0 - h, a1 + h)
        + joint_cdf(a0 - h, a1 - h)
    ) / (4 * h**2)
    np.testing.assert_allclose(log_prob, np.log(density), atol=2e-4)


def test_tanh_gaussian_density_integrates_to_one_1d():
    mean, log_std = jnp.float32(0.3), jnp.log(jnp.float32(0.6))

    def log_density(a):  # [n, 1] -> [n], the formula tanh_gaussian_sample uses, at any a
        u = jnp.arctanh(a)
        return networks.gaussian_log_prob(u, mean, log_std) - networks.tanh_log_det_jacobian(u)

    a, log_prob = networks.tanh_gaussian_sample(
        jnp.full((64, 1), mean), jnp.full((64, 1), log_std), jax.random.key(7)
    )
    np.testing.assert_allclose(log_density(a), log_prob, atol=1e-4)

    uniform = jax.random.uniform(jax.random.key(8), (200_000, 1), minval=-1.0, maxval=1.0)
    integral = 2.0 * jnp.mean(jnp.exp(log_density(uniform)))  # |(-1, 1)| * E_uniform[pi(a)]
    np.testing.assert_allclose(integral, 1.0, atol=1e-2)


# --- update: jit, vmap, temperature, Polyak ---------------------------------------------------


def test_update_jit_matches_eager():
    state, batch = make_state(), make_batch()
    keys = jax.random.split(jax.random.key(9), 2)
    eager_state, jit_state = state, state
    for key in keys:
        eager_state, eager_metrics = sac.update(eager_state, batch, key, CFG)  # op by op
        jit_state, jit_metrics = UPDATE(jit_state, batch, key, CFG)
    chex.assert_trees_all_close(jit_state, eager_state, rtol=1e-5, atol=1e-6)
    chex.assert_trees_all_close(jit_metrics, eager_metrics, rtol=1e-5, atol=1e-6)
    expected = {"critic_loss", "actor_loss", "alpha_loss", "alpha", "entropy", "q_mean", "target_q_mean"}
    assert expected <= set(jit_metrics)
    assert all(jnp.shape(v) == () for v in jit_metrics.values())
    assert int(jit_state.step) == 2


def test_update_does_not_retrace_for_new_numeric_hyperparameters():
    state, batch, key = make_state(), make_batch(), jax.random.key(10)
    UPDATE(state, batch, key, CFG)
    UPDATE(state, batch, key, CFG.replace(actor_lr=1e-2, gamma=0.5, init_alpha=3.0))


def test_vmap_over_actor_lr_equals_separate_updates():
    state, batch, key = make_state(), make_batch(), jax.random.key(11)
    lrs = jnp.array([1e-3, 1e-1])
    configs = jax.tree.map(lambda x: jnp.full((2,), x), CFG).replace(actor_lr=lrs)
    vmapped, _ = jax.jit(jax.vmap(sac.update, in_axes=(None, None, None, 0)))(state, batch, key, configs)
    separate = [UPDATE(state, batch, key, CFG.replace(actor_lr=float(lr)))[0] for lr in lrs]
    for i, expected in enumerate(separate):
        chex.assert_trees_all_close(jax.tree.map(lambda x: x[i], vmapped), expected, rtol=1e-5, atol=1e-6)
    delta = jax.tree.map(lambda x, y: jnp.abs(x - y).max(), *(s.actor_params for s in separate))
    assert max(jax.tree.leaves(delta)) > 1e-3  # the learning rate really reached the actor


@pytest.mark.parametrize(
    "target_entropy_scale, direction",
    [(1.0, -1), (-5.0, +1)],  # targets -2 (below the policy's entropy) and +10 (above any on (-1, 1)^2)
)
def test_alpha_moves_toward_target_entropy(target_entropy_scale, direction):
    config = CFG.replace(target_entropy_scale=target_entropy_scale, alpha_lr=1e-2, actor_lr=1e-5)
    state, batch = make_state(config), make_batch()
    h_bar = sac.target_entropy(config, ACT_DIM)
    log_alphas = [float(state.log_alpha)]
    for key in jax.random.split(jax.random.key(12), 8):
        state, metrics = UPDATE(state, batch, key, config)
        assert np.sign(float(metrics["entropy"]) - h_bar) == -direction
        log_alphas.append(float(state.log_alpha))
    assert np.all(direction * np.diff(log_alphas) > 0), log_alphas


def test_polyak_moves_targets_by_tau_toward_new_online_params():
    state, batch = make_state(), make_batch()
    new_state, _ = UPDATE(state, batch, jax.random.key(13), CFG)
    expected = jax.tree.map(
        lambda online, target: CFG.tau * np.asarray(online) + (1 - CFG.tau) * np.asarray(target),
        new_state.critic_params,
        state.target_critic_params,
    )
    chex.assert_trees_all_close(new_state.target_critic_params, expected, rtol=1e-6, atol=1e-6)
    moved = jax.tree.map(lambda x, y: jnp.abs(x - y).max(), new_state.critic_params, state.critic_params)
    assert min(jax.tree.leaves(moved)) > 0  # the online critics changed, so using the old ones would fail


# --- act, config ------------------------------------------------------------------------------


def test_act_shapes_bounds_and_deterministic_mode():
    state = make_state()
    obs = jnp.asarray(np.random.default_rng(2).normal(size=(7, 4, OBS_DIM)), jnp.float32)
    act = jax.jit(sac.act, static_argnames="deterministic")
    deterministic = act(state.actor_params, obs, jax.random.key(0), CFG, deterministic=True)
    mean, _ = np.split(np_mlp(state.actor_params["params"]["MLP_0"], np.asarray(obs, np.float64)), 2, axis=-1)
    np.testing.assert_allclose(deterministic, np.tanh(mean), rtol=1e-5, atol=1e-6)
    a0 = act(state.actor_params, obs, jax.random.key(0), CFG, deterministic=False)
    a1 = act(state.actor_params, obs, jax.random.key(1), CFG, deterministic=False)
    assert a0.shape == (7, 4, ACT_DIM)
    assert np.all(np.abs(a0) <= 1.0) and not np.allclose(a0, a1)


@pytest.mark.parametrize(
    "field, value",
    [
        ("actor_lr", 0.0),
        ("critic_lr", -1e-3),
        ("alpha_lr", float("nan")),
        ("gamma", 1.5),
        ("gamma", 1.0),
        ("gamma", np.array([0.9, 1.1])),
        ("tau", 0.0),
        ("init_alpha", -1.0),
        ("target_entropy_scale", float("inf")),
        ("reward_scale", 0.0),
        ("hidden_sizes", ()),
        ("hidden_sizes", (4, 0)),
        ("hidden_sizes", (4.0,)),
        ("num_critics", 0),
    ],
)
def test_invalid_config_names_the_field(field, value):
    config = CFG.replace(**{field: value})
    with pytest.raises(ValueError, match=rf"Config\.{field}="):
        config.validate()
    with pytest.raises(ValueError, match=rf"Config\.{field}="):
        sac.init(jax.random.key(0), config, OBS_DIM, ACT_DIM)


def test_valid_and_traced_configs_pass_validation():
    assert CFG.validate() is CFG
    sac.Config(gamma=np.array([0.0, 0.999]), num_critics=1).validate()
    # Traced leaves cannot be checked and are skipped.
    jax.jit(lambda lr: sac.Config(actor_lr=lr).validate().actor_lr)(-1.0)
