"""The console's heap while a live run goes: frozen, so Python's full collections stay short.

A full (generation-2) collection walks every object the collector tracks, and it holds the GIL
while it does: the screen and the experiment's thread both stop. The console keeps a large heap
of long-lived objects (widgets, styles, cached lines of text), so those pauses were long enough
for the live plots to miss frames (``benchmarks/bench_console.py`` measures them). ``gc.freeze``
(Python ≥ 3.7, gc module) moves every object alive at the start of a run out of the collector's
reach, so its collections walk only what the run allocates; ``gc.unfreeze`` at the end hands
them back, so nothing that becomes garbage later is kept. A collection just before freezing
leaves no garbage among the frozen objects.

Holds are counted (a schedule and a run could overlap) and each is released once, from any
thread: the runs end in their worker threads.
"""

from __future__ import annotations

import gc
import threading


class FrozenHeap:
    """The process's collector, frozen while at least one hold is open."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._holds = 0

    @property
    def holds(self) -> int:
        """Holds open now."""
        return self._holds

    def hold(self) -> HeapHold:
        """Freeze the heap (collected first) unless a hold already has; release the result."""
        with self._lock:
            if self._holds == 0:
                gc.collect()
                gc.freeze()
            self._holds += 1
        return HeapHold(self)

    def _release(self) -> None:
        with self._lock:
            self._holds -= 1
            if self._holds == 0:
                gc.unfreeze()


class HeapHold:
    """One hold of a :class:`FrozenHeap` (none: a hold that holds nothing, for a screen
    before its run starts); :meth:`release` is idempotent."""

    def __init__(self, heap: FrozenHeap | None = None) -> None:
        self._heap = heap
        self._lock = threading.Lock()

    def release(self) -> None:
        """End this hold (the last one unfreezes the heap); a second call does nothing."""
        with self._lock:
            heap, self._heap = self._heap, None
        if heap is not None:
            heap._release()


#: The process has one collector, so one counter of who froze it.
LIVE_RUN_HEAP = FrozenHeap()
