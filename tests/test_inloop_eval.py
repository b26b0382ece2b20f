"""Evaluation inside the training chunk (jaxrl_cc.training.inloop_eval) returns what the separate evaluation
returns for the same parameters and reset keys: the snapshot taken when its cohort began."""

from types import SimpleNamespace

import jax
import numpy as np
import pytest

from jaxrl_cc.training import presets
from jaxrl_cc.algos import sac
from jaxrl_cc.envs.point_mass import PointMass
from jaxrl_cc.training.evaluate import evaluate
from jaxrl_cc.training.train import OffPolicyTrainConfig, make_train

# 25 env steps a chunk, 40-step episodes: two cohorts in flight, each reported two chunks after it began
TC = OffPolicyTrainConfig(total_env_steps=256 + 3 * 100, num_envs=4, updates_per_step=2, batch_size=32, buffer_size=1024,
                 learning_starts=256, eval_every=100, num_eval_episodes=6, eval_steps=40, eval_in_loop=True)


@pytest.fixture(scope="module")
def sac_chunks():
    """SAC (cheap preset) after its warm-up, then three in-loop chunks, one compiled program: the states
    before and after each chunk, the chunks' keys and metrics."""
    env, config = PointMass(), presets.algo_config("sac", "cheap")
    trainer = make_train(sac, env)
    chunk = jax.jit(lambda ts, k: trainer.run_chunk(ts, config, TC, TC.iters_per_eval, k))
    states = [jax.jit(lambda k: trainer.warmup(trainer.init(k, config, TC), config, TC))(jax.random.PRNGKey(0))]
    keys, results = jax.random.split(jax.random.PRNGKey(1), 3), []
    for k in keys:
        ts, metrics = chunk(states[-1], k)
        states.append(ts)
        results.append(jax.device_get(metrics))
    return SimpleNamespace(env=env, config=config, trainer=trainer, chunk=chunk, states=states, keys=keys,
                           results=results)


def test_in_loop_results_equal_the_separate_evaluation_of_each_cohorts_snapshot(sac_chunks):
    run, config = sac_chunks, sac_chunks.config
    assert TC.env_steps_per_chunk == 25 and TC.eval_cohorts == 2
    assert run.chunk._cache_size() == 1
    results = run.results
    assert results[0]["eval_valid"] == 0.0 and np.isnan(results[0]["eval_return"])  # the first cohort still runs
    policy = jax.tree_util.Partial(lambda p, o: sac.act(p, o, None, config, True))
    for i in (1, 2):  # the cohort begun at the start of chunk i - 1, from the state before it
        before = run.states[i - 1]
        ref = evaluate(run.env, policy, before.agent.actor_params, run.keys[i - 1], TC.num_eval_episodes, TC.eval_steps)
        got = results[i]
        assert got["eval_valid"] == 1.0 and got["eval_params_env_steps"] == int(before.env_steps)
        np.testing.assert_allclose(got["eval_return"], np.mean(ref.returns), rtol=1e-5)
        np.testing.assert_allclose(got["eval_return_std"], np.std(ref.returns), rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(got["eval_length"], np.mean(ref.lengths), rtol=1e-6)
    # the actor trained meanwhile: a later snapshot evaluates differently
    assert results[1]["eval_return"] != results[2]["eval_return"]


def test_separate_and_in_loop_training_are_the_same_training(sac_chunks):
    """The extra rows change nothing for the training envs: the same chunks without them (the separate
    evaluation's training) end with the same agent, buffer and training envs."""
    run, tc = sac_chunks, TC.replace(eval_in_loop=False)
    chunk = jax.jit(lambda ts: run.trainer.run_chunk(ts, run.config, tc, tc.iters_per_eval))
    ts = run.states[0].replace(evaluation=None)
    for _ in run.keys:
        ts, _ = chunk(ts)
    in_loop = run.states[-1]
    for name in ("agent", "buffer", "env_state", "key", "env_steps"):
        for a, b in zip(jax.tree.leaves(getattr(in_loop, name)), jax.tree.leaves(getattr(ts, name)), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6, err_msg=name)


def test_ppo_in_loop_results_equal_the_separate_evaluation():
    from jaxrl_cc.training import train_onpolicy
    from jaxrl_cc.algos import ppo

    env, config = PointMass(), presets.algo_config("ppo", "cheap")
    tc = train_onpolicy.OnPolicyTrainConfig(total_env_steps=3 * 256, num_envs=8, rollout_length=8, eval_every=256,
                                    num_eval_episodes=5, eval_steps=40, eval_in_loop=True)
    assert tc.env_steps_per_chunk == 32 and tc.eval_cohorts == 2
    trainer = train_onpolicy.make_train(ppo, env)
    chunk = jax.jit(lambda ts, k: trainer.run_chunk(ts, config, tc, tc.iters_per_eval, k))
    ts = jax.jit(lambda k: trainer.init(k, config, tc))(jax.random.PRNGKey(0))
    keys = jax.random.split(jax.random.PRNGKey(1), 2)
    params0 = ts.agent.actor_params
    for k in keys:
        ts, metrics = chunk(ts, k)
    policy = jax.tree_util.Partial(lambda p, o: ppo.act(p, o, None, config, True))
    ref = evaluate(env, policy, params0, keys[0], tc.num_eval_episodes, tc.eval_steps)
    assert metrics["eval_valid"] == 1.0 and metrics["eval_params_env_steps"] == 0
    np.testing.assert_allclose(metrics["eval_return"], np.mean(ref.returns), rtol=1e-5)


def test_the_switch_is_a_bool_and_the_cohorts_follow_the_schedule():
    import pytest

    with pytest.raises(ValueError, match="OffPolicyTrainConfig.eval_in_loop must be True or False, got 1"):
        TC.replace(eval_in_loop=1).validate()
    default = presets.train_config("sac", "default")  # 488 env steps a chunk, 1000-step episodes
    assert default.env_steps_per_chunk == 488 and default.eval_cohorts == 3 and not default.eval_in_loop
    ppo = presets.train_config("ppo", "default")  # 50 rollouts of 20 steps a chunk
    assert ppo.env_steps_per_chunk == 1000 and ppo.eval_cohorts == 1
