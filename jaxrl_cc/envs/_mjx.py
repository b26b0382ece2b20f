"""`mujoco.mjx`, imported without the two notices that mujoco-mjx 4.x prints to stdout when its optional
Warp backend is not installed ("Failed to import warp: ...", "Failed to import mujoco_warp: ...");
every other line it prints passes through unchanged.

    from jaxrl_cc.envs._mjx import mjx

It also sets how MJX's RK4 integrator (`mjx._src.forward.rungekutta4`, the integrator of Walker2d-v5's
model) compiles its three intermediate stages: MJX writes them as `jax.lax.scan(..., unroll=3)`, three
copies of a whole forward pass in the compiled program. `set_rk4_unroll(1)` (the default here; the
environment variable `JAXRL_CC_RK4_UNROLL=3` keeps MJX's) rolls them into one loop body: the same
arithmetic in the same order, so the same results bit for bit (tests/test_env.py checks it), a
program that compiles faster (Walker2d's batched step: 27 s to 16 s of XLA time on a 2-core CPU),
for slightly slower steps (+5% there). Only that one scan of MJX's `forward` module changes; the
setting applies to programs traced after it.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import io
import os
import sys

NOTICES = ("Failed to import warp:", "Failed to import mujoco_warp:")


class _DropNotices(io.TextIOBase):
    """A stdout that forwards whole lines to `out`, except those starting with one of `NOTICES`."""

    def __init__(self, out):
        self.out, self.pending = out, ""

    def write(self, text: str) -> int:
        self.pending += text
        while "\n" in self.pending:
            line, self.pending = self.pending.split("\n", 1)
            if not line.startswith(NOTICES):
                self.out.write(line + "\n")
        return len(text)

    def flush(self) -> None:
        if self.pending and not self.pending.startswith(NOTICES):
            self.out.write(self.pending)
        self.pending = ""
        self.out.flush()


def _import_mjx():
    if "mujoco.mjx" in sys.modules:
        return sys.modules["mujoco.mjx"]
    quiet = _DropNotices(sys.stdout)
    try:
        with contextlib.redirect_stdout(quiet):
            from mujoco import mjx
    finally:
        quiet.flush()
    if "warp" in sys.modules:  # MuJoCo Warp loaded: no line per kernel module it compiles or loads
        warp = sys.modules["warp"]
        warp.config.quiet, warp.config.log_level = True, warp.LOG_WARNING
    return mjx


mjx = _import_mjx()

import jax  # noqa: E402  (loaded by MJX already)
import jax.numpy as jnp  # noqa: E402
from jax._src.interpreters import batching  # noqa: E402  (JAX's registry of vmappable types: `is_vmap_leaf`)


class _Lax:
    """`jax.lax` with `scan`'s `unroll` fixed."""

    def __init__(self, lax, unroll: int):
        self._lax, self.scan = lax, functools.partial(_scan_with_unroll, lax.scan, unroll)

    def __getattr__(self, name):
        return getattr(self._lax, name)


def _scan_with_unroll(scan, fixed_unroll: int, *args, **kwargs):
    kwargs["unroll"] = fixed_unroll
    return scan(*args, **kwargs)


class _Jax:
    """The `jax` that MJX's `forward` module sees: jax itself, with `lax.scan`'s unroll fixed."""

    def __init__(self, jax_module, unroll: int):
        self._jax, self.lax = jax_module, _Lax(jax_module.lax, unroll)

    def __getattr__(self, name):
        return getattr(self._jax, name)


def _rk4_scan_site():
    """MJX's `forward` module if its one `jax.lax.scan` is RK4's stage loop (as in mujoco-mjx 3.17 and
    4.2), else None (another layout: nothing is changed)."""
    from mujoco.mjx._src import forward

    src = inspect.getsource(forward)
    return forward if src.count("lax.scan(") == 1 and "def rungekutta4" in src else None


def set_rk4_unroll(unroll: int) -> int | None:
    """Compile MJX's RK4 stages with `unroll` (1: rolled, 3: MJX's own); returns the setting, or None where
    MJX's layout is not the one this knows (then MJX is left as it is)."""
    if not (isinstance(unroll, int) and 1 <= unroll <= 3):
        raise ValueError(f"rk4 unroll={unroll!r} is not allowed: must be 1, 2 or 3")
    forward = _rk4_scan_site()
    if forward is None:
        return None
    import jax

    forward.jax = jax if unroll == 3 else _Jax(jax, unroll)
    return unroll


