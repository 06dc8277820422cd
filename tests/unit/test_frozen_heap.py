"""The console's frozen heap during live runs (tdid_tui.core.heap): counted holds, each released
once from any thread, the heap collected before it is frozen and unfrozen after the last hold.

References: the gc module's own counters (``gc.get_freeze_count``) and a weak reference to a
reference cycle, which only a collection can free.
"""

from __future__ import annotations

import gc
import threading
import weakref
from collections.abc import Iterator

import pytest

from tdid_tui.core.heap import FrozenHeap, HeapHold


@pytest.fixture(autouse=True)
def thawed() -> Iterator[None]:
    gc.unfreeze()
    yield
    gc.unfreeze()


class _Cycle:
    def __init__(self) -> None:
        self.me = self


def test_a_hold_collects_then_freezes_and_its_release_thaws() -> None:
    heap = FrozenHeap()
    garbage = _Cycle()
    dead = weakref.ref(garbage)
    del garbage
    hold = heap.hold()
    assert dead() is None  # collected before the freeze, so no garbage is kept frozen
    assert gc.get_freeze_count() > 0 and heap.holds == 1
    hold.release()
    assert gc.get_freeze_count() == 0 and heap.holds == 0


def test_overlapping_holds_thaw_with_the_last_and_release_is_idempotent() -> None:
    heap = FrozenHeap()
    first, second = heap.hold(), heap.hold()
    first.release()
    first.release()  # a second release of the same hold changes nothing
    assert heap.holds == 1 and gc.get_freeze_count() > 0
    released = threading.Thread(target=second.release)  # runs end in their worker threads
    released.start()
    released.join()
    assert heap.holds == 0 and gc.get_freeze_count() == 0


def test_an_empty_hold_releases_nothing() -> None:
    heap = FrozenHeap()
    open_hold = heap.hold()
    HeapHold().release()
    assert heap.holds == 1
    open_hold.release()
    assert heap.holds == 0
