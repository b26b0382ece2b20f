"""The environment contract: `EnvState`, the `Env` protocol, and the one registry of envs by name.

An environment is an object with pure functions over one `EnvState` (add batch axes with
`jax.vmap`):

    reset(key, perturbation=None)                 -> EnvState
    reset_to(qpos, qvel, perturbation=None, ...)  -> EnvState   (start from a given physics state)
    step(state, action [action_size])             -> EnvState
    observation_size, action_size                 ints
    max_episode_steps                             int or None (the time limit that sets `truncated`)

`make_env(name, **options)` builds a registered environment; adding one is a module plus one
`register_env` line below. `terminated` and `truncated` are separate leaves of the state, so a
learner bootstraps through a time limit and not through a fall.
"""

from __future__ import annotations

import functools
import importlib
import inspect
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import jax
from flax import struct

from jaxrl_cc.envs.perturb import Perturbation


@struct.dataclass
class EnvState:
    """State of one environment (add leading axes with `jax.vmap`).

    data:        the env's physics state (`mjx.Data` for the MuJoCo tasks, a position for PointMass).
    obs:         [observation_size] observation the agent sees (noise included).
    reward:      [] float32 reward of the last step.
    terminated:  [] float32 in {0, 1}: the task ended (a fall, or a non-finite physics state).
    truncated:   [] float32 in {0, 1}: the step counter reached `max_episode_steps`.
    step_count:  [] int32 steps taken in this episode.
    info:        dict of [] float32, the env's own terms; every env has `info["nonfinite"]`.
    perturbation: the `Perturbation` this environment runs under (None: nominal).
    rng:         key for observation/action noise, split on every step.
    """

    data: Any
    obs: jax.Array
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    step_count: jax.Array
    info: dict[str, jax.Array]
    perturbation: Perturbation | None
    rng: jax.Array


@runtime_checkable
class Env(Protocol):
    """What the training loops, the evaluator, the study and the renderer use of an environment."""

    observation_size: int
    action_size: int
    max_episode_steps: int | None

    def reset(self, key: jax.Array, perturbation: Perturbation | None = None) -> EnvState: ...

    def reset_to(self, qpos: jax.Array, qvel: jax.Array, perturbation: Perturbation | None = None,
                 rng: jax.Array | None = None, obs_key: jax.Array | None = None) -> EnvState: ...

    def step(self, state: EnvState, action: jax.Array) -> EnvState: ...


# name -> "module:Class" (imported on first use, so PointMass never loads MuJoCo)
_REGISTRY: dict[str, str | Callable[..., Env]] = {}


def register_env(name: str, factory: str | Callable[..., Env]) -> None:
    """Make `make_env(name, **options)` build `factory(**options)`; `factory` may be "module:attribute"."""
    if name in _REGISTRY and _REGISTRY[name] != factory:
        raise ValueError(f"env {name!r} is already registered as {_REGISTRY[name]!r}")
    _REGISTRY[name] = factory


def env_names() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def env_factory(name: str) -> Callable[..., Env]:
    """The constructor registered as `name`; a ValueError naming the allowed names otherwise."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown env {name!r}; allowed: {', '.join(_REGISTRY)}")
    factory = _REGISTRY[name]
    if isinstance(factory, str):
        module, attribute = factory.split(":")
        factory = getattr(importlib.import_module(module), attribute)
    return factory


def env_accepts(name: str, option: str) -> bool:
    """Whether the env registered as `name` takes the keyword option `option`."""
    return option in inspect.signature(env_factory(name)).parameters


def default_impl(name: str) -> str:
    """The physics implementation the env registered as `name` runs by default, its option `impl`'s default:
    the one that conforms to MuJoCo for that task ("jax" for an env without the option, as PointMass)."""
    parameter = inspect.signature(env_factory(name)).parameters.get("impl")
    return "jax" if parameter is None else parameter.default


@functools.lru_cache(maxsize=None)
def _cached(name: str, options: tuple[tuple[str, Any], ...]) -> Env:
    return env_factory(name)(**dict(options))


def make_env(name: str, **options: Any) -> Env:
    """The env registered as `name`, built with `options` (its constructor's keyword options).

    One instance per name, options and process: envs are never mutated, and jitted functions that
    take an env as a static argument (`render.run_episode`) then compile once. Unknown options are
    refused with the allowed ones named.
    """
    signature = inspect.signature(env_factory(name))
    unknown = sorted(set(options) - set(signature.parameters))
    if unknown:
        raise ValueError(f"make_env({name!r}): unknown option(s) {', '.join(unknown)}; "
                         f"allowed: {', '.join(signature.parameters)}")
    bound = signature.bind(**options)
    bound.apply_defaults()  # an option left out and one given at its default are the same env
    hashable = {k: tuple(v) if isinstance(v, list) else v for k, v in bound.arguments.items()}  # e.g. ranges from JSON
    return _cached(name, tuple(sorted(hashable.items())))


register_env("walker2d", "jaxrl_cc.envs.walker2d:Walker2d")
register_env("hopper", "jaxrl_cc.envs.hopper:Hopper")
register_env("halfcheetah", "jaxrl_cc.envs.half_cheetah:HalfCheetah")
register_env("ant", "jaxrl_cc.envs.ant:Ant")
register_env("humanoid", "jaxrl_cc.envs.humanoid:Humanoid")
register_env("point_mass", "jaxrl_cc.envs.point_mass:PointMass")
