"""The shared off-policy machinery on the cheap PointMass task (no MJX compile)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_cc.runs import checkpoint, plan, runner, spec
from jaxrl_cc.training import loops, presets
from jaxrl_cc.algos import sac, td3
from jaxrl_cc.envs.point_mass import PointMass
from jaxrl_cc.training.train import OffPolicyTrainConfig, make_train, state_axes

TC = OffPolicyTrainConfig(total_env_steps=400, num_envs=4, updates_per_step=2, batch_size=16, buffer_size=256,
                 learning_starts=64, eval_every=64, num_eval_episodes=2, eval_steps=10)
CFG = sac.Config(hidden_sizes=(8,))


def _allclose_tree(a, b, **kw):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), **kw)


@pytest.fixture(scope="module")
def trainer():
    return make_train(sac, PointMass())


@pytest.fixture(scope="module")
def train(trainer):
    """One seed's whole training, compiled once for the tests below."""
    return jax.jit(trainer.train, static_argnums=2)


@pytest.fixture(scope="module")
def vmapped(trainer):
    """Two programs' whole training, keys and configs batched, compiled once: seeds and learning-rate sweeps."""
    return jax.jit(jax.vmap(trainer.train, in_axes=(0, 0, None)), static_argnums=2)


def _stacked(*configs):
    return jax.tree.map(lambda *x: jnp.stack([jnp.float32(v) for v in x]), *configs)


def test_scan_chunk_equals_python_loop(trainer):
    ts = jax.jit(trainer.warmup, static_argnums=2)(trainer.init(jax.random.PRNGKey(0), CFG, TC), CFG, TC)
    chunk = jax.jit(trainer.run_chunk, static_argnums=(2, 3))
    scanned, _ = chunk(ts, CFG, TC, 4)
    looped = ts
    for _ in range(4):
        looped, _ = chunk(looped, CFG, TC, 1)
    _allclose_tree(scanned, looped, rtol=1e-5, atol=1e-6)
    assert int(scanned.env_steps) == int(ts.env_steps) + 4 * TC.num_envs


