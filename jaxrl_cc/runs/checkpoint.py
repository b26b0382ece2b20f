"""Orbax save/restore of the whole training state (params, optimizers, buffer, envs, keys, counters).

A checkpoint directory is an orbax `CheckpointManager` root: one folder per saved step
(`DIR/<step>/state`, the state as orbax's own pytree checkpoint, and `DIR/<step>/meta`, JSON), the
last `keep` of them kept. Orbax writes a step to a temporary folder and renames it when complete, so
a save that is killed or fails (a full disk) never touches the steps already there; the next save or
restore finds the newest complete one.

The state is stored by name: each leaf under its path in the pytree (`.ts.agent.critic_params...`),
and `meta` lists every leaf's path, shape and dtype. `restore(directory, target)` checks each of them
against the target before reading anything, and names the first leaf that is missing, extra, or of
another shape or dtype, with both values: a state whose fields were renamed, or changed type, cannot
restore silently into the wrong place.

Over several processes (`jaxrl_cc.runs.distributed`) every process calls `save` with the same global
arrays, and orbax writes each shard from the process that holds it (to a file system every process
sees); `restore` into a target of global arrays gives each process only its own shards, with the
target's shardings. Any other target leaf is read whole into this process, whatever topology
(processes, devices) wrote it. Checkpoints of `format_version` 1 (one flat list of leaves in
`DIR/state` and `DIR/meta.json`) are still read, with the same checks against their recorded paths.
"""

from __future__ import annotations

import json
import os
from importlib import metadata
from typing import Any

import jax
import numpy as np

from jaxrl_cc.common import fault
from jaxrl_cc.runs.leaves import CheckpointError, _nested, _pick, check_leaves, leaf_table  # noqa: F401

FORMAT_VERSION = 2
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


# ------------------------------------------------------------------ the manager
def steps(directory: str) -> list[int]:
    """The complete steps saved in `directory`, oldest first (orbax renames a step's folder to its
    number only once it is complete)."""
    if not os.path.isdir(directory):
        return []
    return sorted(int(n) for n in os.listdir(directory)
                  if n.isdigit() and os.path.isdir(os.path.join(directory, n, "state")))


def _legacy(directory: str) -> str | None:
    """A format-1 checkpoint at `directory` (or the `.old` one its killed swap left), else None."""
    for d in (directory, directory + ".old"):
        if os.path.isfile(os.path.join(d, "meta.json")) and os.path.isdir(os.path.join(d, "state")):
            return d
    return None


def exists(directory: str) -> bool:
    """`directory` holds a complete checkpoint of either format."""
    directory = os.path.abspath(directory)
    return bool(steps(directory)) or _legacy(directory) is not None


def _remove_unfinished(directory: str) -> None:
    """Delete the temporary folders of saves that never completed (`STEP.orbax-checkpoint-tmp...`: a
    process killed mid-save), before a new save could take their step."""
    import re
    import shutil

    if os.path.isdir(directory) and jax.process_index() == 0:
        for name in os.listdir(directory):
            if re.fullmatch(r"\d+\.orbax-checkpoint-tmp.*", name):
                shutil.rmtree(os.path.join(directory, name), ignore_errors=True)


