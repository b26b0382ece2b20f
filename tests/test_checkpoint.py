"""Checkpoints by name (jaxrl_cc.runs.checkpoint): every leaf restored by its path, checked for shape and
dtype; the newest steps kept; failed, killed and corrupted saves; format-1 checkpoints still read.
Small pytrees of numpy arrays: nothing here compiles."""

import json
import os

import jax
import numpy as np
import pytest
from flax import struct

from jaxrl_cc.runs import checkpoint


@struct.dataclass
class Critics:
    online: np.ndarray
    target: np.ndarray


@struct.dataclass
class Swapped:  # the same fields declared in the other order
    target: np.ndarray
    online: np.ndarray


@struct.dataclass
class Renamed:
    online: np.ndarray
    target_q: np.ndarray


def _critics():
    return Critics(online=np.full((2, 3), 1.0, np.float32), target=np.full((2, 3), 2.0, np.float32))


def test_leaves_are_restored_by_name_not_by_position(tmp_path):
    d = str(tmp_path / "ck")
    checkpoint.save(d, {"critics": _critics(), "step": np.int32(7)})
    got = checkpoint.restore(d, {"critics": Swapped(np.zeros((2, 3), np.float32), np.zeros((2, 3), np.float32)),
                                 "step": np.int32(0)})
    assert float(got["critics"].online[0, 0]) == 1.0 and float(got["critics"].target[0, 0]) == 2.0
    assert int(got["step"]) == 7
    with pytest.raises(checkpoint.CheckpointError, match=r"has no leaf \['critics'\]\.target_q"):
        checkpoint.restore(d, {"critics": Renamed(np.zeros((2, 3), np.float32), np.zeros((2, 3), np.float32)),
                               "step": np.int32(0)})
    with pytest.raises(checkpoint.CheckpointError, match=r"has leaf \['extra'\] that the target lacks"):
        checkpoint.save(str(tmp_path / "more"), {"critics": _critics(), "step": np.int32(7), "extra": np.ones(1)})
        checkpoint.restore(str(tmp_path / "more"), {"critics": _critics(), "step": np.int32(0)})


def test_a_dtype_or_shape_change_fails_naming_the_leaf_and_both_values(tmp_path):
    d = str(tmp_path / "ck")
    checkpoint.save(d, {"critics": _critics()})
    as_f16 = Critics(np.zeros((2, 3), np.float32), np.zeros((2, 3), np.float16))
    with pytest.raises(checkpoint.CheckpointError,
                       match=r"leaf \['critics'\]\.target has dtype float32 but the target expects float16"):
        checkpoint.restore(d, {"critics": as_f16})
    wider = Critics(np.zeros((2, 4), np.float32), np.zeros((2, 3), np.float32))
    with pytest.raises(checkpoint.CheckpointError,
                       match=r"leaf \['critics'\]\.online has shape \(2, 3\) but the target expects \(2, 4\)"):
        checkpoint.restore(d, {"critics": wider})
    with pytest.raises(checkpoint.CheckpointError, match="no complete checkpoint"):
        checkpoint.restore(str(tmp_path / "missing"), {"critics": _critics()})


def test_the_newest_steps_are_kept_and_a_killed_or_failed_save_leaves_them(tmp_path, monkeypatch):
    d = str(tmp_path / "ck")
    tree = lambda v: {"x": np.full(3, float(v), np.float32), "empty": np.zeros((0, 2), np.float32)}  # noqa: E731
    with checkpoint.Checkpoints(d, keep=2) as ck:
        for step in (1, 2, 3):
            ck.save(step, tree(step), {"chunks_done": step})
    assert checkpoint.steps(d) == [2, 3] and checkpoint.load_meta(d)["chunks_done"] == 3
    assert float(checkpoint.restore(d, tree(0))["x"][0]) == 3.0
    assert float(checkpoint.restore(d, tree(0), step=2)["x"][0]) == 2.0
    assert checkpoint.restore(d, tree(0))["empty"].shape == (0, 2)  # zero-size leaves come back from the target
    # a process killed mid-save leaves orbax's temporary folder: not a step, and cleaned up by the next manager
    os.makedirs(os.path.join(d, "4.orbax-checkpoint-tmp-0", "state"))
    assert checkpoint.steps(d) == [2, 3] and checkpoint.load_meta(d)["chunks_done"] == 3
    # a save that fails (here: the disk is full) raises one clear error and keeps what was there
    import orbax.checkpoint as ocp

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ocp.CheckpointManager, "save", full)
    with checkpoint.Checkpoints(d, keep=2) as ck:
        assert not os.path.exists(os.path.join(d, "4.orbax-checkpoint-tmp-0"))
        with pytest.raises(checkpoint.CheckpointError, match=r"saving step 4 .* No space left on device.* kept: steps \[2, 3\]"):
            ck.save(4, tree(4))
    assert checkpoint.steps(d) == [2, 3] and float(checkpoint.restore(d, tree(0))["x"][0]) == 3.0


