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
