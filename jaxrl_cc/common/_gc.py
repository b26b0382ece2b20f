"""Python's cyclic garbage collector while JAX traces and lowers programs, and the C heap after it.

Tracing and lowering an MJX program allocates millions of short-lived Python objects. With CPython's
default thresholds (a young collection every 700 net allocations, an older one every 10 of those)
the collector also walks the large, long-lived heap of jax, MuJoCo, MJX and scipy many times over:
sampled with `perf`, about 15% of the CPU time of a process that traces a Walker2d training program.

`fewer_collections()` moves every object that exists on entry (the imported modules, above all) to
the permanent generation that no collection walks (`gc.freeze`) and raises the young threshold to
`YOUNG`, for the block only; both are restored on exit. The same sampling then puts the collector at
about 4%. Nothing is kept alive by it: cycles created inside are still collected (young collections
still run, less often), and the frozen objects are unfrozen on exit, so a later collection frees
whatever of them has become garbage.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
from collections.abc import Iterator

YOUNG = 50_000  # net allocations between young collections inside the block (CPython's default: 700)


@contextlib.contextmanager
def fewer_collections(young: int = YOUNG) -> Iterator[None]:
    """Freeze the existing heap and collect the young generation every `young` allocations, for the block.

    Nested blocks, and a process that has frozen objects or raised the threshold itself, are left as
    they are (nothing is changed, nothing is restored)."""
    threshold = gc.get_threshold()
    if threshold[0] >= young or gc.get_freeze_count() > 0:
        yield
        return
    gc.freeze()
    gc.set_threshold(young, *threshold[1:])
    try:
        yield
    finally:
        gc.set_threshold(*threshold)
        gc.unfreeze()


def trim_heap() -> bool:
    """Give the memory the C heap holds free back to the system (glibc's `malloc_trim`); False where there is
    no glibc. Compiling leaves hundreds of MB that XLA and LLVM freed in glibc's arenas (a cheap SAC program
    compiled on a CPU: 858 MB resident, 556 MB after the trim); the allocator returns them at some later
    moment of its own, which a soak would take for a change in the training loop's memory."""
    try:
        trim = ctypes.CDLL(None).malloc_trim  # the process's own symbols: glibc's, where it is the C library
    except (OSError, AttributeError):
        return False
    trim(0)
    return True
