"""Off-policy training machinery shared by SAC and TD3/DDPG: device-side loop, vmappable over seeds.

`make_train(algo, env)` returns pure functions of `(state, algo_config, train_config)`:

    init(key, config, tc)                  -> OffPolicyTrainState           (agent, buffer, envs, key)
    warmup(ts, config, tc)                 -> OffPolicyTrainState           (random actions until learning_starts)
    run_chunk(ts, config, tc, num_iters)   -> (OffPolicyTrainState, metrics) (lax.scan of env step + updates)
    evaluate(ts, key, config, tc)          -> EvalResult            (deterministic, separate eval envs)
    train(key, config, tc)                 -> (OffPolicyTrainState, metrics) (everything above, one function)

Every function is a pure function of a key and configs, so `jax.vmap(train, in_axes=(0, None,
None))` trains independent seeds in one program (no gradients are shared: each seed has
its own parameters, optimizer states, buffer and environments), and `in_axes=(0, 0, None)`
sweeps a numeric hyperparameter of `config` as well. One iteration of the loop is one step
of `num_envs` environments (num_envs transitions into the buffer) followed by
`updates_per_step` gradient updates on minibatches of `batch_size`.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from jaxrl_cc.envs import _mjx
from jaxrl_cc.algos import buffer as rb
from jaxrl_cc.training import inloop_eval
from jaxrl_cc.envs.wrappers import AutoReset, AutoResetState
from jaxrl_cc.training.loops import (Schedule, agent_health, begin_chunk_evaluation, check_positive_ints, chunk_metrics,
                            compose_train, end_chunk_evaluation, episode_metrics, make_evaluate)


@struct.dataclass(kw_only=True)
class OffPolicyTrainConfig(Schedule):
    """Sizes and schedule of an off-policy run (all static and keyword-only; `Schedule` holds the
    length, width and evaluation fields). One iteration is one step of the `num_envs` envs."""

    updates_per_step: int = struct.field(pytree_node=False, default=16)
    """gradient updates after each vectorized env step (updates per transition = this / num_envs)"""
    batch_size: int = struct.field(pytree_node=False, default=256)
    buffer_size: int = struct.field(pytree_node=False, default=1_000_000)
    """replay capacity per seed, in transitions"""
    learning_starts: int = struct.field(pytree_node=False, default=10_000)
    """transitions collected with uniform random actions before the first update"""

    def validate(self) -> "OffPolicyTrainConfig":
        check_positive_ints(self)
        if self.batch_size > self.buffer_size:
            raise ValueError(f"OffPolicyTrainConfig.batch_size={self.batch_size} exceeds buffer_size={self.buffer_size}")
        if self.learning_starts < self.batch_size:
            raise ValueError(
                f"OffPolicyTrainConfig.learning_starts={self.learning_starts} must be >= batch_size={self.batch_size}"
            )
        if self.num_envs > self.buffer_size:
            raise ValueError(f"OffPolicyTrainConfig.num_envs={self.num_envs} exceeds buffer_size={self.buffer_size}")
        if self.learning_starts >= self.total_env_steps:
            raise ValueError(
                f"OffPolicyTrainConfig.learning_starts={self.learning_starts} must be < total_env_steps={self.total_env_steps}"
            )
        return self

    @property
    def warmup_iters(self) -> int:
        return -(-self.learning_starts // self.num_envs)


@struct.dataclass
class OffPolicyTrainState:
    agent: Any  # the algorithm's State
    buffer: rb.BufferState
    env_state: AutoResetState  # [num_envs]
    key: jax.Array
    env_steps: jax.Array  # int32 [] transitions collected (per seed)
    evaluation: Any = None  # inloop_eval.Cohorts with tc.eval_in_loop, else None


class Trainer(NamedTuple):
    init: Any
    warmup: Any
    run_chunk: Any
    evaluate: Any
    train: Any


def state_axes(ts: Any) -> Any:
    """vmap axes of a OffPolicyTrainState (off- or on-policy) over programs: 0 everywhere except `agent.step`.

    Every program takes the same number of updates, so the agent's update counter is one shared
    scalar. Keeping it unbatched keeps TD3's delayed actor update a real `lax.cond` under vmap
    (a batched predicate would turn it into a select that computes both branches).
    """
    axes = jax.tree.map(lambda _: 0, ts, is_leaf=_mjx.is_vmap_leaf)  # one axis for MuJoCo Warp's Data
    return axes.replace(agent=axes.agent.replace(step=None))


def example_transition(obs_dim: int, act_dim: int) -> rb.Transition:
    z = jnp.float32(0.0)
    return rb.Transition(jnp.zeros(obs_dim), jnp.zeros(act_dim), z, jnp.zeros(obs_dim), z, z)


def n_step_of(config: Any) -> int:
    """The config's `n_step` (static): an off-policy Config may have one; without it, one-step targets."""
    return getattr(config, "n_step", 1)


def check_n_step_fits(config: Any, tc: OffPolicyTrainConfig) -> None:
    """An n-step run needs n - 1 vectorized steps of the envs written before the first sample."""
    n = n_step_of(config)
    if n > 1 and tc.learning_starts <= (n - 1) * tc.num_envs:
        raise ValueError(f"OffPolicyTrainConfig.learning_starts={tc.learning_starts} must be > (n_step - 1) * num_envs = "
                         f"{(n - 1) * tc.num_envs} with n_step={n}")


