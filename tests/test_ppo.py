"""PPO / A2C: GAE against references, hand-computed losses, normalizer vs numpy, the update, the
on-policy loop (scan vs loop, truncation bootstrap, vmapped seeds), and learning on PointMass."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from scipy.stats import norm

from jaxrl_cc.algos import networks, normalize
from jaxrl_cc.algos import ppo
from jaxrl_cc.envs.point_mass import PointMass
from jaxrl_cc.envs.wrappers import AutoReset
from jaxrl_cc.training.train_onpolicy import OnPolicyTrainConfig, make_train

OBS_DIM, ACT_DIM, T, B = 2, 2, 8, 4  # PointMass's sizes, and SMALL_TC's rollout: one update compile serves all
CFG = ppo.Config(hidden_sizes=(5,), value_hidden_sizes=(4, 3), num_epochs=3, num_minibatches=4, vf_clip=0.3,
                 ent_coef=0.01, gamma=0.9, gae_lambda=0.8, reward_scale=2.0, lr=1e-3)
INIT = jax.jit(ppo.init, static_argnums=(2, 3))
# Numeric Config fields are traced: one compile serves every test that uses these shapes.
# CFG and the A2C config (static fields differ): two traces, no more.
UPDATE = jax.jit(chex.assert_max_traces(ppo.update, n=2))


def _leaves(tree):
    as_data = lambda x: jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x
    return [as_data(x) for x in jax.tree.leaves(tree)]


def _allclose_tree(a, b, **kw):
    la, lb = _leaves(a), _leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), **kw)


def make_state(config=CFG, seed=0):
    """Initialized state with random (not init-scheme) params and non-trivial observation statistics."""
    rng = np.random.default_rng(seed)
    state = INIT(jax.random.key(seed), config, OBS_DIM, ACT_DIM)
    params = jax.tree.map(lambda x: jnp.asarray(0.7 * rng.normal(size=x.shape), jnp.float32), state.params)
    stats = normalize.RunningStats(jnp.asarray(rng.normal(size=OBS_DIM), jnp.float32),
                                   jnp.asarray(rng.uniform(0.5, 2.0, size=OBS_DIM), jnp.float32), jnp.float32(40.0))
    return state.replace(params=params, obs_norm=stats)


def make_rollout(seed=1):
    rng = np.random.default_rng(seed)
    f32 = lambda x: jnp.asarray(x, jnp.float32)
    terminated, truncated = np.zeros((T, B)), np.zeros((T, B))
    terminated[1, 0] = truncated[2, 1] = terminated[0, 2] = truncated[0, 2] = 1.0
    return ppo.Rollout(
        obs=f32(rng.normal(size=(T, B, OBS_DIM))),
        action=f32(rng.normal(size=(T, B, ACT_DIM))),
        log_prob=f32(rng.normal(size=(T, B)) - 2.0),
        value=f32(rng.normal(size=(T, B))),
        next_value=f32(rng.normal(size=(T, B))),
        reward=f32(rng.normal(size=(T, B))),
        terminated=f32(terminated),
        truncated=f32(truncated),
    )


# --- normalizer ---------------------------------------------------------------------------------


def test_normalizer_matches_numpy_over_uneven_batches():
    rng = np.random.default_rng(0)
    batches = [rng.normal(100.0, 3.0, size=(n, 4)) * np.array([1, 0.1, 10, 1]) for n in (7, 1, 50, 13)]
    state = normalize.init(4)
    np.testing.assert_array_equal(normalize.normalize(state, jnp.ones(4) * 3.0), 3.0)  # identity before data
    update = jax.jit(normalize.update)
    for i, batch in enumerate(batches):
        state = update(state, batch)
        seen = np.concatenate(batches[: i + 1])
        np.testing.assert_allclose(state.mean, seen.mean(axis=0), rtol=1e-6)
        np.testing.assert_allclose(state.var, seen.var(axis=0), rtol=1e-4)
        assert float(state.count) == len(seen)
    assert state.mean.dtype == state.var.dtype == state.count.dtype == jnp.float32
    # one batch with everything gives the same statistics as four batches
    whole = normalize.update(normalize.init(4), np.concatenate(batches))
    _allclose_tree(whole, state, rtol=1e-4)

    x = rng.normal(100.0, 50.0, size=(5, 4))
    seen = np.concatenate(batches)
    expected = np.clip((x - seen.mean(0)) / np.sqrt(seen.var(0) + 1e-8), -10, 10)
    np.testing.assert_allclose(normalize.normalize(state, x), expected, rtol=1e-4, atol=1e-4)
    assert np.abs(expected).max() == 10.0  # the clip was exercised
    with pytest.raises(ValueError, match="batch must be"):
        normalize.update(state, np.zeros(4))


# --- GAE ----------------------------------------------------------------------------------------


def test_gae_hand_computed_with_truncation_and_termination():
    # gamma = lam = 0.5. Column 0: step 1 truncated (bootstrap V(final_obs) = 9, not the next
    # episode's 1.5), step 2 terminated (its next value 100 is ignored), step 3 bootstraps 4.
    # Column 1: both flags on step 1: termination wins, no bootstrap.
    r = [[1, 1], [2, 1], [3, 1], [4, 1]]
    v = [[0.5, 0], [1, 0], [1.5, 0], [2, 0]]
    nv = [[1, 2], [9, 2], [100, 2], [4, 2]]
    term = [[0, 0], [0, 1], [1, 0], [0, 0]]
    trunc = [[0, 0], [1, 1], [0, 0], [0, 0]]
    f = lambda x: jnp.asarray(x, jnp.float32)
    adv, ret = ppo.gae(f(r), f(v), f(nv), f(term), f(trunc), 0.5, 0.5)
    # col 0: deltas 1, 5.5, 1.5, 4 -> A = [1 + 0.25 * 5.5, 5.5, 1.5, 4]
    # col 1: deltas 2, 1, 2, 2   -> A = [2 + 0.25 * 1, 1, 2 + 0.25 * 2, 2]
    np.testing.assert_allclose(adv, [[2.375, 2.25], [5.5, 1.0], [1.5, 2.5], [4.0, 2.0]], rtol=1e-6)
    np.testing.assert_allclose(ret, np.asarray(adv) + np.asarray(v), rtol=1e-6)


def gae_reference(r, v, nv, term, trunc, gamma, lam):
    """[GAE] Eq. 16 summed directly: A_t = sum_l (gamma lam)^l delta_{t+l}, up to the episode's end."""
    t_len, b_len = r.shape
    delta = r + gamma * (1 - term) * nv - v
    adv = np.zeros_like(r)
    for b in range(b_len):
        for t in range(t_len):
            for k in range(t, t_len):
                adv[t, b] += (gamma * lam) ** (k - t) * delta[k, b]
                if term[k, b] or trunc[k, b]:
                    break
    return adv


