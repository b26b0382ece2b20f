"""The agent contract, as code: the `AgentModule` protocols and the one registry of algorithms.

An algorithm is a module of pure functions over typed pytrees:

    Config                                   flax.struct.dataclass; numeric hyperparameters are pytree
                                             leaves (vmappable), sizes and switches static; `validate()`
                                             raises a ValueError naming the field, its value and what is allowed
    init(key, config, obs_dim, act_dim)      -> State
    update(state, batch, key, config)        -> (State, metrics: dict[str, scalar])
    act(actor_params, obs, key, config, deterministic) -> action in [-1, 1]
    losses                                   importable on their own, `(params, state, batch, key, config)`

On-policy modules also give `Rollout` (the batch `update` takes), `sample`, `value` and
`check_batch_size` (`OnPolicyModule`). Whether an algorithm is on-policy is declared once, in its
registry entry. A new algorithm is one module plus one `register(Algorithm(...))` line below.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
from types import ModuleType
from typing import Any, Protocol, runtime_checkable

import jax


@runtime_checkable
class AgentConfig(Protocol):
    def validate(self) -> Any: ...

    def replace(self, **changes: Any) -> Any: ...


@runtime_checkable
class AgentModule(Protocol):
    """What `jaxrl_cc.training.train.make_train` uses of an off-policy algorithm module."""

    Config: type

    def init(self, key: jax.Array, config: Any, obs_dim: int, act_dim: int) -> Any: ...

    def update(self, state: Any, batch: Any, key: jax.Array, config: Any) -> tuple[Any, dict[str, jax.Array]]: ...

    def act(self, actor_params: Any, obs: jax.Array, key: jax.Array, config: Any, deterministic: bool) -> jax.Array: ...


@runtime_checkable
class OnPolicyModule(AgentModule, Protocol):
    """What `jaxrl_cc.training.train_onpolicy.make_train` uses besides `AgentModule`."""

    Rollout: type

    def sample(self, actor_params: Any, obs: jax.Array, key: jax.Array, config: Any) -> tuple[jax.Array, jax.Array]: ...

    def value(self, state: Any, obs: jax.Array, config: Any) -> jax.Array: ...

    def check_batch_size(self, num_samples: int, config: Any) -> None: ...


@dataclasses.dataclass(frozen=True)
class Algorithm:
    """One registry entry: `name`, the module implementing the contract, and how configs are made.

    module:      "package.module" of the implementation (imported on first use).
    on_policy:   trained by `jaxrl_cc.training.train_onpolicy` (rollouts) rather than `jaxrl_cc.training.train` (replay).
    config_factory: name of the module's function that makes this algorithm's Config from keyword
                 overrides (DDPG is `td3.ddpg_config`, TD3 with its three fixes off); "Config" by default.
    """

    name: str
    module_name: str
    on_policy: bool
    config_factory: str = "Config"

    @property
    def module(self) -> ModuleType:
        return _load(self.module_name, self.on_policy)

    def make_config(self, **overrides: Any) -> Any:
        """This algorithm's default Config with `overrides` applied (checked with `validate()`)."""
        return getattr(self.module, self.config_factory)(**overrides).validate()


@functools.lru_cache(maxsize=None)
def _load(module_name: str, on_policy: bool) -> ModuleType:
    """The module `module_name`, checked once against the protocol of its loop."""
    module = importlib.import_module(module_name)
    protocol = OnPolicyModule if on_policy else AgentModule
    if not isinstance(module, protocol):
        raise TypeError(f"{module_name} does not implement {protocol.__name__} (jaxrl_cc.algos.base)")
    return module


_REGISTRY: dict[str, Algorithm] = {}


def register(algorithm: Algorithm) -> Algorithm:
    if algorithm.name in _REGISTRY and _REGISTRY[algorithm.name] != algorithm:
        raise ValueError(f"algorithm {algorithm.name!r} is already registered")
    _REGISTRY[algorithm.name] = algorithm
    return algorithm


def get(name: str) -> Algorithm:
    """The registered algorithm `name`; a ValueError naming the allowed names otherwise."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown algo {name!r}; allowed: {', '.join(_REGISTRY)}")
    return _REGISTRY[name]


def names(on_policy: bool | None = None) -> tuple[str, ...]:
    """Registered names, in registration order (only the on- or off-policy ones if asked)."""
    return tuple(n for n, a in _REGISTRY.items() if on_policy is None or a.on_policy == on_policy)


def is_on_policy(config: Any) -> bool:
    """Whether the algorithm whose `Config` type `config` has learns on-policy (the registry's `on_policy`)."""
    return any(a.on_policy for a in _REGISTRY.values() if type(config) is a.module.Config)


def module_of_config(config: Any) -> ModuleType:
    """The algorithm module whose `Config` type `config` has (TD3 and DDPG share one)."""
    for algorithm in _REGISTRY.values():
        module = algorithm.module
        if type(config) is module.Config:
            return module
    raise TypeError(f"no registered algorithm has a config of type {type(config).__qualname__}")


def act_deterministic(algo: Any, config: Any, actor_params: Any, obs: jax.Array) -> jax.Array:
    """`algo`'s deterministic action `[..., act_dim]` for `obs [..., obs_dim]` (its `act` with
    `deterministic=True`, whose key is unused): what every evaluation and exported policy plays."""
    return algo.act(actor_params, obs, jax.random.PRNGKey(0), config, True)


def deterministic_act(config: Any, actor_params: Any, obs: jax.Array) -> jax.Array:
    """`act_deterministic` of the algorithm whose `Config` type `config` has (a top-level function of
    arrays and a config, for `jax.tree_util.Partial`)."""
    return act_deterministic(module_of_config(config), config, actor_params, obs)


register(Algorithm("sac", "jaxrl_cc.algos.sac", on_policy=False))
register(Algorithm("td3", "jaxrl_cc.algos.td3", on_policy=False))
register(Algorithm("ddpg", "jaxrl_cc.algos.td3", on_policy=False, config_factory="ddpg_config"))
register(Algorithm("ppo", "jaxrl_cc.algos.ppo", on_policy=True))
register(Algorithm("a2c", "jaxrl_cc.algos.ppo", on_policy=True, config_factory="a2c_config"))
