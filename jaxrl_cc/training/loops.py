"""What the off-policy (`jaxrl_cc.training.train`) and on-policy (`jaxrl_cc.training.train_onpolicy`) loops share.

Both loops are `make_train(algo, env) -> Trainer` with pure functions `init`, `warmup`,
`run_chunk`, `evaluate`, `train`; this module holds the pieces written once: the train configs'
field check, the per-step and per-chunk training metrics and health checks, the deterministic evaluation, and the
composition of a whole run into one function of a key (`compose_train`).
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxrl_cc.envs import _mjx
from jaxrl_cc.training import inloop_eval
from jaxrl_cc.algos.base import act_deterministic
from jaxrl_cc.training.evaluate import EvalResult, evaluate

# metrics that are not averaged over a chunk: episode returns (NaN where no episode ended) and a count
EPISODE_RETURN, NONFINITE = "train_episode_return", "nonfinite_env_steps"


def check_positive_ints(config: Any) -> None:
    """Every field of a train config must be a positive int (sizes and schedule are static), or a bool
    where it is declared one."""
    hints, name = typing.get_type_hints(type(config)), type(config).__name__
    for f in dataclasses.fields(config):
        v = getattr(config, f.name)
        if hints[f.name] is bool:
            if not isinstance(v, bool):
                raise ValueError(f"{name}.{f.name} must be True or False, got {v!r}")
            continue
        if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
            raise ValueError(f"{name}.{f.name} must be a positive int, got {v!r}")


@struct.dataclass(kw_only=True)
class Schedule:
    """What both loops' train configs share: how long and how wide a run is, and how it is evaluated.

    All fields are static (they set shapes and loop lengths) and keyword-only. A subclass adds its
    own sizes and says how many transitions one iteration of its loop collects (`steps_per_iter`)
    and how many iterations come before the first evaluation period (`warmup_iters`)."""

    total_env_steps: int = struct.field(pytree_node=False, default=1_000_000)
    """environment transitions per seed (rounded down to whole evaluation periods)"""
    num_envs: int = struct.field(pytree_node=False, default=128)
    """parallel training environments per seed"""
    eval_every: int = struct.field(pytree_node=False, default=50_000)
    """environment transitions between deterministic evaluations (rounded down to whole iterations)"""
    num_eval_episodes: int = struct.field(pytree_node=False, default=10)
    eval_steps: int = struct.field(pytree_node=False, default=1000)
    """maximum steps of each evaluation episode"""
    eval_in_loop: bool = struct.field(pytree_node=False, default=False)
    """step the evaluation episodes inside the training chunks (`jaxrl_cc.training.inloop_eval`) instead of
    after them: no pause for evaluating; each result comes out `eval_cohorts` chunks after its parameters"""

    @property
    def steps_per_iter(self) -> int:
        return self.num_envs

    @property
    def warmup_iters(self) -> int:
        return 0

    @property
    def iters_per_eval(self) -> int:
        return max(1, self.eval_every // self.steps_per_iter)

    @property
    def env_steps_per_chunk(self) -> int:
        """Steps of each environment in one evaluation period."""
        return self.iters_per_eval * self.steps_per_iter // self.num_envs

    @property
    def eval_cohorts(self) -> int:
        """In-loop evaluation: cohorts of episodes in flight (`jaxrl_cc.training.inloop_eval.num_cohorts`)."""
        return max(1, -(-self.eval_steps // self.env_steps_per_chunk))

    @property
    def num_evals(self) -> int:
        left = self.total_env_steps - self.warmup_iters * self.steps_per_iter
        return max(1, left // (self.iters_per_eval * self.steps_per_iter))


def nanmean(x: jax.Array) -> jax.Array:
    """Mean of the finite entries of `x` (NaN if none): e.g. returns of the episodes that ended."""
    ok = jnp.isfinite(x)
    return jnp.where(ok.any(), jnp.sum(jnp.where(ok, x, 0.0)) / jnp.maximum(ok.sum(), 1), jnp.nan)


def episode_metrics(episode_done: jax.Array, last_return: jax.Array, nonfinite: jax.Array, obs: jax.Array,
                    reward: jax.Array) -> dict[str, jax.Array]:
    """One iteration's episode statistics (leaves `[B]` or `[T, B]`; `obs` `[..., obs_dim]`): the mean
    return of the episodes that ended (NaN if none), the number of steps that hit a non-finite physics
    state (the env's guard ended those episodes), and the non-finite entries of the observations and
    rewards the env returned (`nonfinite_obs`, `nonfinite_reward`: never any from a guarded env)."""
    return {EPISODE_RETURN: nanmean(jnp.where(episode_done > 0, last_return, jnp.nan)), NONFINITE: jnp.sum(nonfinite),
            "nonfinite_obs": jnp.sum(~jnp.isfinite(obs)), "nonfinite_reward": jnp.sum(~jnp.isfinite(reward))}


def agent_health(agent: Any) -> dict[str, jax.Array]:
    """`nonfinite_agent.FIELD`: the non-finite entries of each field of the agent's state (parameters,
    targets, optimizer states, temperature) after an iteration's update; a NaN gradient shows up
    here, in the parameters it updated."""
    out = {}
    for f in dataclasses.fields(agent):
        leaves = [x for x in jax.tree.leaves(getattr(agent, f.name)) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.inexact)]
        if leaves:
            out[f"nonfinite_agent.{f.name}"] = sum(jnp.sum(~jnp.isfinite(x)) for x in leaves)
    return out


def chunk_metrics(metrics: dict[str, jax.Array]) -> dict[str, jax.Array]:
    """Per-iteration metrics `[num_iters]` of a chunk reduced to scalars: means, except the episode
    return (mean over the iterations where an episode ended), the non-finite physics steps (a sum)
    and the health checks (`nonfinite_obs`, `nonfinite_reward`, `nonfinite_agent.FIELD`: the first
    iteration, counting from 1, in which one failed; 0 if none did)."""
    out = {k: jnp.mean(v) for k, v in metrics.items() if k != EPISODE_RETURN and not k.startswith("nonfinite_")}
    out[EPISODE_RETURN] = nanmean(metrics[EPISODE_RETURN])
    out[NONFINITE] = jnp.sum(metrics[NONFINITE])
    for k, v in metrics.items():  # a health check: the first iteration (1-based) that failed it, 0 if none
        if k.startswith("nonfinite_") and k != NONFINITE:
            out[k] = jnp.where(jnp.any(v > 0), jnp.argmax(v > 0) + 1, 0).astype(jnp.int32)
    return out


def make_evaluate(algo: Any, env: Any) -> Callable[..., EvalResult]:
    """`evaluate(ts, key, config, tc) -> EvalResult`: the deterministic policy of `ts.agent` on
    `tc.num_eval_episodes` fresh episodes of at most `tc.eval_steps` steps (separate envs)."""

    def evaluate_policy(ts: Any, key: jax.Array, config: Any, tc: Any) -> EvalResult:
        policy = functools.partial(act_deterministic, algo, config)
        # early exit: a while loop, whose batched stop test under the programs' vmap selects the whole state,
        # MuJoCo Warp's shared contact buffers included, which Warp's Data cannot carry; a fixed-length scan
        # gives the same results
        early_exit = not _mjx.holds_vmap_leaf(ts.env_state)
        return evaluate(env, policy, ts.agent.actor_params, key, tc.num_eval_episodes, tc.eval_steps,
                        early_exit=early_exit)

    return evaluate_policy


def begin_chunk_evaluation(ts: Any, algo: Any, wrapped: Any, config: Any, key: jax.Array | None
                           ) -> tuple[Any, Callable | None]:
    """With in-loop evaluation (`ts.evaluation` set), begin this chunk's cohort of episodes from
    `key` with a snapshot of `ts.agent.actor_params`; returns the state and the deterministic
    `act(params, obs)` the chunk steps them with (None without in-loop evaluation)."""
    if ts.evaluation is None:
        return ts, None
    ts = ts.replace(evaluation=inloop_eval.start(ts.evaluation, wrapped, ts.agent.actor_params, key, ts.env_steps,
                                                 ts.env_state))

    return ts, functools.partial(act_deterministic, algo, config)


def end_chunk_evaluation(ts: Any, metrics: dict, tc: Any) -> dict:
    """The chunk's metrics, with the in-loop evaluation that completed in it (if any)."""
    if ts.evaluation is not None:
        metrics.update(inloop_eval.result(ts.evaluation, tc.eval_steps))
    return metrics