class Checkpoints:
    """A checkpoint directory written through `orbax.checkpoint.CheckpointManager`: `save(step, state,
    meta)` keeps the newest `keep` steps (None: all); with `async_save` the write runs in the background
    while the caller goes on (`wait()` blocks until it is on disk; the next save and `close()` wait too)."""

    def __init__(self, directory: str, keep: int | None = 2, async_save: bool = False):
        import orbax.checkpoint as ocp

        self.directory, self.async_save = os.path.abspath(directory), async_save
        _remove_unfinished(self.directory)
        options = ocp.CheckpointManagerOptions(max_to_keep=keep, enable_async_checkpointing=async_save, create=True)
        self._ocp = ocp
        self.manager = ocp.CheckpointManager(self.directory, options=options, item_names=("state", "meta"))

    def save(self, step: int, state: Any, meta: dict[str, Any] | None = None) -> str:
        """Write `state` (a pytree of arrays) and `meta` as step `step`; returns the step's folder. A step
        already saved is replaced. Raises `CheckpointError` if the write fails; the steps already
        there are kept."""
        ocp = self._ocp
        self.manager.wait_until_finished()
        if any(_is_global(x) for x in jax.tree.leaves(state)):  # orbax writes each process's own shards
            host = jax.tree.map(lambda x: x if _is_global(x) else np.array(jax.device_get(x)), state)
        else:
            copy = np.array if self.async_save else np.asarray  # an async write must not read donated buffers
            host = jax.tree.map(copy, jax.device_get(state))
        table = leaf_table(host)
        info = {"format_version": FORMAT_VERSION, "packages": package_versions(), "step": int(step),
                "leaves": {p: [list(s), d] for p, (s, d) in table.items()}, **(meta or {})}
        if step in self.manager.all_steps():
            self.manager.delete(step)
        fault.point("checkpoint")
        try:
            self.manager.save(int(step), args=ocp.args.Composite(
                state=ocp.args.StandardSave(_nested(host)), meta=ocp.args.JsonSave(json.loads(json.dumps(info, default=str)))))
            if not self.async_save:
                self.manager.wait_until_finished()
        except Exception as err:  # orbax and the OS raise many types (a full disk: OSError)
            raise CheckpointError(f"saving step {step} to {self.directory} failed ({type(err).__name__}: {err}); "
                                  f"the checkpoints already there are kept: steps {steps(self.directory)}") from err
        return os.path.join(self.directory, str(step))

    def wait(self) -> None:
        self.manager.wait_until_finished()

    def close(self) -> None:
        self.manager.wait_until_finished()
        self.manager.close()

    def __enter__(self) -> Checkpoints:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def save(directory: str, state: Any, meta: dict[str, Any] | None = None, step: int = 0,
         keep: int | None = 2) -> str:
    """Save `state` (any pytree of arrays) as step `step` of the checkpoint directory `directory`."""
    with Checkpoints(directory, keep=keep) as ck:
        return ck.save(step, state, meta)


def _latest(directory: str, step: int | None) -> int:
    found = steps(directory)
    if not found:
        raise CheckpointError(f"no complete checkpoint at {directory} (expected numbered step folders with "
                              f"state/ and meta/, or a format-1 state/ and meta.json)")
    if step is None:
        return found[-1]
    if step not in found:
        raise CheckpointError(f"checkpoint at {directory} has no step {step}; it has {found}")
    return step


def _read_json(path: str) -> dict[str, Any]:
    """A checkpoint's meta file; one clear error if it cannot be read."""
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{path} could not be read ({type(err).__name__}: {err}); the checkpoint may be "
                              f"corrupt") from err


def _read_state(state_dir: str, abstract: dict, where: str) -> dict:
    """The arrays orbax saved in `state_dir`, restored into the ShapeDtypeStructs of `abstract`."""
    import orbax.checkpoint as ocp

    try:
        with ocp.StandardCheckpointer() as ckptr:
            return ckptr.restore(state_dir, abstract)
    except Exception as err:  # orbax raises many types from deep inside; report one clear error
        raise CheckpointError(f"checkpoint at {where} could not be read ({type(err).__name__}: "
                              f"{str(err).splitlines()[0] if str(err) else ''}); it may be corrupt") from err


def load_meta(directory: str, step: int | None = None) -> dict[str, Any]:
    """The meta of step `step` (default: the newest complete one) of `directory`, or of a format-1 checkpoint."""
    directory = os.path.abspath(directory)
    if not steps(directory) and (old := _legacy(directory)) is not None:
        return _read_json(os.path.join(old, "meta.json"))
    return _read_json(os.path.join(directory, str(_latest(directory, step)), "meta", "metadata"))


def _saved_leaves(meta: dict[str, Any], where: str) -> dict[str, Any]:
    """{path: (shape, dtype)} of the leaves a checkpoint's meta records, in either format."""
    if "leaves" in meta:
        return meta["leaves"]
    paths, shapes, dtypes = meta.get("leaf_paths", []), meta.get("leaf_shapes", []), meta.get("leaf_dtypes", [])
    if not (len(paths) == len(shapes) == len(dtypes)):
        raise CheckpointError(f"{where}/meta.json lists {len(paths)} paths, {len(shapes)} shapes and "
                              f"{len(dtypes)} dtypes; the checkpoint may be corrupt")
    return {p: (s, d) for p, s, d in zip(paths, shapes, dtypes)}


def check(directory: str, target: Any, step: int | None = None) -> None:
    """Raise `CheckpointError` unless step `step` (default: the newest) of `directory` holds exactly the
    leaves of `target` (paths, shapes, dtypes; arrays or ShapeDtypeStructs), reading only its meta:
    e.g. before compiling anything for a resumed run."""
    directory = os.path.abspath(directory)
    check_leaves(_saved_leaves(load_meta(directory, step), directory), target, directory)


