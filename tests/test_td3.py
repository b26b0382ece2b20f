"""TD3 / DDPG: hand-computed targets and losses, policy delay, cond vs select, jit and vmap.

Each XLA compilation costs seconds on a small CPU, so tests share a few jitted functions,
build batches in numpy and compare against numpy forward passes.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_cc.algos import td3
from jaxrl_cc.algos.buffer import Transition

OBS_DIM, ACT_DIM, B = 3, 2, 5
TINY = dict(hidden_sizes=(4,))
update = jax.jit(td3.update)
_init = jax.jit(td3.init, static_argnums=(2, 3))


def init(key, config):
    # Parameters and Adam states depend only on the network shapes: share one compilation per shape.
    return _init(key, td3.Config(hidden_sizes=config.hidden_sizes, twin_critics=config.twin_critics), OBS_DIM, ACT_DIM)


@jax.jit
def target_and_losses(state, batch, key, config):
    """(y, (critic_loss, metrics), (actor_loss, metrics)), in one compilation."""
    return (
        td3.critic_target(state, batch, key, config),
        td3.critic_loss(state.critic_params, state, batch, key, config),
        td3.actor_loss(state.actor_params, state, batch, key, config),
    )


def make_batch(seed):
    rng = np.random.default_rng(seed)
    f32 = lambda x: np.asarray(x, np.float32)
    return Transition(
        obs=f32(rng.normal(size=(B, OBS_DIM))),
        action=f32(rng.uniform(-1.0, 1.0, size=(B, ACT_DIM))),
        reward=f32(rng.normal(size=B)),
        next_obs=f32(rng.normal(size=(B, OBS_DIM))),
        terminated=f32([0, 1, 0, 0, 0]),  # row 1 terminates
        truncated=f32([0, 0, 1, 0, 0]),  # row 2 is cut by a time limit
    )


def stack(trees):
    return jax.tree.map(lambda *xs: np.stack(xs), *trees)


def np_mlp(p, x):
    n = len(p)
    for i in range(n):
        x = x @ np.asarray(p[f"Dense_{i}"]["kernel"]) + np.asarray(p[f"Dense_{i}"]["bias"])
        x = np.maximum(x, 0.0) if i < n - 1 else x
    return x


def np_actor(params, obs):
    return np.tanh(np_mlp(params["params"]["MLP_0"], np.asarray(obs)))


def np_critics(params, obs, action):
    """-> [num_critics, B]"""
    p = params["params"]["VmapMLP_0"]
    x = np.concatenate([np.asarray(obs), np.asarray(action)], axis=-1)
    return np.stack([np_mlp(jax.tree.map(lambda a: a[i], p), x)[..., 0] for i in range(p["Dense_0"]["bias"].shape[0])])


def perturbed_state(config, seed):
    """Targets different from the online nets, and a target actor that saturates near +1."""
    rng = np.random.default_rng(seed)
    jitter = lambda tree: jax.tree.map(lambda x: np.asarray(x + 0.3 * rng.normal(size=x.shape), np.float32), tree)
    state = init(jax.random.key(seed), config)
    target_actor = jitter(state.target_actor_params)
    target_actor["params"]["MLP_0"]["Dense_1"]["bias"] = np.float32([3.0, -0.2])
    return state.replace(target_actor_params=target_actor, target_critic_params=jitter(state.target_critic_params))


def changed(a, b):
    return any(not np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def assert_trees_close(a, b):
    jax.tree.map(lambda x, y: np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6), a, b)


@pytest.mark.parametrize("twin", [True, False])
@pytest.mark.parametrize("target_noise", [0.0, 0.3])
def test_critic_target_matches_hand_computation(twin, target_noise):
    config = td3.Config(twin_critics=twin, target_noise=target_noise, target_noise_clip=0.1,
                        gamma=0.9, reward_scale=2.0, **TINY)
    state, batch, key = perturbed_state(config, 0), make_batch(1), jax.random.key(2)

    y = np.asarray(target_and_losses(state, batch, key, config)[0])

    mu = np_actor(state.target_actor_params, batch.next_obs)
    eps = np.clip(target_noise * np.asarray(jax.random.normal(key, (B, ACT_DIM))), -0.1, 0.1)
    next_q = np_critics(state.target_critic_params, batch.next_obs, np.clip(mu + eps, -1.0, 1.0))
    assert next_q.shape[0] == (2 if twin else 1)
    reward, bootstrap = 2.0 * batch.reward, 0.9 * (1.0 - batch.terminated)
    np.testing.assert_allclose(y, reward + bootstrap * next_q.min(axis=0), rtol=1e-5, atol=1e-6)

    # Each fix must make a difference here, or the comparison above would prove nothing.
    assert y[1] == pytest.approx(reward[1])  # terminated: reward only
    assert abs(y[2] - reward[2]) > 1e-3  # truncated: still bootstraps
    if twin:
        assert not np.allclose(y, reward + bootstrap * next_q[0])
    no_noise_y = reward + bootstrap * np_critics(state.target_critic_params, batch.next_obs, mu).min(axis=0)
    if target_noise > 0:
        assert (np.abs(mu + eps) > 1.0).any()  # the [-1, 1] action clip is exercised
        assert not np.allclose(y, no_noise_y)
    else:
        np.testing.assert_allclose(y, no_noise_y, rtol=1e-5, atol=1e-6)


def test_losses_match_hand_computation():
    config = td3.Config(target_noise_clip=0.1, gamma=0.9, reward_scale=2.0, **TINY)  # shares a compilation
    state, batch, key = perturbed_state(config, 3), make_batch(4), jax.random.key(5)

    y, (loss, metrics), (actor_loss, _) = target_and_losses(state, batch, key, config)
    q = np_critics(state.critic_params, batch.obs, batch.action)
    np.testing.assert_allclose(loss, ((q - y) ** 2).mean(axis=1).sum(), rtol=1e-5)
    assert metrics["critic_loss"] == loss

    q_pi = np_critics(state.critic_params, batch.obs, np_actor(state.actor_params, batch.obs))
    np.testing.assert_allclose(actor_loss, -q_pi[0].mean(), rtol=1e-5)
    assert not np.isclose(q_pi[0].mean(), q_pi[1].mean())  # so it matters that the first critic is used


@pytest.mark.parametrize("config", [td3.Config(policy_delay=3, **TINY), td3.ddpg_config(**TINY)], ids=["td3", "ddpg"])
def test_actor_and_targets_update_only_every_policy_delay_steps(config, monkeypatch):
    """Parameters change exactly on due steps, and the actor gradient runs only then.

    `actor_loss` is wrapped with a runtime callback: a select (both branches executed)
    instead of a real cond would call it on every step.
    """
    calls = []
    original = td3.actor_loss

    def counted_actor_loss(*args):
        jax.debug.callback(lambda: calls.append(1))
        return original(*args)

    monkeypatch.setattr(td3, "actor_loss", counted_actor_loss)
    fresh_update = jax.jit(lambda *args: td3.update(*args))  # a new trace, not jit's cached one
    state = init(jax.random.key(0), config)
    for i in range(6):
        before = len(calls)
        new, metrics = fresh_update(state, make_batch(100 + i), jax.random.key(100 + i), config)
        jax.effects_barrier()
        due = (i + 1) % config.policy_delay == 0
        assert int(new.step) == i + 1
        assert changed(state.critic_params, new.critic_params)
        assert changed(state.actor_params, new.actor_params) == due
        assert changed(state.target_actor_params, new.target_actor_params) == due
        assert changed(state.target_critic_params, new.target_critic_params) == due
        assert (len(calls) > before) == due
        assert float(metrics["actor_updated"]) == float(due)
        assert (float(metrics["actor_loss"]) != 0.0) == due
        state = new


def test_ddpg_has_one_critic_td3_two():
    ddpg = td3.ddpg_config(**TINY)
    assert (ddpg.twin_critics, ddpg.policy_delay, ddpg.target_noise) == (False, 1, 0.0)
    assert td3.ddpg_config(policy_delay=2).policy_delay == 2
    for config, num in [(ddpg, 1), (td3.Config(**TINY), 2)]:
        state = init(jax.random.key(0), config)
        for tree in (state.critic_params, state.target_critic_params):
            assert {x.shape[0] for x in jax.tree.leaves(tree)} == {num}


def test_jit_matches_no_jit():
    config = td3.Config(**TINY)
    state = init(jax.random.key(0), config).replace(step=jnp.int32(1))  # an actor step; eager steps are slow
    batch, key = make_batch(0), jax.random.key(1)
    eager, jitted = td3.update(state, batch, key, config), update(state, batch, key, config)
    assert float(jitted[1]["actor_updated"]) == 1.0
    assert_trees_close(eager, jitted)


SEED_AXES = td3.State(*[0] * 6, step=None)  # every field over seeds but the shared step counter


def has_cond(jaxpr):
    return "cond[" in str(jaxpr)


def test_vmap_over_seeds_equals_separate_runs_and_keeps_cond():
    config = td3.Config(**TINY)
    keys = jax.random.split(jax.random.key(0), 2)
    vupdate = jax.vmap(td3.update, in_axes=(SEED_AXES, 0, 0, None), out_axes=(SEED_AXES, 0))
    jit_vupdate = jax.jit(vupdate)
    singles = [init(k, config) for k in keys]
    states = stack(singles).replace(step=singles[0].step)  # == vmap(init, out_axes=SEED_AXES), without compiling it
    for i in range(3):
        batches, update_keys = [make_batch(10 * i + s) for s in range(2)], jax.random.split(jax.random.key(i), 2)
        states, metrics = jit_vupdate(states, stack(batches), update_keys, config)
        for s in range(2):
            singles[s], m = update(singles[s], batches[s], update_keys[s], config)
            assert_trees_close(jax.tree.map(lambda x: x[s], metrics), m)
    for s in range(2):
        assert_trees_close(jax.tree.map(lambda x: x[s], states.replace(step=jnp.stack([states.step] * 2))), singles[s])
    assert has_cond(jax.make_jaxpr(vupdate)(states, stack(batches), update_keys, config))

    def run(key, batch):  # a whole run vmapped over seeds: `step` starts as a constant, stays unbatched
        return td3.update(td3.init(key, config, OBS_DIM, ACT_DIM), batch, key, config)

    assert has_cond(jax.make_jaxpr(jax.vmap(run))(keys, stack(batches)))
    # Control: a batched step (plain vmap of init) turns the cond into a select.
    batched = jax.eval_shape(jax.vmap(lambda k: init(k, config)), keys)
    assert not has_cond(jax.make_jaxpr(jax.vmap(td3.update, in_axes=(0, 0, 0, None)))(batched, stack(batches), keys, config))


def test_vmap_over_learning_rates_equals_separate_runs():
    lrs = np.float32([1e-3, 3e-4])
    config = td3.Config(actor_lr=lrs, critic_lr=lrs, **TINY)
    config_axes = jax.tree.map(lambda x: 0 if np.ndim(x) else None, config)
    state = init(jax.random.key(0), config).replace(step=jnp.int32(1))  # the next update is an actor step
    batch, key = make_batch(1), jax.random.key(2)
    swept, _ = jax.jit(jax.vmap(td3.update, in_axes=(None, None, None, config_axes)))(state, batch, key, config)
    for i, lr in enumerate(lrs):
        single, _ = update(state, batch, key, td3.Config(actor_lr=float(lr), critic_lr=float(lr), **TINY))
        assert_trees_close(jax.tree.map(lambda x: x[i], swept.actor_params), single.actor_params)
        assert_trees_close(jax.tree.map(lambda x: x[i], swept.critic_params), single.critic_params)


def test_act():
    config = td3.Config(exploration_noise=2.0, **TINY)
    state, obs, key = init(jax.random.key(0), config), make_batch(1).obs, jax.random.key(2)
    mu = td3.act(state.actor_params, obs, key, config, deterministic=True)
    np.testing.assert_allclose(mu, np_actor(state.actor_params, obs), rtol=1e-5, atol=1e-6)
    noisy_mu = np.asarray(mu) + 2.0 * np.asarray(jax.random.normal(key, (B, ACT_DIM)))
    assert (np.abs(noisy_mu) > 1.0).any()  # the clip is exercised
    np.testing.assert_allclose(td3.act(state.actor_params, obs, key, config, deterministic=False),
                               np.clip(noisy_mu, -1.0, 1.0), rtol=1e-5, atol=1e-6)
    assert td3.act(state.actor_params, obs[0], key, config, deterministic=True).shape == (ACT_DIM,)


@pytest.mark.parametrize(
    "field, value",
    [("actor_lr", -1.0), ("critic_lr", 0.0), ("gamma", 1.5), ("gamma", 1.0), ("tau", 0.0), ("exploration_noise", -0.1),
     ("target_noise", -0.2), ("target_noise_clip", -0.5), ("reward_scale", 0.0),
     ("hidden_sizes", ()), ("twin_critics", 1), ("policy_delay", 0)],
)
def test_validation_errors_name_the_field(field, value):
    config = td3.Config(**{**TINY, field: value})
    with pytest.raises(ValueError, match=rf"Config\.{field}={value!r}.*must be"):
        config.validate()
    with pytest.raises(ValueError, match=rf"Config\.{field}"):
        td3.init(jax.random.key(0), config, OBS_DIM, ACT_DIM)


def test_validation_skips_traced_values():
    jax.jit(lambda c: c.validate())(td3.Config(actor_lr=-1.0, **TINY))  # traced leaf: not checked
    td3.Config(actor_lr=np.float32([1e-3, 3e-4]), **TINY).validate()
    with pytest.raises(ValueError, match="actor_lr"):
        td3.Config(actor_lr=np.float32([1e-3, -1.0]), **TINY).validate()