def compose_train(init: Callable, warmup: Callable, run_chunk: Callable, evaluate_policy: Callable) -> Callable:
    """`train(key, config, tc) -> (TrainState, metrics [num_evals])`: init, warm-up, then `num_evals`
    chunks each followed by an evaluation (or evaluating inside, `tc.eval_in_loop`), all in one
    `lax.scan` (so `jax.vmap(train)` trains seeds)."""

    def train(key: jax.Array, config: Any, tc: Any) -> tuple[Any, dict]:
        k_init, k_eval = jax.random.split(key)
        ts = warmup(init(k_init, config, tc), config, tc)

        def body(ts, k):
            ts, metrics = run_chunk(ts, config, tc, tc.iters_per_eval, k)
            if not tc.eval_in_loop:  # in the loop, the chunk's metrics hold its evaluation
                result = evaluate_policy(ts, k, config, tc)
                metrics["eval_return"] = jnp.mean(result.returns)
            metrics["env_steps"] = ts.env_steps
            return ts, metrics

        return jax.lax.scan(body, ts, jax.random.split(k_eval, tc.num_evals))

    return train


# ------------------------------------------------------------------ the non-finite guard
class NonFiniteError(FloatingPointError):
    """A loss, metric or state became NaN/inf; the message names the step and the component."""


