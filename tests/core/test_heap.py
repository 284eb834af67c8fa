"""core.heap: start-up's objects leave the cyclic collector's scans; later ones, and reference counting, do not."""

import gc
import weakref

from core.heap import freeze_start_up


class Node:
    def __init__(self) -> None:
        self.me = self  # a cycle: only the cyclic collector frees it


def test_what_start_up_made_is_no_longer_scanned_and_what_comes_later_still_is():
    gc.unfreeze()
    try:
        before = Node()
        frozen = freeze_start_up()
        after = Node()
        assert frozen == gc.get_freeze_count() > 0
        tracked = {id(o) for o in gc.get_objects()}
        assert id(before) not in tracked and id(after) in tracked
        gone = weakref.ref(after)
        del after
        gc.collect()
        assert gone() is None  # a cycle made after the freeze is still collected
    finally:
        gc.unfreeze()
