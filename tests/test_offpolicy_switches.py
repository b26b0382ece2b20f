"""The switches of the off-policy agents beyond the papers' defaults (`td3.Config`, `sac.Config`): AdamW's
decoupled weight decay, LayerNorm in the hidden layers, the critics' own widths, and `--set` for them."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tyro

from jaxrl_cc.algos import networks
from jaxrl_cc.runs import runner
from jaxrl_cc.algos import sac, td3
from jaxrl_cc.algos.buffer import Transition
from jaxrl_cc.runs.spec import RunSpec


def _batch(n=8):
    k_o, k_a = jax.random.split(jax.random.PRNGKey(0))
    obs = jax.random.normal(k_o, (n, 3))
    return Transition(obs, jax.random.uniform(k_a, (n, 2), minval=-1, maxval=1), obs[:, 0], obs, jnp.zeros(n),
                      jnp.zeros(n))


@pytest.mark.parametrize("algo", [td3, sac])
def test_weight_decay_is_decoupled_from_the_adam_step(algo):
    """One update with weight decay w equals the one without, less lr * w * p (AdamW) for every parameter."""
    plain = algo.Config(hidden_sizes=(8,), policy_delay=1) if algo is td3 else algo.Config(hidden_sizes=(8,))
    decayed = plain.replace(weight_decay=0.1)
    state = algo.init(jax.random.PRNGKey(1), plain, 3, 2)
    update = jax.jit(algo.update)
    a, _ = update(state, _batch(), jax.random.PRNGKey(2), plain)
    b, _ = update(state, _batch(), jax.random.PRNGKey(2), decayed)
    for field, lr in (("critic_params", plain.critic_lr), ("actor_params", plain.actor_lr)):
        expected = jax.tree.map(lambda new, old: new - lr * 0.1 * old, getattr(a, field), getattr(state, field))
        for x, y in zip(jax.tree.leaves(getattr(b, field)), jax.tree.leaves(expected)):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-6, atol=1e-8, err_msg=field)
    assert jax.tree.structure(a) == jax.tree.structure(b)  # the same state whatever the decay
    with pytest.raises(ValueError, match="weight_decay=-1.0 is invalid: must be >= 0"):
        plain.replace(weight_decay=-1.0).validate()


def test_layer_norm_normalizes_each_hidden_layer():
    mlp = networks.MLP((16, 16), 3, layer_norm=True)
    x = jax.random.normal(jax.random.PRNGKey(0), (5, 4)) * 100.0
    params = mlp.init(jax.random.PRNGKey(1), x)["params"]
    assert sorted(params) == ["Dense_0", "Dense_1", "Dense_2", "LayerNorm_0", "LayerNorm_1"]
    assert networks.MLP.output_size(params) == 3
    _, inter = mlp.apply({"params": params}, x, capture_intermediates=True)
    normed = inter["intermediates"]["LayerNorm_0"]["__call__"][0]  # [5, 16]: zero mean, unit variance per row
    np.testing.assert_allclose(normed.mean(-1), 0.0, atol=1e-5)
    np.testing.assert_allclose(normed.var(-1), 1.0, rtol=1e-3)


@pytest.mark.parametrize("algo", [td3, sac])
def test_critic_widths_and_layer_norm_reach_the_networks(algo):
    config = algo.Config(hidden_sizes=(8,), critic_hidden_sizes=(16, 4), layer_norm=True)
    state = algo.init(jax.random.PRNGKey(0), config, 3, 2)
    critic = state.critic_params["params"]["VmapMLP_0"]
    assert critic["Dense_0"]["kernel"].shape[-1] == 16 and critic["Dense_1"]["kernel"].shape[-1] == 4
    assert "LayerNorm_1" in critic and "LayerNorm_0" in state.actor_params["params"]["MLP_0"]
    assert state.actor_params["params"]["MLP_0"]["Dense_0"]["kernel"].shape[-1] == 8
    new, metrics = jax.jit(algo.update)(state, _batch(), jax.random.PRNGKey(1), config)
    assert np.isfinite(float(metrics["critic_loss"]))
    action = algo.act(new.actor_params, jnp.zeros((4, 3)), None, config, True)
    assert action.shape == (4, 2)
    with pytest.raises(ValueError, match=r"critic_hidden_sizes=\(\) is not allowed"):
        config.replace(critic_hidden_sizes=()).validate()


def test_repeated_set_flags_all_apply_and_static_fields_are_settable(tmp_path):
    args = ["--algo", "td3", "--preset", "cheap", "--run-dir", str(tmp_path), "--set", "gamma=0.95",
            "--set", "layer_norm=true", "--set", "critic_hidden_sizes=32,32", "--set", "num_atoms=11",
            "--set", "weight_decay=0.1"]
    plan = runner.resolve(tyro.cli(RunSpec, args=args).validate())
    c = plan.resolved["algo_config"]
    assert (c["gamma"], c["layer_norm"], c["critic_hidden_sizes"], c["num_atoms"], c["weight_decay"]) == (
        0.95, True, (32, 32), 11, 0.1)
    for bad, pattern in [("layer_norm=3", "--set layer_norm=3: expected true or false"),
                         ("hidden_sizes=a,b", "--set hidden_sizes=a,b: expected sizes like 256,256"),
                         ("policy_delay=1.5", "--set policy_delay=1.5: expected an int")]:
        with pytest.raises(ValueError, match=pattern):
            runner.resolve(RunSpec(algo="td3", preset="cheap", run_dir=str(tmp_path), set=(bad,)).validate())


@pytest.mark.parametrize("algo", [td3, sac])
def test_bf16_computes_in_bf16_with_float32_master_weights(algo):
    """bf16 changes the products, not the parameters: the same float32 parameters, outputs within bf16's
    rounding of the float32 ones, float32 outputs, and float32 gradients and updates."""
    config = algo.Config(hidden_sizes=(16, 16))
    fast = config.replace(bf16=True)
    state = algo.init(jax.random.PRNGKey(0), config, 3, 2)
    state_bf16 = algo.init(jax.random.PRNGKey(0), fast, 3, 2)
    assert all(x.dtype == jnp.float32 for x in jax.tree.leaves(state_bf16.actor_params))
    for x, y in zip(jax.tree.leaves(state.critic_params), jax.tree.leaves(state_bf16.critic_params)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    obs = jax.random.normal(jax.random.PRNGKey(1), (64, 3))
    exact = algo.act(state.actor_params, obs, None, config, True)
    rounded = algo.act(state.actor_params, obs, None, fast, True)
    assert rounded.dtype == jnp.float32
    err = float(jnp.max(jnp.abs(rounded - exact)))
    assert 0.0 < err < 0.05, err  # bf16 has 8 bits of mantissa: differs, but only by its rounding
    new, metrics = jax.jit(algo.update)(state_bf16, _batch(), jax.random.PRNGKey(2), fast)
    assert all(x.dtype == jnp.float32 for x in jax.tree.leaves(new.critic_params))
    assert np.isfinite(float(metrics["critic_loss"]))
    with pytest.raises(ValueError, match="bf16=1 is not allowed: must be a bool"):
        config.replace(bf16=1).validate()


@pytest.mark.parametrize("algo", [td3, sac])
def test_obs_normalization_is_the_plain_update_on_the_normalized_batch(algo):
    """With normalize_obs, one update merges the batch into the statistics and then equals the plain
    update on the batch normalized by them; `act` on raw obs equals the plain `act` on normalized obs;
    the optimizer (with weight decay) leaves the statistics alone."""
    from jaxrl_cc.algos import normalize
    extra = dict(policy_delay=1) if algo is td3 else {}
    plain = algo.Config(hidden_sizes=(8,), weight_decay=0.1, **extra)
    normed = plain.replace(normalize_obs=True)
    state = algo.init(jax.random.PRNGKey(1), normed, 3, 2)
    stats0 = state.actor_params["obs_norm"]
    assert float(stats0.count) == 0.0
    batch = _batch()._replace(obs=_batch().obs * 5.0 + 2.0)
    new, _ = jax.jit(algo.update)(state, batch, jax.random.PRNGKey(2), normed)
    stats = new.actor_params["obs_norm"]
    np.testing.assert_allclose(np.asarray(stats.mean), np.asarray(batch.obs.mean(0)), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(stats.var), np.asarray(batch.obs.var(0)), rtol=1e-4)
    assert float(stats.count) == 8.0
    norm = lambda x: normalize.normalize(stats, x)
    plain_state = state.replace(actor_params={"params": state.actor_params["params"]})
    ref, _ = jax.jit(algo.update)(plain_state, batch._replace(obs=norm(batch.obs), next_obs=norm(batch.next_obs)),
                                  jax.random.PRNGKey(2), plain)
    for field in ("critic_params", "target_critic_params"):
        for x, y in zip(jax.tree.leaves(getattr(new, field)), jax.tree.leaves(getattr(ref, field))):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-7, err_msg=field)
    for x, y in zip(jax.tree.leaves(new.actor_params["params"]), jax.tree.leaves(ref.actor_params["params"])):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-7)
    raw = jax.random.normal(jax.random.PRNGKey(3), (4, 3)) * 5.0
    np.testing.assert_allclose(np.asarray(algo.act(new.actor_params, raw, None, normed, True)),
                               np.asarray(algo.act(ref.actor_params, norm(raw), None, plain, True)), rtol=1e-5)