def restore(directory: str, target: Any, step: int | None = None) -> Any:
    """Restore step `step` (default: the newest) of `directory` into the structure of `target`.

    Every leaf is matched by its path, and its shape and dtype are checked against the target's
    first (`check_leaves`); a missing or corrupt checkpoint raises `CheckpointError`.
    """
    directory = os.path.abspath(directory)
    if not steps(directory) and (old := _legacy(directory)) is not None:
        return _restore_v1(old, target)
    step = _latest(directory, step)
    meta = load_meta(directory, step)
    if meta.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint at {directory}/{step} has format_version {meta.get('format_version')!r}; "
                              f"this jaxrl_cc reads {FORMAT_VERSION} and 1")
    check_leaves(meta.get("leaves", {}), target, f"{directory}/{step}")
    abstract = _nested(target, _abstract)
    restored = _read_state(os.path.join(directory, str(step), "state"), abstract, f"{directory}/{step}")
    flat, treedef = jax.tree_util.tree_flatten_with_path(target)
    out = [_host_or_global(_pick(restored, p), x) if int(np.prod(np.shape(x))) else np.zeros(np.shape(x), x.dtype)
           for p, x in flat]
    return jax.tree.unflatten(treedef, out)


def _is_global(x: Any) -> bool:
    """An array (or ShapeDtypeStruct) with shards on other processes' devices."""
    sharding = getattr(x, "sharding", None)
    return isinstance(sharding, jax.sharding.Sharding) and not sharding.is_fully_addressable


def _host_device() -> jax.Device:
    """This process's CPU device (host memory), or its first device where jax has no CPU backend."""
    try:
        return jax.local_devices(backend="cpu")[0]
    except RuntimeError:
        return jax.local_devices()[0]


def _abstract(x: Any) -> jax.ShapeDtypeStruct:
    """What orbax restores a target leaf as: with the target's sharding where it has one (a global one:
    each process reads only its shards), else whole in host memory. Never the saved sharding, which
    may name the devices of another topology (other processes, another device count)."""
    sharding = getattr(x, "sharding", None)
    if not isinstance(sharding, jax.sharding.Sharding):
        sharding = jax.sharding.SingleDeviceSharding(_host_device())
    return jax.ShapeDtypeStruct(np.shape(x), x.dtype, sharding=sharding)


def _host_or_global(restored: Any, target: Any) -> Any:
    return restored if _is_global(target) else np.asarray(restored)


def _restore_v1(directory: str, target: Any) -> Any:
    """A format-1 checkpoint (leaves by position, `leaf_00000`, ...), checked by its recorded paths."""
    meta = load_meta(directory)
    if meta.get("format_version") != 1:
        raise CheckpointError(f"checkpoint at {directory} has format_version {meta.get('format_version')!r}; "
                              f"this jaxrl_cc reads {FORMAT_VERSION} and 1")
    check_leaves(_saved_leaves(meta, directory), target, directory)
    leaves, treedef = jax.tree.flatten(target)
    order = {p: i for i, p in enumerate(meta["leaf_paths"])}
    index = [order[p] for p in leaf_table(target)]  # the saved position of each target leaf, by name
    abstract = {f"leaf_{index[i]:05d}": jax.ShapeDtypeStruct(np.shape(x), x.dtype)
                for i, x in enumerate(leaves) if np.size(x) > 0}
    restored = _read_state(os.path.join(directory, "state"), abstract, directory)
    out = [np.asarray(restored[f"leaf_{index[i]:05d}"]) if np.size(x) > 0 else np.zeros(np.shape(x), x.dtype)
           for i, x in enumerate(leaves)]
    return jax.tree.unflatten(treedef, out)


def save_train_state(directory: str, ts: Any, eval_key: Any, meta: dict[str, Any] | None = None,
                     step: int = 0, keep: int | None = 2) -> str:
    """A run's checkpoint: the whole TrainState and the key of the evaluation schedule."""
    return save(directory, {"ts": ts, "eval_key": eval_key}, meta, step=step, keep=keep)


def restore_train_state(directory: str, ts_template: Any, step: int | None = None) -> tuple[Any, Any]:
    """`(ts, eval_key)` saved by `save_train_state`, restored into the structure of `ts_template`."""
    key = jax.ShapeDtypeStruct((2,), np.uint32)
    out = restore(directory, {"ts": ts_template, "eval_key": key}, step)
    return out["ts"], out["eval_key"]
