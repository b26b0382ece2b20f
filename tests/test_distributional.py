"""The categorical critic (jaxrl_cc.algos.distributional, `td3.Config(num_atoms=N)`): the C51 projection by hand
on a 5-atom support, and the distributional TD3 critic's mean Q against the scalar critic's on a toy
problem whose values are known."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from jaxrl_cc.algos import distributional as dist
from jaxrl_cc.algos import sac, td3
from jaxrl_cc.algos.buffer import Transition

Z = dist.support(5, -2.0, 2.0)  # atoms -2, -1, 0, 1, 2 (spacing 1)


def test_support_is_evenly_spaced_and_needs_two_atoms():
    np.testing.assert_allclose(Z, [-2.0, -1.0, 0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="num_atoms=1 is not allowed"):
        dist.support(1, 0.0, 1.0)


def test_projection_by_hand():
    probs = jnp.array([
        [0.0, 0.0, 1.0, 0.0, 0.0],  # all on z=0; Tz = 0.5 + 0.9 * 0 = 0.5: half on 0, half on 1
        [0.2, 0.2, 0.2, 0.2, 0.2],  # terminated (discount 0): every atom moves to r = 1.0, on an atom
        [0.5, 0.0, 0.0, 0.0, 0.5],  # Tz = 1.5 + 0.5 z: -2 -> 0.5 (0 and 1), 2 -> 2.5 clipped to 2
        [0.0, 0.25, 0.5, 0.25, 0.0],  # Tz = -3 + z: -1 -> -4, 0 -> -3, 1 -> -2: all clipped onto v_min
    ])
    reward, discount = jnp.array([0.5, 1.0, 1.5, -3.0]), jnp.array([0.9, 0.0, 0.5, 1.0])
    expected = np.array([
        [0.0, 0.0, 0.5, 0.5, 0.0],
        [0.0, 0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.25, 0.25, 0.5],
        [1.0, 0.0, 0.0, 0.0, 0.0],
    ])
    out = dist.project(probs, reward, discount, Z)
    np.testing.assert_allclose(out, expected, atol=1e-6)
    np.testing.assert_allclose(out.sum(-1), 1.0, atol=1e-6)
    # Tz = 0.25 + 0.9 z of an atom at 1: 1.15, 85% on atom 1 and 15% on atom 2 (linear in closeness)
    one = dist.project(jnp.array([[0.0, 0.0, 0.0, 1.0, 0.0]]), jnp.array([0.25]), jnp.array([0.9]), Z)
    np.testing.assert_allclose(one, [[0.0, 0.0, 0.0, 0.85, 0.15]], atol=1e-6)
    # inside the support the projection keeps the mean: 0.25 + 0.9 * 1 = 1.15
    np.testing.assert_allclose(jnp.sum(one * Z), 1.15, atol=1e-6)


def test_mean_and_cross_entropy_by_hand():
    logits = jnp.log(jnp.array([0.1, 0.2, 0.4, 0.2, 0.1]))
    np.testing.assert_allclose(dist.mean(logits, Z), 0.0, atol=1e-6)
    target = jnp.array([0.0, 0.0, 0.5, 0.5, 0.0])
    np.testing.assert_allclose(dist.cross_entropy(logits, target), -(0.5 * np.log(0.4) + 0.5 * np.log(0.2)), rtol=1e-6)


def _toy_batch(n: int) -> Transition:
    """A one-step task: reward r = obs_0 + 0.5 action_0 and every episode terminates, so Q(s, a) = r."""
    key_o, key_a = jax.random.split(jax.random.PRNGKey(0))
    obs = jax.random.uniform(key_o, (n, 3), minval=-1.0, maxval=1.0)
    action = jax.random.uniform(key_a, (n, 2), minval=-1.0, maxval=1.0)
    reward = obs[:, 0] + 0.5 * action[:, 0]
    ones = jnp.ones(n)
    return Transition(obs, action, reward, obs, ones, jnp.zeros(n))


def _fit_critic(config: td3.Config, steps: int = 1500):
    state = td3.init(jax.random.PRNGKey(1), config, 3, 2)
    batch, opt = _toy_batch(256), optax.adam(3e-3)

    @jax.jit
    def fit(params):
        def step(carry, key):
            params, opt_state = carry
            grads, _ = jax.grad(td3.critic_loss, has_aux=True)(params, state, batch, key, config)
            updates, opt_state = opt.update(grads, opt_state)
            return (optax.apply_updates(params, updates), opt_state), None

        (params, _), _ = jax.lax.scan(step, (params, opt.init(params)), jax.random.split(jax.random.PRNGKey(2), steps))
        return params

    params = fit(state.critic_params)
    return state.replace(critic_params=params), batch


def test_distributional_critic_learns_the_same_q_as_the_scalar_critic():
    """Both critics fit the known Q = r of a one-step task; the categorical one's mean Q matches it."""
    scalar = td3.Config(hidden_sizes=(32,))
    categorical = scalar.replace(num_atoms=51, v_min=-2.0, v_max=2.0)
    s_state, batch = _fit_critic(scalar)
    c_state, _ = _fit_critic(categorical)
    q_scalar = td3._critic(scalar).apply(s_state.critic_params, batch.obs, batch.action)  # [2, B]
    logits = td3._critic(categorical).apply(c_state.critic_params, batch.obs, batch.action)  # [2, B, 51]
    assert logits.shape == (2, 256, 51)
    q_categorical = dist.mean(logits, dist.support(51, -2.0, 2.0))
    # observed: mean |error| 0.008 (scalar) and 0.011 (categorical), largest 0.03 and 0.06
    for q in (q_scalar, q_categorical):
        err = np.abs(np.asarray(q) - np.asarray(batch.reward))
        assert err.mean() < 0.02 and err.max() < 0.1, (err.mean(), err.max())
    gap = np.abs(np.asarray(q_categorical - q_scalar))
    assert gap.mean() < 0.03 and gap.max() < 0.12, (gap.mean(), gap.max())


