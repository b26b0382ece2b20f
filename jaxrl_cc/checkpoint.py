"""Orbax save/restore of the whole training state (params, optimizers, buffer, envs, keys, counters).

The checkpoint directory holds the state pytree (orbax `StandardCheckpointer`, written to a
temporary directory and renamed when complete, so a killed save never replaces a good one)
and a `meta.json` with the format version, package versions and the resolved configs.
"""

from __future__ import annotations

import json
import os
import shutil
from importlib import metadata
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

FORMAT_VERSION = 1
_PACKAGES = ("jaxrl_cc", "jax", "jaxlib", "mujoco", "mujoco-mjx", "flax", "optax", "orbax-checkpoint")


def package_versions() -> dict[str, str]:
    out = {}
    for name in _PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def device_label(device: Any = None) -> str:
    """`platform:device_kind` of `device` (default: jax's first device), as every record here names it."""
    device = jax.devices()[0] if device is None else device
    return f"{device.platform}:{device.device_kind}"


class CheckpointError(RuntimeError):
    """A checkpoint is missing, incomplete, corrupt, or does not match the state it is restored into."""


def _payload(leaves: list[Any]) -> dict[str, Any]:
    # orbax refuses zero-size arrays (MJX data has some, e.g. `act` for a model without
    # activations); they carry no data and are rebuilt from the target's shapes on restore.
    return {f"leaf_{i:05d}": x for i, x in enumerate(leaves) if x.size > 0}


def _paths(tree: Any) -> list[str]:
    return [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(tree)[0]]


def save(directory: str, state: Any, meta: dict[str, Any] | None = None) -> str:
    """Save `state` (any pytree of arrays) as `directory/{state/, meta.json}`, atomically.

    Everything is written to `directory.tmp` first; only a complete checkpoint replaces the
    previous one (kept as `directory.old` during the swap), so a run killed mid-save still
    leaves a usable checkpoint, which `restore` finds.
    """
    directory = os.path.abspath(directory)
    tmp, old = directory + ".tmp", directory + ".old"
    shutil.rmtree(tmp, ignore_errors=True)
    os.makedirs(tmp)
    leaves = [np.asarray(x) for x in jax.tree.leaves(jax.device_get(state))]
    with ocp.StandardCheckpointer() as ckptr:  # closed: no writer thread outlives the save
        ckptr.save(os.path.join(tmp, "state"), _payload(leaves), force=True)
        ckptr.wait_until_finished()
    info = {"format_version": FORMAT_VERSION, "packages": package_versions(), "num_leaves": len(leaves),
            "leaf_paths": _paths(state), "leaf_shapes": [list(x.shape) for x in leaves],
            "leaf_dtypes": [str(x.dtype) for x in leaves], **(meta or {})}
    with open(os.path.join(tmp, "meta.json"), "w") as f:
        json.dump(info, f, indent=2, default=str)
    if os.path.isdir(directory):
        shutil.rmtree(old, ignore_errors=True)
        os.replace(directory, old)
    os.replace(tmp, directory)
    shutil.rmtree(old, ignore_errors=True)
    return directory


def _usable(directory: str) -> str:
    """`directory`, or the previous checkpoint left by a save that was killed during its swap."""
    for d in (directory, directory + ".old"):
        if os.path.isfile(os.path.join(d, "meta.json")) and os.path.isdir(os.path.join(d, "state")):
            return d
    raise CheckpointError(f"no complete checkpoint at {directory} (expected state/ and meta.json)")


def restore(directory: str, target: Any) -> Any:
    """Restore the state saved by `save` into the structure, shapes and dtypes of `target`.

    A target of another configuration or architecture fails with the first leaf whose
    shape differs, naming both shapes; a missing or corrupt checkpoint with `CheckpointError`.
    """
    directory = _usable(os.path.abspath(directory))
    leaves, treedef = jax.tree.flatten(target)
    meta = load_meta(directory)
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint at {directory} has format_version {meta.get('format_version')!r}; "
                              f"this jaxrl_cc reads {FORMAT_VERSION}")
    saved, paths = meta.get("leaf_shapes", []), meta.get("leaf_paths", [])
    want, want_paths = [list(np.shape(x)) for x in leaves], _paths(target)
    if len(saved) != len(want):
        raise CheckpointError(f"checkpoint at {directory} holds {len(saved)} arrays but the target has {len(want)} "
                              f"(another algorithm or configuration?)")
    for i, (a, b) in enumerate(zip(saved, want)):
        if a != b:
            name = want_paths[i] if i < len(want_paths) else f"leaf {i}"
            raise CheckpointError(f"checkpoint leaf {name} has shape {tuple(a)} but the target expects {tuple(b)} "
                                  f"(saved as {paths[i] if i < len(paths) else '?'}; another configuration?)")
    abstract = _payload([jax.ShapeDtypeStruct(np.shape(x), x.dtype) for x in leaves])
    try:
        with ocp.StandardCheckpointer() as ckptr:
            restored = ckptr.restore(os.path.join(directory, "state"), abstract)
    except Exception as err:  # orbax raises many types from deep inside; report one clear error
        raise CheckpointError(f"checkpoint at {directory} could not be read ({type(err).__name__}: "
                              f"{str(err).splitlines()[0] if str(err) else ''}); it may be corrupt") from err
    out = [restored[f"leaf_{i:05d}"] if np.size(x) > 0 else np.zeros(np.shape(x), x.dtype)
           for i, x in enumerate(leaves)]
    return jax.tree.unflatten(treedef, out)


def save_train_state(directory: str, ts: Any, eval_key: Any, meta: dict[str, Any] | None = None) -> str:
    """A run's checkpoint: the whole TrainState and the key of the evaluation schedule."""
    return save(directory, {"ts": ts, "eval_key": eval_key}, meta)


def restore_train_state(directory: str, ts_template: Any) -> tuple[Any, Any]:
    """`(ts, eval_key)` saved by `save_train_state`, restored into the structure of `ts_template`."""
    key = jax.ShapeDtypeStruct((2,), np.uint32)
    out = restore(directory, {"ts": ts_template, "eval_key": key})
    return out["ts"], out["eval_key"]


def load_meta(directory: str) -> dict[str, Any]:
    path = os.path.join(_usable(os.path.abspath(directory)), "meta.json")
    try:
        with open(path) as f:
            return json.load(f)
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{path} is not valid JSON ({err}); the checkpoint may be corrupt") from err