def nstep_reference(r, v, nv, term, trunc, gamma):
    """A2C's longest available n-step return minus V(s_t): sum to the episode or rollout end."""
    t_len, b_len = r.shape
    adv = np.zeros_like(r)
    for b in range(b_len):
        for t in range(t_len):
            g = 0.0
            for k in range(t, t_len):
                g += gamma ** (k - t) * r[k, b]
                if term[k, b]:
                    break
                if trunc[k, b] or k == t_len - 1:
                    g += gamma ** (k - t + 1) * nv[k, b]
                    break
            adv[t, b] = g - v[t, b]
    return adv


@pytest.mark.parametrize("gamma,lam", [(0.9, 0.8), (0.99, 1.0), (0.7, 0.0)])
def test_gae_matches_python_references(gamma, lam):
    rng = np.random.default_rng(3)
    shape = (9, 5)
    r, v, nv = (rng.normal(size=shape) for _ in range(3))
    term = (rng.uniform(size=shape) < 0.15).astype(np.float64)
    trunc = (rng.uniform(size=shape) < 0.15).astype(np.float64)
    term[4, 0] = trunc[4, 0] = 1.0
    # As in a real rollout, V(next obs) of a step that did not end its episode is the next step's V(obs);
    # only ended steps (the final obs) and the rollout's last step have a value of their own.
    done = np.maximum(term, trunc)
    nv[:-1] = np.where(done[:-1] > 0, nv[:-1], v[1:])
    assert term.any() and trunc.any() and ((term == 0) & (trunc == 1)).any()
    f = lambda x: jnp.asarray(x, jnp.float32)
    adv, ret = jax.jit(ppo.gae)(f(r), f(v), f(nv), f(term), f(trunc), gamma, lam)
    expected = gae_reference(r, v, nv, term, trunc, gamma, lam)
    np.testing.assert_allclose(adv, expected, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(ret, expected + v, rtol=1e-5, atol=1e-5)
    if lam == 1.0:
        np.testing.assert_allclose(adv, nstep_reference(r, v, nv, term, trunc, gamma), rtol=1e-5, atol=1e-5)
    if lam == 0.0:  # one-step TD errors
        np.testing.assert_allclose(adv, r + gamma * (1 - term) * nv - v, rtol=1e-5, atol=1e-5)


# --- losses -------------------------------------------------------------------------------------


def test_clipped_surrogate_hand_computed():
    ratio = np.array([1.5, 0.5, 1.0, 1.3])
    adv = jnp.array([1.0, -1.0, 2.0, -1.0])
    old = jnp.array([-1.0, -2.0, 0.3, 0.0])
    new = old + jnp.log(ratio)
    # min(rA, clip(r, 0.8, 1.2) A) = [1.2, -0.8, 2.0, -1.3] -> mean 0.275
    policy_loss = jax.jit(ppo.policy_loss, static_argnums=4)
    loss, m = policy_loss(new, old, adv, 0.2, True)
    np.testing.assert_allclose(loss, -0.275, rtol=1e-6)
    np.testing.assert_allclose(m["clip_fraction"], 0.75)
    np.testing.assert_allclose(m["approx_kl"], np.mean(ratio - 1 - np.log(ratio)), rtol=1e-5)
    # Only unclipped terms (or those where clipping would be optimistic) carry gradient: d/dlogp = -r A / N.
    grad = jax.jit(jax.grad(lambda lp: ppo.policy_loss(lp, old, adv, 0.2, True)[0]))(new)
    np.testing.assert_allclose(grad, [0.0, 0.0, -0.5, 0.325], rtol=1e-5, atol=1e-7)

    # Unclipped L^CPI: -mean(r A) = -(1.5 - 0.5 + 2 - 1.3) / 4
    loss_u, _ = policy_loss(new, old, adv, 0.2, False)
    np.testing.assert_allclose(loss_u, -0.425, rtol=1e-6)


def test_value_loss_hand_computed():
    v, old, target = jnp.array([1.0, 2.0, 3.0]), jnp.array([1.5, 1.5, 1.5]), jnp.array([2.0, 2.0, 0.0])
    # unclipped squared errors [1, 0, 9]; clipped values [1.3, 1.7, 1.7] -> [0.49, 0.09, 2.89]
    np.testing.assert_allclose(ppo.value_loss(v, old, target, 0.0), 0.5 * 10 / 3, rtol=1e-6)
    np.testing.assert_allclose(ppo.value_loss(v, old, target, 0.2), 0.5 * 10.09 / 3, rtol=1e-6)
    np.testing.assert_allclose(jax.jit(ppo.value_loss)(v, old, target, 0.2), 0.5 * 10.09 / 3, rtol=1e-6)


def test_gaussian_entropy_matches_scipy():
    log_std = jnp.array([-1.0, 0.0, 0.7])
    np.testing.assert_allclose(ppo.gaussian_entropy(log_std), norm(scale=np.exp(log_std)).entropy().sum(), rtol=1e-6)


def np_mlp(layers, x, act=np.tanh):
    names = sorted(layers, key=lambda name: int(name.split("_")[1]))
    for i, name in enumerate(names):
        x = x @ np.asarray(layers[name]["kernel"], np.float64) + np.asarray(layers[name]["bias"], np.float64)
        if i < len(names) - 1:
            x = act(x)
    return x


def test_loss_matches_numpy_forward_pass():
    state, ro = make_state(), make_rollout()
    adv = np.random.default_rng(5).normal(2.0, 3.0, size=T * B)
    target = np.random.default_rng(6).normal(size=T * B)
    batch = ppo.Batch(ro.obs.reshape(T * B, -1), ro.action.reshape(T * B, -1), ro.log_prob.reshape(-1),
                      ro.value.reshape(-1), jnp.asarray(adv, jnp.float32), jnp.asarray(target, jnp.float32))
    total, m = jax.jit(ppo.loss)(state.params, state, batch, CFG)

    s = state.obs_norm
    x = np.clip((np.asarray(batch.obs) - np.asarray(s.mean)) / np.sqrt(np.asarray(s.var) + 1e-8), -10, 10)
    actor = state.params["actor"]["params"]
    mean, log_std = np_mlp(actor["MLP_0"], x), np.asarray(actor["log_std"], np.float64)
    log_prob = norm(mean, np.exp(log_std)).logpdf(np.asarray(batch.action)).sum(-1)
    ratio = np.exp(log_prob - np.asarray(batch.log_prob))
    a = (adv - adv.mean()) / (adv.std() + 1e-8)
    eps = CFG.clip_eps
    pi_loss = -np.mean(np.minimum(ratio * a, np.clip(ratio, 1 - eps, 1 + eps) * a))
    v = np_mlp(state.params["critic"]["params"]["MLP_0"], x)[:, 0]
    old_v = np.asarray(batch.value)
    v_clip = old_v + np.clip(v - old_v, -CFG.vf_clip, CFG.vf_clip)
    v_loss = 0.5 * np.mean(np.maximum((v - target) ** 2, (v_clip - target) ** 2))
    entropy = norm(0, np.exp(log_std)).entropy().sum()
    assert 0 < np.mean(np.abs(ratio - 1) > eps) < 1 and not np.allclose(v_loss, 0.5 * np.mean((v - target) ** 2))

    np.testing.assert_allclose(m["policy_loss"], pi_loss, rtol=1e-4)
    np.testing.assert_allclose(m["value_loss"], v_loss, rtol=1e-4)
    np.testing.assert_allclose(m["entropy"], entropy, rtol=1e-5)
    np.testing.assert_allclose(total, pi_loss + CFG.vf_coef * v_loss - CFG.ent_coef * entropy, rtol=1e-4)


def test_act_applies_normalizer_and_clips():
    state = make_state()
    ACT = jax.jit(ppo.act, static_argnums=4)
    obs = jnp.asarray(np.random.default_rng(7).normal(size=(8, OBS_DIM)), jnp.float32)
    s = state.obs_norm
    identity = state.actor_params._replace(obs_norm=normalize.init(OBS_DIM))
    a = ACT(state.actor_params, obs, jax.random.key(0), CFG, True)
    b = ACT(identity, normalize.normalize(s, obs), jax.random.key(0), CFG, True)
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    assert not np.allclose(a, ACT(identity, obs, jax.random.key(0), CFG, True))
    stochastic = ACT(state.actor_params, jnp.repeat(obs, 50, axis=0), jax.random.key(1), CFG, False)
    assert np.abs(stochastic).max() == 1.0  # clipped, and the clip is hit with these random params
    raw, _ = jax.jit(ppo.sample)(state.actor_params, jnp.repeat(obs, 50, axis=0), jax.random.key(1), CFG)
    np.testing.assert_array_equal(stochastic, jnp.clip(raw, -1, 1))


# --- update -------------------------------------------------------------------------------------


def test_update_jit_equals_no_jit_and_counts_steps():
    state, ro, key = make_state(), make_rollout(), jax.random.key(11)
    new_jit, m_jit = UPDATE(state, ro, key, CFG)
    new_eager, m_eager = ppo.update(state, ro, key, CFG)
    _allclose_tree(new_jit, new_eager, rtol=1e-5, atol=1e-6)
    _allclose_tree(m_jit, m_eager, rtol=1e-5, atol=1e-6)
    adam_state = new_jit.opt_state[1][0]
    assert int(adam_state.count) == CFG.num_epochs * CFG.num_minibatches and int(new_jit.step) == 1
    # the statistics absorbed the rollout's observations after the gradient steps
    expected_stats = normalize.update(state.obs_norm, ro.obs.reshape(T * B, OBS_DIM))
    _allclose_tree(new_jit.obs_norm, expected_stats, rtol=1e-6)
    assert not np.allclose(new_jit.params["actor"]["params"]["log_std"], state.params["actor"]["params"]["log_std"])
    # a different key shuffles differently
    other, _ = UPDATE(state, ro, jax.random.key(12), CFG)
    assert not np.allclose(other.params["critic"]["params"]["MLP_0"]["Dense_0"]["kernel"],
                           new_jit.params["critic"]["params"]["MLP_0"]["Dense_0"]["kernel"])


def test_learning_rate_sweep_is_vmappable_and_equals_single_runs():
    state, ro, key = make_state(), make_rollout(), jax.random.key(11)
    lrs = jnp.array([1e-3, 3e-2], jnp.float32)
    cfgs = jax.tree.map(lambda x: jnp.broadcast_to(jnp.asarray(x, jnp.float32), (2,)), CFG).replace(lr=lrs)
    swept, _ = jax.jit(jax.vmap(ppo.update, in_axes=(None, None, None, 0)))(state, ro, key, cfgs)
    for i, lr in enumerate([1e-3, 3e-2]):
        single, _ = UPDATE(state, ro, key, CFG.replace(lr=lr))
        _allclose_tree(jax.tree.map(lambda x: x[i], swept.params), single.params, rtol=1e-5, atol=1e-6)


def test_a2c_is_one_unclipped_policy_gradient_step():
    config = ppo.a2c_config(hidden_sizes=(5,), value_hidden_sizes=(4, 3), gamma=0.9, ent_coef=0.01,
                            reward_scale=2.0, lr=1e-3)
    assert (config.num_epochs, config.num_minibatches, config.clip_surrogate) == (1, 1, False)
    assert (config.gae_lambda, config.vf_clip, config.normalize_advantages) == (1.0, 0.0, False)
    assert ppo.a2c_config(num_epochs=2).num_epochs == 2  # overrides win

    state, ro, key = make_state(config), make_rollout(), jax.random.key(2)

    @jax.jit
    def reference(state, ro):
        """The acting policy's log-probs (so the step is at ratio = 1) and one textbook A2C step."""
        log_prob = networks.gaussian_log_prob(ro.action, *ppo.distribution(state.actor_params, ro.obs, config))
        adv, ret = ppo.gae(2.0 * ro.reward, ro.value, ro.next_value, ro.terminated, ro.truncated, 0.9, 1.0)

        def a2c_loss(params):  # -A log pi + c1 * 0.5 (V - R)^2 - c2 * H, n-step advantages, no clipping
            mean, log_std = ppo.distribution(ppo.ActorParams(params["actor"], state.obs_norm), ro.obs, config)
            logp = networks.gaussian_log_prob(ro.action, mean, log_std)
            v = ppo.value(state.replace(params=params), ro.obs, config)
            entropy = jnp.sum(log_std + 0.5 * np.log(2 * np.pi * np.e))
            return -jnp.mean(adv * logp) + 0.5 * 0.5 * jnp.mean((v - ret) ** 2) - 0.01 * entropy

        grads = jax.grad(a2c_loss)(state.params)
        opt = optax.chain(optax.clip_by_global_norm(0.5), optax.adam(1e-3, eps=1e-5))
        updates, _ = opt.update(grads, opt.init(state.params), state.params)
        return log_prob, optax.apply_updates(state.params, updates)

    log_prob, expected_params = reference(state, ro)
    new_state, metrics = UPDATE(state, ro._replace(log_prob=log_prob), key, config)
    np.testing.assert_allclose(metrics["approx_kl"], 0.0, atol=1e-6)
    _allclose_tree(new_state.params, expected_params, rtol=1e-5, atol=1e-6)


# --- the on-policy loop on PointMass --------------------------------------------------------------

POINT_MASS = make_train(ppo, PointMass())
TRAIN = jax.jit(POINT_MASS.train, static_argnums=2)
LEARN_CFG = ppo.Config(hidden_sizes=(32, 32), lr=3e-3, gamma=0.95, num_epochs=4, num_minibatches=4)
LEARN_TC = OnPolicyTrainConfig(total_env_steps=16_384, num_envs=16, rollout_length=32, eval_every=4096,
                       num_eval_episodes=32, eval_steps=50)
SMALL_TC = OnPolicyTrainConfig(total_env_steps=128, num_envs=4, rollout_length=8, eval_every=64, num_eval_episodes=2,
                       eval_steps=5)
SMALL_CFG = CFG


@pytest.fixture(scope="module")
def short_env_trainer():
    """Episodes of 5 steps, so an 8-step rollout crosses truncations; init and rollout compiled once."""
    env = PointMass(max_episode_steps=5)
    tr = make_train(ppo, env)
    return env, tr._replace(init=jax.jit(tr.init, static_argnums=2)), jax.jit(tr.rollout, static_argnums=2)


def test_rollout_scan_equals_python_loop_and_bootstraps_final_obs(short_env_trainer):
    env, tr, rollout = short_env_trainer
    ts = tr.init(jax.random.key(0), SMALL_CFG, SMALL_TC)
    new_ts, ro, stats = rollout(ts, SMALL_CFG, SMALL_TC)

    step = jax.jit(jax.vmap(AutoReset(env).step))
    sample = jax.jit(ppo.sample)
    value = jax.jit(ppo.value)
    es, key, rows = ts.env_state, ts.key, []
    for _ in range(SMALL_TC.rollout_length):
        key, k_act = jax.random.split(key)
        action, logp = sample(ts.agent.actor_params, es.obs, k_act, SMALL_CFG)
        v = value(ts.agent, es.obs, SMALL_CFG)
        obs = es.obs
        es = step(es, jnp.clip(action, -1, 1))
        rows.append((obs, action, logp, v, value(ts.agent, es.final_obs, SMALL_CFG), es.reward, es.terminated,
                     es.truncated))
    looped = ppo.Rollout(*[jnp.stack(column) for column in zip(*rows)])
    _allclose_tree(ro, looped, rtol=1e-5, atol=1e-6)
    _allclose_tree(new_ts.env_state, es, rtol=1e-5, atol=1e-6)
    assert int(new_ts.env_steps) == SMALL_TC.steps_per_iter

    # At truncations next_value is V(final_obs), not V(first obs of the next episode) = value[t+1].
    trunc = np.asarray(ro.truncated[:-1]) > 0
    assert trunc.sum() >= SMALL_TC.num_envs and float(stats.episode_done.sum()) >= trunc.sum()
    nv, v_next = np.asarray(ro.next_value[:-1]), np.asarray(ro.value[1:])
    assert np.all(np.abs(nv[trunc] - v_next[trunc]) > 1e-6)
    np.testing.assert_allclose(nv[~trunc], v_next[~trunc], rtol=1e-5, atol=1e-6)


def test_run_chunk_scan_equals_python_loop(short_env_trainer):
    """run_chunk's scan of iterations equals a Python loop of (rollout, update) with the same key splits."""
    _, tr, rollout = short_env_trainer
    ts = tr.init(jax.random.key(1), SMALL_CFG, SMALL_TC)
    scanned, metrics = jax.jit(tr.run_chunk, static_argnums=(2, 3))(ts, SMALL_CFG, SMALL_TC, 3)
    looped, losses = ts, []
    for _ in range(3):
        key, k_update = jax.random.split(looped.key)
        looped, ro, _ = rollout(looped.replace(key=key), SMALL_CFG, SMALL_TC)
        agent, m = UPDATE(looped.agent, ro, k_update, SMALL_CFG)
        looped = looped.replace(agent=agent)
        losses.append(m["loss"])
    _allclose_tree(scanned, looped, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(metrics["loss"], np.mean(losses), rtol=1e-4, atol=1e-6)
    assert int(scanned.env_steps) == 3 * SMALL_TC.steps_per_iter and int(scanned.agent.step) == 3


def test_vmapped_seeds_equal_separate_runs():
    keys = jax.random.split(jax.random.key(1), 2)
    train_seeds = jax.jit(jax.vmap(POINT_MASS.train, in_axes=(0, None, None)), static_argnums=2)
    ts_v, m_v = train_seeds(keys, SMALL_CFG, SMALL_TC)
    for i in range(2):
        ts_i, m_i = TRAIN(keys[i], SMALL_CFG, SMALL_TC)
        _allclose_tree(jax.tree.map(lambda x: x[i], ts_v.agent), ts_i.agent, rtol=1e-4, atol=1e-5)
        _allclose_tree({k: v[i] for k, v in m_v.items()}, m_i, rtol=1e-4, atol=1e-4)
    assert m_v["eval_return"].shape == (2, SMALL_TC.num_evals) == (2, 2)
    assert not np.allclose(m_v["value_loss"][0], m_v["value_loss"][1])  # seeds really differ


def test_configs_name_the_invalid_field():
    with pytest.raises(ValueError, match="Config.lr"):
        ppo.Config(lr=-1.0).validate()
    with pytest.raises(ValueError, match=r"Config.gamma=1.0.*in \[0, 1\)"):  # gamma = 1 never discounts
        ppo.Config(gamma=1.0).validate()
    with pytest.raises(ValueError, match="Config.gae_lambda"):
        ppo.Config(gae_lambda=1.5).validate()
    with pytest.raises(ValueError, match="Config.num_minibatches"):
        ppo.Config(num_minibatches=0).validate()
    with pytest.raises(ValueError, match="Config.activation"):
        ppo.Config(activation="sigmoidish").validate()
    with pytest.raises(ValueError, match="OnPolicyTrainConfig.num_envs"):
        OnPolicyTrainConfig(num_envs=0).validate()
    with pytest.raises(ValueError, match="OnPolicyTrainConfig.eval_every"):
        OnPolicyTrainConfig(num_envs=64, rollout_length=10, eval_every=100).validate()
    with pytest.raises(ValueError, match="OnPolicyTrainConfig.total_env_steps"):
        OnPolicyTrainConfig(num_envs=4, rollout_length=8, eval_every=64, total_env_steps=63).validate()
    with pytest.raises(ValueError, match="num_minibatches=5 must divide"):
        POINT_MASS.init(jax.random.key(0), SMALL_CFG.replace(num_minibatches=5), SMALL_TC)


def test_learns_point_mass():
    """The initial deterministic policy (mean output ~0.01 * features) stands still and scores about -38;
    a random policy about -45, the optimum about -3. Threshold -10 after 16k env steps."""
    _, m = TRAIN(jax.random.key(0), LEARN_CFG, LEARN_TC)
    returns = np.asarray(m["eval_return"])
    assert returns[-1] > -10.0, returns
    assert np.isfinite(np.asarray(m["loss"])).all() and float(m["nonfinite_env_steps"].sum()) == 0
