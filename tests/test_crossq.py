"""CrossQ (`sac.Config.crossq`): BatchRenorm against its formula, the joint pass's shared statistics, a
hand-computed critic loss without target critics, the statistics in the state pytree, and learning PointMass."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_cc.algos import networks, sac
from jaxrl_cc.algos.buffer import Transition
from jaxrl_cc.envs.point_mass import PointMass
from jaxrl_cc.training import presets
from jaxrl_cc.training.train import make_train

OBS_DIM, ACT_DIM, B, EPS = 3, 2, 5, 1e-3
CFG = sac.Config(hidden_sizes=(4,), critic_hidden_sizes=(4,), crossq=True, gamma=0.9, reward_scale=2.0,
                 init_alpha=0.7)
UPDATE = jax.jit(sac.update)


def _renorm_vars(mean, var, steps, features=3):
    rng = np.random.default_rng(3)
    return {"params": {"scale": jnp.asarray(rng.uniform(0.5, 2, features), jnp.float32),
                       "bias": jnp.asarray(rng.normal(size=features), jnp.float32)},
            "batch_stats": {"mean": jnp.asarray(mean, jnp.float32), "var": jnp.asarray(var, jnp.float32),
                            "steps": jnp.int32(steps)}}


def test_batch_renorm_matches_its_formula_in_warmup_after_it_and_in_evaluation():
    x = np.random.default_rng(0).normal(size=(8, 3)) * np.array([1.0, 2.0, 0.5]) + np.array([0.0, 1.0, -1.0])
    mu_b, sigma_b = x.mean(0), np.sqrt(x.var(0) + EPS)
    mean0, var0 = np.array([10.0, 1.0, -2.0]), np.array([100.0, 3.0, 1e-4])  # r and d clip on features 0 and 2
    module = networks.BatchRenorm(warmup_steps=2, momentum=0.9)
    for steps, warm in ((1, False), (2, True)):
        v = _renorm_vars(mean0, var0, steps)
        y, new = module.apply(v, jnp.asarray(x, jnp.float32), mutable=["batch_stats"])
        sigma = np.sqrt(var0 + EPS)
        r = np.clip(sigma_b / sigma, 1 / 3, 3) if warm else np.ones(3)
        d = np.clip((mu_b - mean0) / sigma, -5, 5) if warm else np.zeros(3)
        if warm:  # the clipping is exercised: r at 1/3 and 3, d at -5 or 5 somewhere
            assert np.isclose(r[0], 1 / 3) and np.isclose(r[2], 3.0) and np.isclose(np.abs(d).max(), 5.0)
        p = v["params"]
        expected = ((x - mu_b) / sigma_b * r + d) * np.asarray(p["scale"]) + np.asarray(p["bias"])
        np.testing.assert_allclose(np.asarray(y), expected, rtol=1e-5, atol=1e-5)
        stats = new["batch_stats"]
        np.testing.assert_allclose(stats["mean"], 0.9 * mean0 + 0.1 * mu_b, rtol=1e-5)
        np.testing.assert_allclose(stats["var"], 0.9 * var0 + 0.1 * x.var(0), rtol=1e-5)
        assert int(stats["steps"]) == steps + 1
    # r and d carry no gradient: d y / d x is (scale * r / sigma_B) times the plain BatchNorm Jacobian
    v = _renorm_vars(mean0, var0, 2)
    g = jax.grad(lambda x: module.apply(v, x, mutable=["batch_stats"])[0][:, 1].sum())(jnp.asarray(x, jnp.float32))
    np.testing.assert_allclose(np.asarray(g[:, 1]), 0.0, atol=1e-4)  # sum of a normalized column: constant
    y = networks.BatchRenorm(use_running_average=True).apply(v, jnp.asarray(x, jnp.float32))  # evaluation mode
    expected = (x - mean0) / np.sqrt(var0 + EPS) * np.asarray(v["params"]["scale"]) + np.asarray(v["params"]["bias"])
    np.testing.assert_allclose(np.asarray(y), expected, rtol=1e-4, atol=1e-4)


def _state_and_batch(config=CFG, seed=0):
    rng = np.random.default_rng(seed)
    state = sac.init(jax.random.key(seed), config, OBS_DIM, ACT_DIM)
    rand = lambda tree: jax.tree.map(lambda x: jnp.asarray(0.7 * rng.normal(size=x.shape), jnp.float32), tree)
    state = state.replace(actor_params=rand(state.actor_params), critic_params=rand(state.critic_params))
    f32 = lambda x: jnp.asarray(x, jnp.float32)
    term = np.zeros(B)
    term[1] = 1.0
    batch = Transition(obs=f32(rng.normal(size=(B, OBS_DIM))), action=f32(rng.uniform(-1, 1, (B, ACT_DIM))),
                       reward=f32(rng.normal(size=B)), next_obs=f32(rng.normal(size=(B, OBS_DIM))),
                       terminated=f32(term), truncated=f32(np.zeros(B)))
    return state, batch


def _np_critic_train(params, x):
    """Training-mode forward of each critic in float64 (warm-up: r = 1, d = 0) -> (q [N, 2B], pre-activation means
    and variances [N, F] of the BatchRenorm layer)."""
    p = jax.tree.map(lambda a: np.asarray(a, np.float64), params["params"]["VmapMLP_0"])
    qs, mus, vars_ = [], [], []
    for i in range(p["Dense_0"]["bias"].shape[0]):
        h = x @ p["Dense_0"]["kernel"][i] + p["Dense_0"]["bias"][i]
        mu, var = h.mean(0), h.var(0)
        h = (h - mu) / np.sqrt(var + EPS) * p["BatchRenorm_0"]["scale"][i] + p["BatchRenorm_0"]["bias"][i]
        qs.append((np.maximum(h, 0) @ p["Dense_1"]["kernel"][i] + p["Dense_1"]["bias"][i])[:, 0])
        mus.append(mu)
        vars_.append(var)
    return np.stack(qs), np.stack(mus), np.stack(vars_)


def test_crossq_critic_loss_is_the_hand_computed_joint_pass_without_targets():
    state, batch = _state_and_batch()
    assert state.target_critic_params is None and "batch_stats" not in state.critic_params
    key = jax.random.key(5)
    loss, (metrics, stats) = sac.crossq_critic_loss(state.critic_params, state, batch, key, CFG)
    mean, log_std = sac._actor(CFG, ACT_DIM).apply(state.actor_params, batch.next_obs)
    next_action, next_log_prob = networks.tanh_gaussian_sample(mean, log_std, key)  # the same draw
    x = np.concatenate([np.concatenate([batch.obs, batch.action], -1), np.concatenate([batch.next_obs, next_action], -1)])
    q_all, mu, var = _np_critic_train(state.critic_params, x.astype(np.float64))
    q, next_q = q_all[:, :B], q_all[:, B:]
    y = 2.0 * np.asarray(batch.reward) + 0.9 * (1 - np.asarray(batch.terminated)) * (
        next_q.min(0) - 0.7 * np.asarray(next_log_prob))
    np.testing.assert_allclose(float(loss), np.sum(np.mean(0.5 * (q - y) ** 2, -1)), rtol=1e-4)
    np.testing.assert_allclose(float(metrics["target_q_mean"]), y.mean(), rtol=1e-4, atol=1e-5)
    # the joint pass's statistics are those of the concatenated batch, not of two passes one after the other
    layer = stats["VmapMLP_0"]["BatchRenorm_0"]
    np.testing.assert_allclose(layer["mean"], 0.01 * mu, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(layer["var"], 0.99 + 0.01 * var, rtol=1e-5)
    critic = sac._critic(CFG, train=True)
    _, one = critic.apply(sac.critic_variables(state.critic_params, state), batch.obs, batch.action,
                          mutable=["batch_stats"])
    _, two = critic.apply({**state.critic_params, **one}, batch.next_obs, next_action, mutable=["batch_stats"])
    assert not np.allclose(two["batch_stats"]["VmapMLP_0"]["BatchRenorm_0"]["mean"], layer["mean"], atol=1e-6)
    # the critic update keeps these statistics; the actor's loss (evaluation mode) leaves them alone
    new, m = UPDATE(state, batch, key, CFG)
    assert new.target_critic_params is None
    grads = jax.grad(lambda p: sac.crossq_critic_loss(p, state, batch, jax.random.split(key)[0], CFG)[0])(
        state.critic_params)
    assert all(np.isfinite(g).all() for g in jax.tree.leaves(grads))
    _, (_, expected_stats) = sac.crossq_critic_loss(state.critic_params, state, batch, jax.random.split(key)[0], CFG)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-6), new.critic_batch_stats, expected_stats)


def test_batch_stats_are_state_leaves_and_vmap_over_seeds():
    keys = jax.random.split(jax.random.key(0), 2)
    states = jax.vmap(lambda k: sac.init(k, CFG, OBS_DIM, ACT_DIM))(keys)
    paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_leaves_with_path(states)]
    assert any("critic_batch_stats" in p and "mean" in p for p in paths)
    assert any("critic_batch_stats" in p and "steps" in p for p in paths)
    _, batch = _state_and_batch()
    new, _ = jax.vmap(UPDATE, in_axes=(0, None, 0, None))(states, batch, keys, CFG)
    layer = new.critic_batch_stats["VmapMLP_0"]["BatchRenorm_0"]
    assert layer["mean"].shape == (2, CFG.num_critics, 4) and np.all(np.asarray(layer["steps"]) == 1)
    assert not np.allclose(layer["mean"][0], layer["mean"][1])  # each seed its own statistics
    one, _ = UPDATE(jax.tree.map(lambda x: x[1], states), batch, keys[1], CFG)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a[1], b, rtol=1e-5, atol=1e-6),
                 new.critic_batch_stats, one.critic_batch_stats)


def test_policy_delay_updates_the_actor_every_kth_update_and_validation():
    config = CFG.replace(policy_delay=3, adam_b1=0.5)
    state, batch = _state_and_batch(config)
    update = jax.jit(sac.update)
    changed = []
    for i in range(3):
        new, m = update(state, batch, jax.random.key(i), config)
        changed.append(not np.allclose(jax.tree.leaves(new.actor_params)[0], jax.tree.leaves(state.actor_params)[0]))
        assert float(m["actor_updated"]) == float(i == 2)
        state = new
    assert changed == [False, False, True]
    with pytest.raises(ValueError, match="crossq=True does not support num_atoms=11"):
        CFG.replace(num_atoms=11).validate()
    with pytest.raises(ValueError, match="policy_delay=0 is not allowed"):
        CFG.replace(policy_delay=0).validate()
    with pytest.raises(ValueError, match="adam_b1=1.0 is invalid"):
        CFG.replace(adam_b1=1.0).validate()


def test_sample_preset_is_crossq():
    c, t = presets.algo_config("sac", "sample"), presets.train_config("sac", "sample")
    assert (c.crossq, c.policy_delay, c.adam_b1, c.critic_hidden_sizes, c.hidden_sizes) == (
        True, 3, 0.5, (2048, 2048), (256, 256))
    assert (t.num_envs, t.updates_per_step, t.batch_size, t.buffer_size, t.eval_every, t.total_env_steps) == (
        1, 1, 256, 1_000_000, 10_000, 300_000)
    assert not presets.algo_config("td3", "sample").__dict__.get("crossq", False)


def test_crossq_learns_point_mass():
    """Random policy: about -45 (tests/test_train.py); CrossQ's switches on the cheap preset's budget of 3000 steps."""
    cfg = presets.algo_config("sac", "cheap").replace(crossq=True, policy_delay=3, adam_b1=0.5,
                                                      renorm_warmup_steps=1000)
    tc = presets.train_config("sac", "cheap").replace(total_env_steps=3000)
    _, m = jax.jit(make_train(sac, PointMass()).train, static_argnums=2)(jax.random.PRNGKey(0), cfg, tc)
    returns = np.asarray(m["eval_return"])
    assert returns[0] < returns[-1], returns
    assert returns[-1] > -8.0, returns