def test_vmapped_seeds_equal_separate_runs(vmapped, train):
    keys = jax.random.split(jax.random.PRNGKey(1), 2)
    ts_v, m_v = vmapped(keys, _stacked(CFG, CFG), TC)
    for i in range(2):
        ts_i, m_i = train(keys[i], CFG, TC)
        _allclose_tree(jax.tree.map(lambda x: x[i], ts_v.agent.actor_params), ts_i.agent.actor_params, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(np.asarray(m_v["eval_return"][i]), np.asarray(m_i["eval_return"]), rtol=1e-4, atol=1e-4)
    # seeds really differ (no shared gradients or data)
    assert not np.allclose(np.asarray(m_v["critic_loss"][0]), np.asarray(m_v["critic_loss"][1]))


def test_same_seed_gives_identical_parameters_and_different_seeds_differ(train):
    """Determinism on CPU: two runs of one seed agree bit for bit, in parameters, optimizer and buffer."""
    a, ma = train(jax.random.PRNGKey(7), CFG, TC)
    b, mb = train(jax.random.PRNGKey(7), CFG, TC)
    paths = jax.tree_util.tree_flatten_with_path(a)[0]
    for (path, x), y in zip(paths, jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=jax.tree_util.keystr(path))
    np.testing.assert_array_equal(np.asarray(ma["critic_loss"]), np.asarray(mb["critic_loss"]))
    c, _ = train(jax.random.PRNGKey(8), CFG, TC)
    differ = [not np.array_equal(np.asarray(x), np.asarray(y))
              for x, y in zip(jax.tree.leaves(a.agent.actor_params), jax.tree.leaves(c.agent.actor_params))]
    assert all(differ)


def test_learning_rate_sweep_is_vmappable(vmapped):
    keys = jnp.stack([jax.random.PRNGKey(0)] * 2)
    ts, m = vmapped(keys, _stacked(CFG.replace(actor_lr=1e-4), CFG.replace(actor_lr=1e-2)), TC)
    assert vmapped._cache_size() == 1  # the seeds' program (test_vmapped_seeds_equal_separate_runs)
    a0, a1 = (jax.tree.map(lambda x: x[i], ts.agent.actor_params) for i in range(2))
    assert not np.allclose(np.asarray(jax.tree.leaves(a0)[0]), np.asarray(jax.tree.leaves(a1)[0]))


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_learns_point_mass(algo):
    """Random policy: about -45; threshold -8 (the optimum is about -3). Half the cheap preset's budget:
    both pass -8 by its second evaluation (2,000 env steps)."""
    cfg, tc = presets.algo_config(algo, "cheap"), presets.train_config(algo, "cheap").replace(total_env_steps=3000)
    tr = make_train(presets.algo_module(algo), PointMass())
    ts, m = jax.jit(tr.train, static_argnums=2)(jax.random.PRNGKey(0), cfg, tc)
    returns = np.asarray(m["eval_return"])
    assert returns[0] < returns[-1], returns
    assert returns[-1] > -8.0, returns


def test_checkpoint_round_trip(tmp_path, trainer):
    ts = trainer.init(jax.random.PRNGKey(0), CFG, TC)
    checkpoint.save(str(tmp_path / "ck"), ts, meta={"note": "x"})
    restored = checkpoint.restore(str(tmp_path / "ck"), ts)
    for x, y in zip(jax.tree.leaves(ts), jax.tree.leaves(restored)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert checkpoint.load_meta(str(tmp_path / "ck"))["format_version"] == checkpoint.FORMAT_VERSION


def test_non_finite_metric_is_reported_with_step_and_component():
    metrics = {"critic_loss": np.array([0.1, np.nan]), "train_episode_return": np.array([np.nan, np.nan])}
    with pytest.raises(loops.NonFiniteError, match=r"critic_loss at env step 512 in seed=1"):
        loops.check_finite(metrics, 512, ["seed=0", "seed=1"])
    loops.check_finite({"train_episode_return": np.array([np.nan])}, 0, ["seed=0"])  # no finished episode is fine
    # an in-loop evaluation with no result yet is NaN by design, a NaN result is not
    pending = {"eval_return": np.array([np.nan, np.nan]), "eval_length": np.array([np.nan, np.nan]),
               "eval_valid": np.array([0.0, 0.0])}
    loops.check_finite(pending, 64, ["seed=0", "seed=1"])
    with pytest.raises(loops.NonFiniteError, match=r"eval_return at env step 64 in seed=1"):
        loops.check_finite({**pending, "eval_valid": np.array([1.0, 1.0]), "eval_return": np.array([1.0, np.nan]),
                             "eval_length": np.array([5.0, 5.0])}, 64, ["seed=0", "seed=1"])


def test_stop_at_return_waits_for_a_result():
    from jaxrl_cc.runs import outputs

    rule = outputs.stop_at_return(0.0)
    ev = outputs.Evaluation(0, 100, [], float("nan"), 1.0, 1.0, 1.0, 1.0, eval_env_steps=None)
    assert rule.check(ev) is None  # no in-loop result yet
    message = rule.check(outputs.Evaluation(1, 200, [], 5.0, 2.0, 2.0, 1.0, 1.0, eval_env_steps=100))
    assert "(the parameters at 100)" in message and "after 200 env steps" in message
    assert outputs.stop_at_return(1e9).check(outputs.Evaluation(1, 200, [], 5.0, 2.0, 2.0, 1.0, 1.0)) is None


def test_train_config_validation():
    with pytest.raises(ValueError, match="num_envs"):
        OffPolicyTrainConfig(num_envs=0).validate()
    with pytest.raises(ValueError, match="learning_starts"):
        OffPolicyTrainConfig(learning_starts=10, batch_size=256).validate()


def test_overrides_name_the_field():
    with pytest.raises(ValueError, match="allowed: .*actor_lr"):
        spec.apply_overrides(sac.Config(), ["bogus=1"])
    assert spec.apply_overrides(td3.Config(), ["tau=0.01"]).tau == 0.01
    with pytest.raises(ValueError, match="unknown algo 'ppo2'; allowed: sac, td3, ddpg"):
        presets.algo_module("ppo2")


def test_runner_vmap_keeps_td3_delayed_update_a_real_cond():
    """With state_axes the shared update counter stays unbatched, so lax.cond is not turned into a select."""
    tr = make_train(td3, PointMass())
    cfg = td3.Config(hidden_sizes=(8,))
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    axes = state_axes(jax.eval_shape(lambda k: tr.init(k, cfg, TC), keys[0]))
    ts = jax.vmap(lambda k: tr.init(k, cfg, TC), out_axes=axes)(keys)
    assert ts.agent.step.shape == () and ts.agent.critic_params is not None
    chunk = jax.vmap(lambda t: tr.run_chunk(t, cfg, TC, 1), in_axes=(axes,), out_axes=(axes, 0))
    text = str(jax.make_jaxpr(chunk)(ts))
    assert "cond[" in text
    plain = jax.vmap(lambda t: tr.run_chunk(t, cfg, TC, 1))  # batched counter: the cond becomes a select
    batched = jax.vmap(lambda k: tr.init(k, cfg, TC))(keys)
    assert "cond[" not in str(jax.make_jaxpr(plain)(batched))


def test_schedule_says_what_a_config_rounds():
    """The loop runs whole iterations; a schedule that rounds what was asked says so (nothing silently dropped)."""
    from jaxrl_cc.runs import runner
    from jaxrl_cc.training import presets

    tc = presets.train_config("sac", "default")  # 5M steps, 1024 envs, eval every 500k, warm-up 20,480
    s = plan.schedule(tc, tc.num_envs)
    assert (s["warmup_env_steps"], s["eval_period_env_steps"], s["num_evals"]) == (20_480, 488 * 1024, 9)
    assert s["total_env_steps"] == 20_480 + 9 * 488 * 1024 == 4_517_888 and s["rounded"]
    assert "asked total_env_steps=5,000,000, eval_every=500,000" in s["text"]
    exact = OffPolicyTrainConfig(total_env_steps=256 + 3 * 64, num_envs=8, eval_every=64, learning_starts=256, batch_size=64,
                        buffer_size=4096)
    s = plan.schedule(exact, exact.num_envs)
    assert not s["rounded"] and s["total_env_steps"] == exact.total_env_steps and s["num_evals"] == 3
    assert s["text"] == "448 env steps per seed = warm-up 256 + 3 evaluation period(s) of 64 (8 x 8)"
    on = presets.train_config("ppo", "cheap")
    s = plan.schedule(on, on.steps_per_iter)
    assert s["warmup_env_steps"] == 0 and s["total_env_steps"] == s["num_evals"] * s["eval_period_env_steps"]
    assert s["rounded"] == (s["total_env_steps"] != on.total_env_steps or s["eval_period_env_steps"] != on.eval_every)