def rk4_unroll() -> int:
    """The unroll MJX's RK4 stages compile with now (3 where MJX's own is in place)."""
    from mujoco.mjx._src import forward

    return forward.jax.lax.scan.args[1] if isinstance(forward.jax, _Jax) else 3


def _default_unroll() -> int:
    value = os.environ.get("JAXRL_CC_RK4_UNROLL", "1")
    if value not in ("1", "2", "3"):
        raise ValueError(f"JAXRL_CC_RK4_UNROLL={value!r} is not allowed: must be 1, 2 or 3")
    return int(value)


set_rk4_unroll(_default_unroll())


def is_vmap_leaf(x) -> bool:
    """Whether `jax.vmap` batches `x` as one unit although it is a pytree: MuJoCo Warp's `mjx.Data._impl`,
    registered with JAX's `batching.register_vmappable`, whose shared fields (`shared_fields`) stay
    unbatched. A tree of vmap axes holds one axis for it."""
    return type(x) in batching.vmappables


def shared_fields(x) -> frozenset[str]:
    """The fields of the vmappable `x` that its worlds share (MuJoCo Warp's contact buffers and sizes)."""
    module = sys.modules[type(x).__module__]
    return frozenset(getattr(module, "DATA_NON_VMAP", ()))


def batch_map(f, tree, *rest):
    """`jax.tree.map(f, tree, *rest)` for functions of a leaf's batch axis (select, concatenate, slice, reshape):
    the fields of MuJoCo Warp's `Data` that its worlds share have none, and come from `tree` unchanged."""

    def one(x, *ys):
        if not is_vmap_leaf(x):
            return jax.tree.map(f, x, *ys)
        shared = shared_fields(x)
        return x.replace(**{field.name: jax.tree.map(f, getattr(x, field.name), *(getattr(y, field.name) for y in ys))
                            for field in type(x).fields()
                            if field.name not in shared and _is_array_tree(getattr(x, field.name))})

    return jax.tree.map(one, tree, *rest, is_leaf=is_vmap_leaf)


def select(pred, on_true, on_false):
    """`jnp.where(pred, on_true, on_false)` leaf by leaf (`pred` broadcasts against each leaf); the fields of
    MuJoCo Warp's `Data` that its worlds share come from `on_false` (a per-env select would make them per-env
    values, which Warp's `Data` cannot carry under `vmap`)."""
    return batch_map(lambda b, a: jnp.where(pred, a, b), on_false, on_true)


def _is_array_tree(x) -> bool:
    leaves = jax.tree.leaves(x)
    return bool(leaves) and all(hasattr(leaf, "shape") and hasattr(leaf, "dtype") for leaf in leaves)


def holds_vmap_leaf(tree) -> bool:
    """Whether `tree` holds an `is_vmap_leaf` node (a MuJoCo Warp `Data`)."""
    return any(is_vmap_leaf(x) for x in jax.tree.leaves(tree, is_leaf=is_vmap_leaf))


def put_model(mj_model, impl: str, contact_forces: bool = False):
    """`mjx.put_model(mj_model, impl=impl)`. On MuJoCo Warp with `contact_forces`, every forward pass of a step
    ends with Warp's own `rne_postconstraint` (its option `run_rne_postconstraint`), so after a step `cfrc_ext`
    holds what MuJoCo's `mj_rnePostConstraint` computes after `mj_step` (MJX's `rne_postconstraint` is JAX-only).
    """
    model = mjx.put_model(mj_model, impl=impl)
    if impl != "warp" or not contact_forces:
        return model
    opt = model.opt._impl
    if not hasattr(opt, "run_rne_postconstraint"):
        raise ValueError("impl='warp' with contact forces needs MuJoCo Warp's run_rne_postconstraint option, which "
                         "this mujoco-mjx lacks; allowed: mujoco-mjx >= 4.2, or impl='jax'")
    return model.replace(opt=model.opt.replace(_impl=opt.replace(run_rne_postconstraint=True)))


def without_contact_forces(data):
    """`data` with `cfrc_ext` [nbody, 6] zeroed (a fresh state's, as after MuJoCo's `mj_resetData`)."""
    return data.replace(_impl=data._impl.replace(cfrc_ext=jnp.zeros_like(data._impl.cfrc_ext)))