def test_distributional_target_takes_the_critic_with_the_lower_mean():
    """Clipped double Q over distributions: per sample, the target distribution of the critic whose
    mean is lower, moved by r + gamma z and projected (here no smoothing noise, one sample)."""
    config = td3.Config(hidden_sizes=(8,), num_atoms=5, v_min=-2.0, v_max=2.0, target_noise=0.0, gamma=0.5)
    state = td3.init(jax.random.PRNGKey(3), config, 3, 2)
    batch = Transition(jnp.zeros((1, 3)), jnp.zeros((1, 2)), jnp.array([0.25]), jnp.ones((1, 3)), jnp.zeros(1),
                       jnp.zeros(1))
    target = td3.distributional_target(state, batch, jax.random.PRNGKey(0), config)
    next_action = td3._actor(config, 2).apply(state.target_actor_params, batch.next_obs)
    logits = td3._critic(config).apply(state.target_critic_params, batch.next_obs, next_action)[:, 0]  # [2, 5]
    lower = int(np.argmin(dist.mean(logits, Z)))
    expected = dist.project(jax.nn.softmax(logits[lower])[None], batch.reward, jnp.array([0.5]), Z)
    np.testing.assert_allclose(target, expected, atol=1e-6)
    assert float(dist.mean(logits[lower], Z)) < float(dist.mean(logits[1 - lower], Z))


def test_distributional_td3_updates_and_validates():
    config = td3.Config(hidden_sizes=(8,), num_atoms=11, v_min=-5.0, v_max=5.0)
    state = td3.init(jax.random.PRNGKey(0), config, 3, 2)
    batch = _toy_batch(16)
    new, metrics = jax.jit(td3.update)(state, batch, jax.random.PRNGKey(1), config)
    assert np.isfinite(float(metrics["critic_loss"])) and float(metrics["critic_loss"]) > 0
    assert int(new.step) == 1
    for bad, pattern in [(dict(num_atoms=1), "num_atoms=1 is not allowed"),
                         (dict(num_atoms=11, v_min=1.0, v_max=1.0), "v_max=1.0 is invalid: must be > v_min")]:
        with pytest.raises(ValueError, match=pattern):
            td3.Config(**bad).validate()


def test_sac_distributional_target_shifts_the_atoms_by_the_entropy_term():
    """SAC's soft target: atoms moved to r + gamma (1 - d) (z - alpha log pi(a'|s')), from the target
    critic with the lower mean at a' ~ pi(.|s') (drawn with the same key)."""
    config = sac.Config(hidden_sizes=(8,), num_atoms=5, v_min=-2.0, v_max=2.0, gamma=0.5, init_alpha=0.2)
    state = sac.init(jax.random.PRNGKey(4), config, 3, 2)
    batch = Transition(jnp.zeros((2, 3)), jnp.zeros((2, 2)), jnp.array([0.25, -0.5]), jnp.ones((2, 3)),
                       jnp.array([0.0, 1.0]), jnp.zeros(2))
    key = jax.random.PRNGKey(5)
    target = sac.distributional_target(state, batch, key, config)
    mean, log_std = sac._actor(config, 2).apply(state.actor_params, batch.next_obs)
    next_action, log_pi = sac.networks.tanh_gaussian_sample(mean, log_std, key)
    logits = sac._critic(config).apply(state.target_critic_params, batch.next_obs, next_action)  # [2, 2, 5]
    for i, (r, d) in enumerate([(0.25, 0.0), (-0.5, 1.0)]):
        k = int(np.argmin(dist.mean(logits[:, i], Z)))
        discount = 0.5 * (1.0 - d)
        shift = r - discount * 0.2 * float(log_pi[i])
        expected = dist.project(jax.nn.softmax(logits[k, i])[None], jnp.array([shift]), jnp.array([discount]), Z)
        np.testing.assert_allclose(target[i], expected[0], atol=1e-5)
    np.testing.assert_allclose(target[1], [0.0, 0.5, 0.5, 0.0, 0.0], atol=1e-6)  # terminated: all at r = -0.5
    new, metrics = jax.jit(sac.update)(state, batch, key, config)
    assert np.isfinite(float(metrics["critic_loss"])) and int(new.step) == 1
    with pytest.raises(ValueError, match="v_max=-3.0 is invalid: must be > v_min"):
        sac.Config(num_atoms=11, v_min=-2.0, v_max=-3.0).validate()
