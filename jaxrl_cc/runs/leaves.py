"""A pytree's leaves by name: the table a checkpoint records (path, shape, dtype) and the check against a target.

A checkpoint stores each leaf under its path in the pytree (`.ts.agent.critic_params...`);
`check_leaves` names the first leaf that is missing, extra, or of another shape or dtype, with both
values, before anything is read (`jaxrl_cc.runs.checkpoint`).
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np


class CheckpointError(RuntimeError):
    """A checkpoint is missing, incomplete, corrupt, or does not match the state it is restored into."""


def _name(entry: Any) -> str:
    for attr in ("name", "key", "idx"):
        if hasattr(entry, attr):
            return str(getattr(entry, attr))
    return str(entry)


def leaf_table(tree: Any) -> dict[str, tuple[tuple[int, ...], str]]:
    """{path: (shape, dtype)} of every leaf of `tree` (arrays or ShapeDtypeStructs), in tree order."""
    return {jax.tree_util.keystr(p): (tuple(int(d) for d in np.shape(x)), str(np.dtype(x.dtype)))
            for p, x in jax.tree_util.tree_flatten_with_path(tree)[0]}


def _nested(tree: Any, leaf: Any = lambda x: x) -> dict:
    """The leaves of `tree` in nested dicts keyed by their path's names (orbax's pytree checkpoint
    stores a leaf under the names joined by dots). Zero-size leaves are left out: orbax refuses them,
    they carry no data, and restore rebuilds them from the target."""
    out: dict = {}
    for path, x in jax.tree_util.tree_flatten_with_path(tree)[0]:
        if int(np.prod(np.shape(x))) == 0:
            continue
        node = out
        for entry in path[:-1]:
            node = node.setdefault(_name(entry), {})
        node[_name(path[-1])] = leaf(x)
    return out


def _pick(nested: dict, path: tuple) -> Any:
    for entry in path:
        nested = nested[_name(entry)]
    return nested


def check_leaves(saved: dict[str, Any], target: Any, where: str) -> None:
    """Raise `CheckpointError` naming the first leaf of `target` that `saved` ({path: (shape, dtype)})
    lacks or holds with another shape or dtype, or the first saved leaf the target lacks."""
    want = leaf_table(target)
    for path, (shape, dtype) in want.items():
        if path not in saved:
            raise CheckpointError(f"checkpoint at {where} has no leaf {path} (the target's {shape} {dtype}); "
                                  f"another algorithm, configuration or version of the state?")
        s_shape, s_dtype = tuple(saved[path][0]), str(saved[path][1])
        if s_shape != shape:
            raise CheckpointError(f"checkpoint leaf {path} has shape {s_shape} but the target expects {shape} "
                                  f"(another configuration?)")
        if s_dtype != dtype:
            raise CheckpointError(f"checkpoint leaf {path} has dtype {s_dtype} but the target expects {dtype}")
    extra = [p for p in saved if p not in want]
    if extra:
        raise CheckpointError(f"checkpoint at {where} has leaf {extra[0]} that the target lacks "
                              f"({len(extra)} in all); another algorithm, configuration or version of the state?")