def _health_problem(name: str) -> str:
    """What a `nonfinite_*` count of the chunk's health checks names (jaxrl_cc.training.loops)."""
    return {"nonfinite_obs": "observations", "nonfinite_reward": "rewards"}.get(name, name.removeprefix("nonfinite_"))


def check_finite(metrics: dict[str, np.ndarray], env_steps: int, labels: list[str], steps_per_iter: int = 0,
                 num_iters: int = 0) -> None:
    """Raise `NonFiniteError` naming the component, the env step and the programs where something is NaN/inf.

    First the health checks (`nonfinite_obs`, `nonfinite_reward`, `nonfinite_agent.FIELD`: the first
    iteration of the chunk that failed each, `jaxrl_cc.training.loops.chunk_metrics`): the earliest one is
    named, with the env step it happened at (from `steps_per_iter` and the chunk's `num_iters`), and
    the others it spread to. `nonfinite_env_steps` counts physics blow-ups the env's guard already
    ended, and is only reported. Then every metric; NaN is allowed where it means "nothing yet": no
    training episode ended in the period, or an in-loop evaluation has no result yet (`eval_valid` 0)."""
    checks = [n for n in metrics if n.startswith("nonfinite_") and n != "nonfinite_env_steps"]
    failed = [n for n in checks if (np.asarray(metrics[n]) > 0).any()]
    if failed:
        def first_iter(n):
            v = np.asarray(metrics[n]).reshape(-1)
            return int(v[v > 0].min())

        # the likely cause first: the earliest, then what the env returned, then parameters, then the rest
        failed.sort(key=lambda n: (first_iter(n), n not in ("nonfinite_obs", "nonfinite_reward"),
                                   not n.endswith("params"), n))
        first, it = failed[0], first_iter(failed[0])
        which = [labels[i] for i in np.flatnonzero(np.asarray(metrics[first]).reshape(-1) == it)]
        at = env_steps - (num_iters - it) * steps_per_iter if num_iters else env_steps
        also = f"; it spread to {', '.join(_health_problem(n) for n in failed[1:])}" if failed[1:] else ""
        raise NonFiniteError(f"non-finite {_health_problem(first)} at env step {at} in {', '.join(which)}{also}")
    pending = np.asarray(metrics.get("eval_valid", 1.0)) <= 0
    for name, value in metrics.items():
        if name in ("train_episode_return", "eval_return_std"):
            continue  # NaN means "no episode finished in this period"
        bad = ~np.isfinite(np.asarray(value, np.float64))
        if name in ("eval_return", "eval_length"):
            bad &= ~pending
        if bad.any():
            which = [labels[i] for i in np.flatnonzero(bad.reshape(-1))]
            raise NonFiniteError(f"non-finite {name} at env step {env_steps} in {', '.join(which)}")
