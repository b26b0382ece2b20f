"""Config validation shared by the agents: each bad value named with what is allowed."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import numpy as np

Rules = dict[str, tuple[Callable[[np.ndarray], Any], str]]


def is_int(x: Any) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


def is_sizes(sizes: Any) -> bool:
    """A non-empty tuple of positive ints (hidden layer sizes)."""
    return isinstance(sizes, tuple) and len(sizes) > 0 and all(is_int(s) and s > 0 for s in sizes)


def check_numeric(config: Any, rules: Rules) -> None:
    """Raise ValueError for the first field of `rules` whose concrete value is non-finite or breaks its rule.

    Traced (e.g. vmapped) values are skipped; a concrete array (a sweep) must hold in every entry.
    """
    for name, (ok, allowed) in rules.items():
        value = getattr(config, name)
        if isinstance(value, jax.core.Tracer):
            continue
        x = np.asarray(value)
        if not (np.issubdtype(x.dtype, np.number) and np.all(np.isfinite(x)) and np.all(ok(x))):
            raise ValueError(f"Config.{name}={value!r} is invalid: must be {allowed}")


def check_support(config: Any) -> None:
    """`num_atoms` is 0 (scalar critics) or an int >= 2 (a categorical support), which needs
    `v_max > v_min`, checked where both are concrete."""
    atoms = config.num_atoms
    if not (is_int(atoms) and (atoms == 0 or atoms >= 2)):
        raise ValueError(f"Config.num_atoms={atoms!r} is not allowed: must be 0 (scalar critics) or an int >= 2")
    if not atoms or any(isinstance(v, jax.core.Tracer) for v in (config.v_min, config.v_max)):
        return
    if not np.all(np.asarray(config.v_max) > np.asarray(config.v_min)):
        raise ValueError(f"Config.v_max={config.v_max!r} is invalid: must be > v_min={config.v_min!r}")


def check_networks(config: Any) -> None:
    """`hidden_sizes` (and `critic_hidden_sizes`, None for the same) are non-empty tuples of positive ints;
    `layer_norm` is a bool."""
    if not is_sizes(config.hidden_sizes):
        raise ValueError(f"Config.hidden_sizes={config.hidden_sizes!r} is not allowed: must be a non-empty tuple "
                         "of positive ints")
    critic = config.critic_hidden_sizes
    if critic is not None and not is_sizes(critic):
        raise ValueError(f"Config.critic_hidden_sizes={critic!r} is not allowed: must be None (hidden_sizes) or a "
                         "non-empty tuple of positive ints")
    if not isinstance(config.layer_norm, bool):
        raise ValueError(f"Config.layer_norm={config.layer_norm!r} is not allowed: must be a bool")


def check_n_step(config: Any) -> None:
    """`n_step` is an int >= 1 (1: one-step targets)."""
    if not (is_int(config.n_step) and config.n_step >= 1):
        raise ValueError(f"Config.n_step={config.n_step!r} is not allowed: must be an int >= 1")
