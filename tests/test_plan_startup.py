"""What a warm ``worldmodel plan`` skips to start and end fast, without changing anything:
the collector paused during the plan and its objects promoted unexamined afterwards."""

from __future__ import annotations

import gc
import weakref

from planning.commands import _collector_paused


class _Node:
    def __init__(self) -> None:
        self.other: _Node | None = None


def test_collector_paused_promotes_the_blocks_objects_and_still_frees_cycles():
    was = gc.isenabled()
    gc.enable()
    try:
        with _collector_paused():
            assert not gc.isenabled()
            kept = [[i] for i in range(50_000)]  # tracked containers made while paused
            a, b = _Node(), _Node()
            a.other, b.other = b, a  # a cycle: only the collector frees it
            gone = weakref.ref(a)
            del a, b
        assert gc.isenabled()
        # nothing left for a young-generation pass: the block's objects are in the oldest
        # generation (a pass over them as the first allocation came would cost 0.05-0.1 s
        # at a plan's end)
        assert gc.get_count()[0] < 100
        oldest = {id(o) for o in gc.get_objects(generation=2)}
        assert id(kept[0]) in oldest and id(kept[-1]) in oldest
        assert gone() is not None
        gc.collect()
        assert gone() is None  # the full collection frees the cycle as before
        gc.disable()
        with _collector_paused():
            pass
        assert not gc.isenabled()  # a caller's disabled collector stays disabled
    finally:
        (gc.enable if was else gc.disable)()
