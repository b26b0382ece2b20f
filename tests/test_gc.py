"""`jaxrl_cc.common._gc.fewer_collections`: what it changes inside the block, and that it restores everything after."""

import gc
import weakref

from jaxrl_cc.common._gc import YOUNG, fewer_collections


class _Node:
    pass


def test_block_freezes_raises_the_threshold_and_restores_both():
    with fewer_collections():  # pytest's session already runs inside one (conftest.py): a nested block
        outer = (gc.get_threshold(), gc.get_freeze_count())
    assert outer[0][0] >= YOUNG and outer[1] > 0
    gc.unfreeze()  # outside every block: the process's own settings
    saved = gc.get_threshold()
    gc.set_threshold(700, 10, 10)
    try:
        with fewer_collections():
            inside = (gc.get_threshold(), gc.get_freeze_count())
            with fewer_collections():  # nested: left alone
                assert (gc.get_threshold(), gc.get_freeze_count()) == inside
        assert inside[0] == (YOUNG, 10, 10) and inside[1] > 0
        assert gc.get_threshold() == (700, 10, 10) and gc.get_freeze_count() == 0
    finally:
        gc.set_threshold(*saved)
        gc.freeze()  # back as the session's block left it


def test_cycles_made_inside_are_still_collected():
    with fewer_collections():
        a, b = _Node(), _Node()
        a.other, b.other = b, a
        ref = weakref.ref(a)
        del a, b
        keep = [[] for _ in range(2 * YOUNG)]  # allocations enough for an automatic young collection
        assert ref() is None and len(keep) == 2 * YOUNG


TRIM_CHILD = """
import ctypes, os
from jaxrl_cc.common import _gc

def rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

libc = ctypes.CDLL(None)
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
blocks = [libc.malloc(64 * 1024) for _ in range(2000)]  # 128 MB in blocks under mmap's threshold: the heap
for b in blocks:
    ctypes.memset(b, 1, 64 * 1024)
keep = libc.malloc(16)  # above the freed blocks: glibc cannot shrink the heap's top by itself
for b in blocks:
    libc.free(b)
before = rss()
assert _gc.trim_heap()
print(before - rss())
"""


def test_trim_heap_gives_freed_c_memory_back():
    """128 MB freed by C code stays resident in glibc's heap until `trim_heap` returns it (in a fresh process:
    the heap holds nothing else)."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", TRIM_CHILD], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    assert int(r.stdout) > 100 * 2**20, r.stdout
