"""Adapter to Brax's `brax.envs.Env` interface, so Brax's reference trainers train on *these* envs.

    from jaxrl_cc.envs.brax_adapter import BraxWalker2d
    from brax.training.agents.sac import train as brax_sac
    brax_sac.train(environment=BraxWalker2d(), num_timesteps=..., episode_length=1000, ...)

`brax_env("hopper")` does that for any registered task. `BraxEnv(env)` wraps any env of the
`jaxrl_cc.envs.base.Env` contract; the wrapped env should run
without its own time limit (`max_episode_steps=None`): Brax's `EpisodeWrapper` (applied by its
trainers) counts steps and sets `info["truncation"]`, and `done` here is `terminated` alone. The
env's `info` terms (Walker2d's reward terms, ...) are exposed as Brax `metrics`.
"""

from __future__ import annotations

from typing import Any

import jax
from brax.envs.base import Env, State

from jaxrl_cc.envs.base import Env as OurEnv
from jaxrl_cc.envs.base import EnvState
from jaxrl_cc.envs.walker2d import Walker2d


class BraxEnv(Env):
    """`env` seen through `brax.envs.Env` (`reset(rng) -> State`, `step(state, a) -> State`)."""

    def __init__(self, env: OurEnv):
        if getattr(env, "max_episode_steps", None) is not None:
            raise ValueError("BraxEnv: build the env with max_episode_steps=None and pass episode_length to the "
                             "Brax trainer instead")
        self.env = env

    @staticmethod
    def _wrap(es: EnvState) -> State:
        return State(pipeline_state=es, obs=es.obs, reward=es.reward, done=es.terminated, metrics=dict(es.info), info={})

    def reset(self, rng: jax.Array) -> State:
        return self._wrap(self.env.reset(rng))

    def step(self, state: State, action: jax.Array) -> State:
        new = self._wrap(self.env.step(state.pipeline_state, action))
        # keep the keys Brax's wrappers added to metrics/info (e.g. the eval wrapper's "reward")
        return new.replace(metrics={**state.metrics, **new.metrics}, info=state.info)

    @property
    def observation_size(self) -> int:
        return self.env.observation_size

    @property
    def action_size(self) -> int:
        return self.env.action_size

    @property
    def backend(self) -> str:
        return "mjx"


class BraxWalker2d(BraxEnv):
    """`Walker2d(**kwargs)` (no time limit of its own) through `brax.envs.Env`."""

    def __init__(self, **kwargs: Any):
        if "max_episode_steps" in kwargs:
            raise ValueError("BraxWalker2d: pass episode_length to the Brax trainer instead of max_episode_steps")
        super().__init__(Walker2d(max_episode_steps=None, **kwargs))


def brax_env(name: str, **options: Any) -> BraxEnv:
    """The registered env `name` (`jaxrl_cc.envs.make_env`: walker2d, hopper, halfcheetah, ant, ...) without
    a time limit of its own, through `brax.envs.Env`: `brax_env("hopper")` for Brax's trainers on our Hopper."""
    from jaxrl_cc.envs.base import env_accepts, make_env

    if "max_episode_steps" in options:
        raise ValueError(f"brax_env({name!r}): pass episode_length to the Brax trainer instead of max_episode_steps")
    if not env_accepts(name, "max_episode_steps"):
        raise ValueError(f"brax_env({name!r}): the env has no max_episode_steps option to turn its time limit off")
    return BraxEnv(make_env(name, max_episode_steps=None, **options))