def sample_batch(buf: rb.BufferState, key: jax.Array, config: Any, tc: OffPolicyTrainConfig) -> rb.Transition:
    """A minibatch `[batch_size]`: one-step transitions, or with `config.n_step` = n > 1 the n-step
    transitions of runs of n successive steps of one env (`buffer.n_step_transition`, discount in `gamma`)."""
    n = n_step_of(config)
    if n == 1:
        return rb.sample(buf, key, tc.batch_size)
    return rb.n_step_transition(rb.sample_sequences(buf, key, tc.batch_size, n, tc.num_envs), config.gamma)


def make_train(algo: ModuleType, env: Any, randomization: Any = None) -> Trainer:
    """Training functions for `algo` (a module with the contract of `jaxrl_cc.algos`) on `env`; with
    `randomization` (a `jaxrl_cc.envs.randomize.Sampler`), every training env draws its perturbation at every
    reset (domain randomization), while the evaluations stay nominal."""
    wrapped = AutoReset(env, randomization)
    obs_dim, act_dim = env.observation_size, env.action_size

    def env_step(ts: OffPolicyTrainState, action: jax.Array, eval_act: Any = None, eval_steps: int = 0
                 ) -> tuple[OffPolicyTrainState, rb.Transition]:
        if eval_act is None:
            es = jax.vmap(wrapped.step)(ts.env_state, action)
        else:  # the evaluation episodes ride along as extra rows of the same step
            c = ts.evaluation
            es, ev = inloop_eval.merged_step(wrapped.step, ts.env_state, action, c, inloop_eval.actions(c, eval_act))
            ts = ts.replace(evaluation=inloop_eval.record(c, ev, eval_steps))
        tr = rb.Transition(
            obs=ts.env_state.obs,
            action=action,
            reward=es.reward,
            next_obs=es.final_obs,  # the ended episode's last obs, never the next episode's first
            terminated=es.terminated,
            truncated=es.truncated,
        )
        ts = ts.replace(env_state=es, buffer=rb.add(ts.buffer, tr), env_steps=ts.env_steps + action.shape[0])
        return ts, es

    def init(key: jax.Array, config: Any, tc: OffPolicyTrainConfig) -> OffPolicyTrainState:
        check_n_step_fits(config, tc)
        k_agent, k_env, key = jax.random.split(key, 3)
        agent = algo.init(k_agent, config, obs_dim, act_dim)
        env_state = jax.vmap(wrapped.reset)(jax.random.split(k_env, tc.num_envs))
        buf = rb.init(tc.buffer_size, example_transition(obs_dim, act_dim))
        evaluation = (inloop_eval.init(wrapped, agent.actor_params, env_state, tc.eval_cohorts, tc.num_eval_episodes)
                      if tc.eval_in_loop else None)
        return OffPolicyTrainState(agent, buf, env_state, key, jnp.int32(0), evaluation)

    def warmup(ts: OffPolicyTrainState, config: Any, tc: OffPolicyTrainConfig) -> OffPolicyTrainState:
        def body(ts, _):
            key, k_act = jax.random.split(ts.key)
            action = jax.random.uniform(k_act, (tc.num_envs, act_dim), minval=-1.0, maxval=1.0)
            ts, _ = env_step(ts.replace(key=key), action)
            return ts, None

        ts, _ = jax.lax.scan(body, ts, None, length=tc.warmup_iters)
        return ts

    def run_chunk(ts: OffPolicyTrainState, config: Any, tc: OffPolicyTrainConfig, num_iters: int,
                  eval_key: jax.Array | None = None) -> tuple[OffPolicyTrainState, dict]:
        ts, eval_act = begin_chunk_evaluation(ts, algo, wrapped, config, eval_key)  # jaxrl_cc.training.inloop_eval

        def update_body(carry, _):
            agent, key, buf = carry
            key, k_sample, k_update = jax.random.split(key, 3)
            batch = sample_batch(buf, k_sample, config, tc)
            agent, metrics = algo.update(agent, batch, k_update, config)
            return (agent, key, buf), metrics

        def body(ts, _):
            key, k_act, k_upd = jax.random.split(ts.key, 3)
            action = algo.act(ts.agent.actor_params, ts.env_state.obs, k_act, config, False)
            ts, es = env_step(ts.replace(key=key), action, eval_act, tc.eval_steps)
            (agent, _, _), metrics = jax.lax.scan(
                update_body, (ts.agent, k_upd, ts.buffer), None, length=tc.updates_per_step
            )
            metrics = {**jax.tree.map(jnp.mean, metrics),
                       **episode_metrics(es.episode_done, es.last_return, es.nonfinite, es.obs, es.reward),
                       **agent_health(agent)}
            return ts.replace(agent=agent), metrics

        ts, metrics = jax.lax.scan(body, ts, None, length=num_iters)
        return ts, end_chunk_evaluation(ts, chunk_metrics(metrics), tc)

    evaluate_policy = make_evaluate(algo, env)
    train = compose_train(init, warmup, run_chunk, evaluate_policy)
    return Trainer(init, warmup, run_chunk, evaluate_policy, train)
