"""Faults injected into a training run and caught: NaN in the observations, rewards, parameters and
gradients is reported with its env step and component (extreme and non-finite actions: tests/test_env.py).
The training checks are the ones the runner applies after each chunk
(`loops.check_finite` on the chunk's metrics), on PointMass."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxrl_cc.runs import runner
from jaxrl_cc.training import loops
from jaxrl_cc.algos import sac
from jaxrl_cc.envs.point_mass import PointMass
from jaxrl_cc.training.train import OffPolicyTrainConfig, make_train

TC = OffPolicyTrainConfig(total_env_steps=64 + 2 * 32, num_envs=4, updates_per_step=1, batch_size=16, buffer_size=256,
                 learning_starts=64, eval_every=32, num_eval_episodes=1, eval_steps=5)
CONFIG = sac.Config(hidden_sizes=(8,))
LABELS = ["seed=0"]


class Poisoned(PointMass):
    """PointMass whose `field` ("obs" or "reward") turns NaN once the episode has taken 5 steps."""

    def __init__(self, field: str):
        super().__init__()
        self.field = field

    def step(self, state, action):
        out = super().step(state, action)
        bad = out.step_count > 5
        if self.field == "obs":
            return out.replace(obs=jnp.where(bad, jnp.nan, out.obs))
        return out.replace(reward=jnp.where(bad, jnp.nan, out.reward))


def _first_chunk(env, algo=sac):
    """The metrics of the first chunk after the warm-up (program axis added) and the env steps at its end."""
    trainer = make_train(algo, env)
    ts = trainer.warmup(trainer.init(jax.random.PRNGKey(0), CONFIG, TC), CONFIG, TC)
    ts, metrics = jax.jit(lambda ts: trainer.run_chunk(ts, CONFIG, TC, TC.iters_per_eval))(ts)
    return {k: np.asarray(v)[None] for k, v in jax.device_get(metrics).items()}, int(ts.env_steps)


@pytest.mark.parametrize("field, component", [("obs", "observations"), ("reward", "rewards")])
def test_nan_from_the_env_is_named(field, component):
    metrics, env_steps = _first_chunk(Poisoned(field))
    with pytest.raises(loops.NonFiniteError, match=rf"non-finite {component} at env step 68 in seed=0; it spread to "):
        loops.check_finite(metrics, env_steps, LABELS, TC.num_envs, TC.iters_per_eval)


class _PoisonedSac:
    """SAC whose update leaves NaN in the critic (`where="params"`) or in the actor's gradient step."""

    def __init__(self, where):
        self.where = where

    def __getattr__(self, name):
        return getattr(sac, name)

    def update(self, state, batch, key, config):
        new, metrics = sac.update(state, batch, key, config)
        if self.where == "params":
            bad = jax.tree.map(lambda x: x * jnp.nan, new.critic_params)
            return new.replace(critic_params=bad), metrics
        # a NaN gradient: the optimizer step applies it to the actor
        grads = jax.tree.map(lambda x: jnp.full_like(x, jnp.nan), new.actor_params)
        return new.replace(actor_params=jax.tree.map(lambda p, g: p - 1e-3 * g, new.actor_params, grads)), metrics


@pytest.mark.parametrize("where, component", [("params", "agent.critic_params"), ("grads", "agent.actor_params")])
def test_nan_in_parameters_or_gradients_is_named(where, component):
    metrics, env_steps = _first_chunk(PointMass(), _PoisonedSac(where))
    with pytest.raises(loops.NonFiniteError, match=rf"non-finite {component} at env step 68 in seed=0"):
        loops.check_finite(metrics, env_steps, LABELS, TC.num_envs, TC.iters_per_eval)


def test_a_healthy_chunk_passes_and_counts_nothing():
    metrics, env_steps = _first_chunk(PointMass())
    loops.check_finite(metrics, env_steps, LABELS)
    assert all(float(v.sum()) == 0 for k, v in metrics.items() if k.startswith("nonfinite_")), metrics
