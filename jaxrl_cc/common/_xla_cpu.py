"""A workaround for a deadlock of jaxlib < 0.11 on CPU, applied when `jaxrl_cc` is imported.

The bug: jaxlib 0.10.x runs a batched LAPACK factorization (`lapack_spotrf_ffi`, which MJX's
`jax.scipy.linalg.cho_factor` of the mass matrix and of the Newton solver's Hessian lowers to)
by splitting the batch over XLA's intra-op thread pool and waiting for the pieces
(`ParallelBatchMap`). When XLA's thunk executor runs two such factorizations at once on two
pool workers, and the pool has no third worker free, both wait for pieces that no worker is
left to run, and the program hangs with every thread asleep (no CPU use, no error). Whether it
happens depends on the program and on timing: on a 2-core machine the study's full perturbation
grid (5 seeds x 29 cells x 10 episodes = 1450 envs) hung in each of three tries, while a
default-preset SAC run (1024 envs) completed in its one try; the minimal program of
`tests/test_xla_cpu.py` hangs from a batch of 1024 and not at 512. jaxlib 0.11 runs the
factorization inline, without the pool.

The workaround: XLA's concurrency-optimized scheduler is what puts the two factorizations side by
side; with `--xla_cpu_enable_concurrency_optimized_scheduler=false` they run one after the other
and the program completes (checked by `tests/test_xla_cpu.py` in a fresh process). The flag is
read when the CPU backend starts, so it is appended to `XLA_FLAGS` at import, before any array
exists. It only changes the order of CPU work; GPU programs do not read it.

Left alone: an `XLA_FLAGS` that already names the flag (either value) is kept as the user set it;
on jaxlib >= 0.11 nothing is changed. If the CPU backend was started before `jaxrl_cc` was
imported, the flag comes too late and a warning says how to set it by hand.
"""

from __future__ import annotations

import os
import sys
import warnings
from importlib import metadata

FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler"


def needs_workaround(jaxlib_version: str) -> bool:
    """True for the jaxlib versions with the `ParallelBatchMap` deadlock (0.10.x and older)."""
    try:
        major, minor = (int(p) for p in jaxlib_version.split(".")[:2])
    except ValueError:  # an unusual version string: apply it (it is harmless)
        return True
    return (major, minor) < (0, 11)


def flags_with_workaround(xla_flags: str) -> str:
    """`XLA_FLAGS` with `FLAG=false` appended, unless it already names `FLAG` (kept as given)."""
    if any(f.split("=", 1)[0] == FLAG for f in xla_flags.split()):
        return xla_flags
    return f"{xla_flags} {FLAG}=false".strip()


def apply(environ=os.environ) -> bool:
    """Append the workaround to `environ["XLA_FLAGS"]` where jaxlib needs it; True if changed.

    For this process's own environment it also warns if jax's backends have already started
    (the flag is then read too late to matter)."""
    try:
        version = metadata.version("jaxlib")
    except metadata.PackageNotFoundError:
        return False
    if not needs_workaround(version):
        return False
    old = environ.get("XLA_FLAGS", "")
    new = flags_with_workaround(old)
    if new == old:
        return False
    environ["XLA_FLAGS"] = new
    if environ is not os.environ:
        return True
    # jax not imported yet: no backend can have started, and importing it here would put jax into
    # every `import jaxrl_cc` (numpy-only modules such as `jaxrl_cc.common.stats` included)
    xla_bridge = sys.modules.get("jax._src.xla_bridge")  # private, so only used to warn
    started = bool(getattr(xla_bridge, "backends_are_initialized", lambda: False)())
    if started:
        warnings.warn(
            f"jaxrl_cc: jax's backends were started before jaxrl_cc was imported, so {FLAG}=false "
            f"(a workaround for a CPU deadlock of jaxlib {version} in batched Cholesky "
            f"factorizations, see jaxrl_cc/common/_xla_cpu.py) comes too late; set XLA_FLAGS='{FLAG}=false' "
            "before starting Python, or import jaxrl_cc before using jax",
            RuntimeWarning,
            stacklevel=3,
        )
    return True
