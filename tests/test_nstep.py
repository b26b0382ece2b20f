"""n-step returns (`jaxrl_cc.algos.buffer.sample_sequences`, `n_step_transition`) and TD3's per-env exploration
noise: hand-computed returns, runs that never cross an episode end, truncation bootstrapping from the
final observation, and the buffer's env-major layout across its wrap-around."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_cc.algos import buffer as rb
from jaxrl_cc.algos import sac, td3
from jaxrl_cc.training.train import OffPolicyTrainConfig, check_n_step_fits


def _seq(reward, terminated, truncated):
    """One run [1, n] whose next_obs at step k is the value 10 + k (so the bootstrap's step can be read)."""
    n = len(reward)
    f = lambda x: jnp.asarray([x], jnp.float32)
    return rb.Transition(obs=jnp.zeros((1, n, 1)), action=jnp.zeros((1, n, 1)), reward=f(reward),
                         next_obs=(10.0 + jnp.arange(n, dtype=jnp.float32)).reshape(1, n, 1),
                         terminated=f(terminated), truncated=f(truncated))


@pytest.mark.parametrize("case, expected", [
    # (rewards, terminated, truncated) -> (return, bootstrap step, discount)
    (([1.0, 2.0, 4.0], [0, 0, 0], [0, 0, 0]), (1 + 0.5 * 2 + 0.25 * 4, 2, 0.125)),
    (([1.0, 2.0, 4.0], [0, 1, 0], [0, 0, 0]), (1 + 0.5 * 2, 1, 0.0)),        # terminated: no bootstrap
    (([1.0, 2.0, 4.0], [0, 0, 0], [1, 0, 0]), (1.0, 0, 0.5)),                 # truncated: its final obs
    (([1.0, 2.0, 4.0], [1, 0, 0], [1, 0, 0]), (1.0, 0, 0.0)),                 # both: terminated wins
    (([1.0, 2.0, 4.0], [0, 0, 1], [0, 0, 0]), (1 + 0.5 * 2 + 0.25 * 4, 2, 0.0)),
])
def test_n_step_transition_by_hand(case, expected):
    out = rb.n_step_transition(_seq(*case), 0.5)
    ret, step, discount = expected
    np.testing.assert_allclose(float(out.reward[0]), ret, rtol=1e-6)
    assert float(out.next_obs[0, 0]) == 10.0 + step
    np.testing.assert_allclose(float(out.discount[0]), discount, rtol=1e-6)
    assert float(out.terminated[0]) == case[1][step] and float(out.truncated[0]) == case[2][step]


def test_one_step_run_is_the_one_step_target():
    out = rb.n_step_transition(_seq([3.0], [0], [0]), 0.9)
    np.testing.assert_allclose((float(out.reward[0]), float(out.discount[0])), (3.0, 0.9), rtol=1e-6)


def test_sampled_runs_are_successive_steps_of_one_env_across_the_wrap():
    """4 envs x 13 steps into a ring of 30 rows (not a multiple of 4): each run of 3 is env e at t, t+1, t+2."""
    num_envs, n = 4, 3
    example = rb.Transition(jnp.zeros(2), jnp.zeros(1), jnp.float32(0), jnp.zeros(2), jnp.float32(0),
                            jnp.float32(0))
    buf = rb.init(30, example)
    for t in range(13):
        e = jnp.arange(num_envs, dtype=jnp.float32)
        obs = jnp.stack([e, jnp.full(num_envs, float(t))], axis=1)  # (env, time)
        z = jnp.zeros(num_envs)
        buf = rb.add(buf, rb.Transition(obs, z[:, None], z, obs, z, z))
    seq = rb.sample_sequences(buf, jax.random.PRNGKey(0), 512, n, num_envs)
    env, time = np.asarray(seq.obs[..., 0]), np.asarray(seq.obs[..., 1])
    assert (env == env[:, :1]).all()  # one env per run
    np.testing.assert_array_equal(time - time[:, :1], np.broadcast_to(np.arange(n), time.shape))
    # the 30 rows hold steps 6..12 (wholly or partly); a run starts no later than step 12 - (n - 1) = 10
    assert time.min() >= 5 and time[:, 0].max() == 10 and time[:, -1].max() == 12
    assert len({(int(a), int(b)) for a, b in zip(env[:, 0], time[:, 0])}) > 20  # starts are spread


@pytest.mark.parametrize("algo", [td3, sac])
def test_n_step_batch_discount_reaches_the_critic_target(algo):
    """A batch with `discount` set bootstraps with it: the target equals the one-step target whose gamma
    is that discount (TD3 without smoothing noise, so both targets are deterministic)."""
    extra = dict(target_noise=0.0) if algo is td3 else {}
    config = algo.Config(hidden_sizes=(8,), gamma=0.9, **extra)
    state = algo.init(jax.random.PRNGKey(0), config, 3, 2)
    obs = jax.random.normal(jax.random.PRNGKey(1), (5, 3))
    batch = rb.Transition(obs, jnp.zeros((5, 2)), obs[:, 0], obs, jnp.zeros(5), jnp.zeros(5))
    target = algo.critic_target if algo is td3 else algo.soft_td_target
    with_discount = target(state, batch._replace(discount=jnp.full(5, 0.9 ** 3)), jax.random.PRNGKey(2), config)
    one_step = target(state, batch, jax.random.PRNGKey(2), config.replace(gamma=0.9 ** 3))
    np.testing.assert_allclose(np.asarray(with_discount), np.asarray(one_step), rtol=1e-5)


def test_n_step_needs_the_warm_up_to_cover_its_runs_and_is_validated():
    tc = OffPolicyTrainConfig(total_env_steps=6000, num_envs=4, batch_size=8, buffer_size=1000, learning_starts=12,
                     eval_every=1000)
    check_n_step_fits(td3.Config(n_step=3), tc)  # 12 > 2 * 4
    with pytest.raises(ValueError, match=r"learning_starts=12 must be > \(n_step - 1\) \* num_envs = 12"):
        check_n_step_fits(td3.Config(n_step=4), tc)
    with pytest.raises(ValueError, match="n_step=0 is not allowed"):
        sac.Config(n_step=0).validate()


def test_per_env_noise_spreads_the_std_over_the_envs():
    config = td3.Config(per_env_noise=True, exploration_noise=0.4, exploration_noise_min=0.0)
    np.testing.assert_allclose(np.asarray(td3.exploration_std(config, jnp.zeros((5, 3))))[:, 0],
                               [0.0, 0.1, 0.2, 0.3, 0.4], atol=1e-7)
    state = td3.init(jax.random.PRNGKey(0), config, 3, 2)
    obs = jnp.zeros((5, 3))
    noisy = td3.act(state.actor_params, obs, jax.random.PRNGKey(1), config, False)
    mean = td3.act(state.actor_params, obs, None, config, True)
    assert float(jnp.abs(noisy[0] - mean[0]).max()) == 0.0 and float(jnp.abs(noisy[4] - mean[4]).max()) > 0
    assert td3.exploration_std(td3.Config(), obs) == 0.1  # off: one std for all
    with pytest.raises(ValueError, match="exploration_noise_min=0.5 is invalid with per_env_noise"):
        config.replace(exploration_noise_min=0.5).validate()
