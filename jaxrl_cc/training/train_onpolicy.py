"""On-policy training machinery (PPO / A2C): device-side loop, vmappable over seeds and hyperparameters.

The on-policy analogue of `jaxrl_cc.training.train`. `make_train(algo, env)` returns pure functions:

    init(key, config, tc)                  -> OnPolicyTrainState             (agent, envs, key)
    warmup(ts, config, tc)                 -> OnPolicyTrainState             (identity: no warm-up on-policy)
    rollout(ts, config, tc)                -> (OnPolicyTrainState, Rollout, EpisodeStats)  (T steps x B envs)
    run_chunk(ts, config, tc, num_iters)   -> (OnPolicyTrainState, metrics)  (lax.scan of rollout + update)
    evaluate(ts, key, config, tc)          -> EvalResult             (deterministic, separate eval envs)
    train(key, config, tc)                 -> (OnPolicyTrainState, metrics)  (everything above, one function)

One iteration is a rollout of `rollout_length` steps of `num_envs` auto-resetting environments
with the current stochastic policy, then one `algo.update` on it (which computes GAE and runs
its epochs of minibatch steps). `jax.vmap(train, in_axes=(0, None, None))` trains independent
seeds; `in_axes=(0, 0, None)` also sweeps numeric fields of `config`.

The algorithm module implements `jaxrl_cc.algos.base.OnPolicyModule` (as `jaxrl_cc.algos.ppo`
does): `init`, `update`, `act`, `sample(actor_params, obs, key, config) -> (raw_action, log_prob)`,
`value(state, obs, config)`, `check_batch_size`, `Rollout`, and a State with `actor_params`
(everything `act` needs, observation statistics included). The environment receives clip(raw_action, -1, 1); the rollout keeps the raw action.

Nothing here names a device: with the environment axis B of `OnPolicyTrainState.env_state` sharded
over several devices (`jaxrl_cc.runs.sharding.Placement.envs`, `--shard-envs`), the same functions
run data-parallel, the minibatch means of `algo.update` becoming means over the global batch.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from jaxrl_cc.training import inloop_eval
from jaxrl_cc.envs.wrappers import AutoReset, AutoResetState
from jaxrl_cc.training.loops import (Schedule, agent_health, begin_chunk_evaluation, check_positive_ints, chunk_metrics,
                            compose_train, end_chunk_evaluation, episode_metrics, make_evaluate)


@struct.dataclass(kw_only=True)
class OnPolicyTrainConfig(Schedule):
    """Sizes and schedule of an on-policy run (all static and keyword-only; `Schedule` holds the
    length, width and evaluation fields). One iteration is a rollout of `rollout_length` steps of
    the `num_envs` envs (B) and one update; nothing is collected before learning."""

    total_env_steps: int = struct.field(pytree_node=False, default=50_000_000)
    num_envs: int = struct.field(pytree_node=False, default=2048)
    eval_every: int = struct.field(pytree_node=False, default=1_000_000)
    rollout_length: int = struct.field(pytree_node=False, default=20)
    """steps per environment per iteration (T); one update per T * B transitions"""

    def validate(self) -> OnPolicyTrainConfig:
        """Raise `ValueError` naming the field; return `self` if the schedule is consistent."""
        check_positive_ints(self)
        if self.eval_every < self.steps_per_iter:
            raise ValueError(
                f"OnPolicyTrainConfig.eval_every={self.eval_every} is less than one iteration, "
                f"num_envs * rollout_length = {self.steps_per_iter}"
            )
        if self.total_env_steps < self.iters_per_eval * self.steps_per_iter:
            raise ValueError(
                f"OnPolicyTrainConfig.total_env_steps={self.total_env_steps} is less than one evaluation period "
                f"({self.iters_per_eval} iterations of {self.steps_per_iter} transitions)"
            )
        return self

    @property
    def steps_per_iter(self) -> int:
        return self.num_envs * self.rollout_length


@struct.dataclass
class OnPolicyTrainState:
    agent: Any  # the algorithm's State
    env_state: AutoResetState  # [num_envs]
    key: jax.Array
    env_steps: jax.Array  # int32 [] transitions collected (per seed)
    evaluation: Any = None  # inloop_eval.Cohorts with tc.eval_in_loop, else None


class EpisodeStats(NamedTuple):
    """Per-step episode bookkeeping of a rollout, leaves `[T, B]`."""

    episode_done: jax.Array  # float32: the step ended an episode
    last_return: jax.Array  # return of the most recently finished episode (NaN before the first)
    nonfinite: jax.Array  # float32: the step hit a non-finite physics state
    obs: jax.Array  # [T, B, obs_dim] the observations the env returned (checked for NaN/inf)


class OnPolicyTrainer(NamedTuple):
    init: Any
    warmup: Any
    rollout: Any
    run_chunk: Any
    evaluate: Any
    train: Any


def make_train(algo: ModuleType, env: Any, randomization: Any = None) -> OnPolicyTrainer:
    """Training functions for the on-policy `algo` (see the module docstring) on `env`; with `randomization`
    (a `jaxrl_cc.envs.randomize.Sampler`), every training env draws its perturbation at every reset, while the
    evaluations stay nominal."""
    wrapped = AutoReset(env, randomization)
    obs_dim, act_dim = env.observation_size, env.action_size

    def init(key: jax.Array, config: Any, tc: OnPolicyTrainConfig) -> OnPolicyTrainState:
        tc.validate()
        algo.check_batch_size(tc.steps_per_iter, config)
        k_agent, k_env, key = jax.random.split(key, 3)
        agent = algo.init(k_agent, config, obs_dim, act_dim)
        env_state = jax.vmap(wrapped.reset)(jax.random.split(k_env, tc.num_envs))
        evaluation = (inloop_eval.init(wrapped, agent.actor_params, env_state, tc.eval_cohorts, tc.num_eval_episodes)
                      if tc.eval_in_loop else None)
        return OnPolicyTrainState(agent, env_state, key, jnp.int32(0), evaluation)

    def warmup(ts: OnPolicyTrainState, config: Any, tc: OnPolicyTrainConfig) -> OnPolicyTrainState:
        return ts

    def rollout(ts: OnPolicyTrainState, config: Any, tc: OnPolicyTrainConfig, eval_act: Any = None
                ) -> tuple[OnPolicyTrainState, Any, EpisodeStats]:
        """`rollout_length` steps of the stochastic policy in every environment, one `lax.scan`
        (with `eval_act`, the in-loop evaluation episodes step as extra rows: `jaxrl_cc.training.inloop_eval`)."""
        actor_params = ts.agent.actor_params

        def body(carry, _):
            env_state, evaluation, key = carry
            key, k_act = jax.random.split(key)
            obs = env_state.obs
            action, log_prob = algo.sample(actor_params, obs, k_act, config)
            value = algo.value(ts.agent, obs, config)
            clipped = jnp.clip(action, -1.0, 1.0)
            if eval_act is None:
                es = jax.vmap(wrapped.step)(env_state, clipped)
            else:
                es, ev = inloop_eval.merged_step(wrapped.step, env_state, clipped, evaluation,
                                                 inloop_eval.actions(evaluation, eval_act))
                evaluation = inloop_eval.record(evaluation, ev, tc.eval_steps)
            out = (obs, action, log_prob, value, es.reward, es.terminated, es.truncated, es.final_obs,
                   EpisodeStats(es.episode_done, es.last_return, es.nonfinite, es.obs))
            return (es, evaluation, key), out

        (env_state, evaluation, key), out = jax.lax.scan(body, (ts.env_state, ts.evaluation, ts.key), None,
                                                         length=tc.rollout_length)
        obs, action, log_prob, value, reward, terminated, truncated, final_obs, stats = out
        # V of the observation each step reached, before auto-reset: the truncation bootstrap.
        next_value = algo.value(ts.agent, final_obs, config)
        ro = algo.Rollout(obs, action, log_prob, value, next_value, reward, terminated, truncated)
        ts = ts.replace(env_state=env_state, evaluation=evaluation, key=key, env_steps=ts.env_steps + tc.steps_per_iter)
        return ts, ro, stats

    def run_chunk(ts: OnPolicyTrainState, config: Any, tc: OnPolicyTrainConfig, num_iters: int,
                  eval_key: jax.Array | None = None) -> tuple[OnPolicyTrainState, dict]:
        ts, eval_act = begin_chunk_evaluation(ts, algo, wrapped, config, eval_key)  # jaxrl_cc.training.inloop_eval

        def body(ts, _):
            key, k_update = jax.random.split(ts.key)
            ts, ro, stats = rollout(ts.replace(key=key), config, tc, eval_act)
            agent, metrics = algo.update(ts.agent, ro, k_update, config)
            metrics = {**metrics, **episode_metrics(stats.episode_done, stats.last_return, stats.nonfinite, stats.obs,
                                                        ro.reward), **agent_health(agent)}
            return ts.replace(agent=agent), metrics

        ts, metrics = jax.lax.scan(body, ts, None, length=num_iters)
        return ts, end_chunk_evaluation(ts, chunk_metrics(metrics), tc)

    evaluate_policy = make_evaluate(algo, env)
    train = compose_train(init, warmup, run_chunk, evaluate_policy)

    return OnPolicyTrainer(init, warmup, rollout, run_chunk, evaluate_policy, train)