def test_an_async_save_is_complete_once_closed(tmp_path):
    d = str(tmp_path / "ck")
    x = np.arange(1000, dtype=np.float32)
    with checkpoint.Checkpoints(d, keep=None, async_save=True) as ck:
        ck.save(1, {"x": x})
        x[:] = -1.0  # the caller's buffer changes (a donated state would): the save holds its own copy
        ck.save(2, {"x": x})
    np.testing.assert_array_equal(checkpoint.restore(d, {"x": x}, step=1)["x"], np.arange(1000, dtype=np.float32))
    assert checkpoint.steps(d) == [1, 2]


def test_truncated_or_corrupted_files_fail_clearly(tmp_path):
    d = str(tmp_path / "ck")
    target = {"critics": _critics()}
    checkpoint.save(d, target, step=1)
    data = [os.path.join(r, f) for r, _, fs in os.walk(os.path.join(d, "1", "state")) for f in fs
            if "manifest" in f or f.endswith(".ocdbt") or f[:1] == "d"]
    assert data
    for path in data:
        with open(path, "r+b") as f:
            f.truncate(max(1, os.path.getsize(path) // 2))
    with pytest.raises(checkpoint.CheckpointError, match="may be corrupt"):
        checkpoint.restore(d, target)
    with open(os.path.join(d, "1", "meta", "metadata"), "w") as f:
        f.write('{"format_version": 2, "leaves": {')  # cut off mid-write
    with pytest.raises(checkpoint.CheckpointError, match="may be corrupt"):
        checkpoint.load_meta(d)


def _save_format_1(directory, tree):
    """A checkpoint as jaxrl_cc's format 1 wrote it: leaves by position, paths in meta.json."""
    import orbax.checkpoint as ocp

    leaves = jax.tree.leaves(tree)
    with ocp.StandardCheckpointer() as ckptr:
        ckptr.save(os.path.join(directory, "state"), {f"leaf_{i:05d}": x for i, x in enumerate(leaves)}, force=True)
        ckptr.wait_until_finished()
    paths = list(checkpoint.leaf_table(tree))
    with open(os.path.join(directory, "meta.json"), "w") as f:
        json.dump({"format_version": 1, "num_leaves": len(leaves), "leaf_paths": paths, "chunks_done": 3,
                   "leaf_shapes": [list(x.shape) for x in leaves], "leaf_dtypes": [str(x.dtype) for x in leaves]}, f)


def test_format_1_checkpoints_still_restore_checked_by_their_recorded_paths(tmp_path):
    d = str(tmp_path / "ck")
    _save_format_1(d, {"critics": _critics()})
    assert checkpoint.exists(d) and checkpoint.load_meta(d)["chunks_done"] == 3
    got = checkpoint.restore(d, {"critics": Swapped(np.zeros((2, 3), np.float32), np.zeros((2, 3), np.float32))})
    assert float(got["critics"].online[0, 0]) == 1.0 and float(got["critics"].target[0, 0]) == 2.0
    with pytest.raises(checkpoint.CheckpointError, match=r"has dtype float32 but the target expects float16"):
        checkpoint.restore(d, {"critics": Critics(np.zeros((2, 3), np.float32), np.zeros((2, 3), np.float16))})
