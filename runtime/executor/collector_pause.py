"""Python's cyclic garbage collector kept out of the control loop: collect before it starts, freeze, pause.

A full collection of a trial process's heap holds the GIL for tens of ms (≈ 100 ms measured with a loaded
model stack and an open log; 35–75 ms in ``benchmarks/executor_loop.py``), longer than the arm-state
watchdog's timeout and close to the mock KUKA's 0.1 s command watchdog: if it ran while the control thread
streams, the loop would miss its deadlines and the arm would be stopped on a stale state.

The control thread streams from the first motion until the executor closes — between motions too (it holds).
So a full collection is only ever run *before* the thread starts:

* :func:`collector_paused` ``(collect=True)`` — the first motion: collect once (nothing streams yet, a pause
  costs nothing), move every surviving object out of the collector's generations (``gc.freeze``, O(1)) and
  disable automatic collection for the motion;
* ``(collect=False)`` — a later motion while the thread streams: no collection (it would stall the hold
  stream), only ``gc.freeze`` of what was allocated since, and automatic collection off for the motion;
* with ``unfreeze=False`` the frozen objects stay frozen after the motion, and what the motion allocated and
  still holds is frozen too on the way out (a second ``gc.freeze``) — the thread goes on streaming the hold.
  The collections that run between motions then see only what was allocated since (fast young passes),
  never the whole heap, nor the motion's own objects: with the collector off for a 20 s motion, everything
  it allocated and still holds sits in the youngest generation, and the first collection after it would
  traverse all of it while the loop holds. (Measured on a quiet machine, whole trials showed no collection
  over 3 ms after the motion either way: this closes a path, it did not cure an observed stall.)
  :func:`release_frozen` (``gc.unfreeze``, O(1)) gives them all back once the thread has ended.

Reference counting frees acyclic garbage throughout; cyclic garbage made while frozen waits for the release.
On exit the previous enabled state is restored, whatever happened inside (``try/finally``).
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["collector_paused", "release_frozen"]


@contextmanager
def collector_paused(*, collect: bool = True, unfreeze: bool = True) -> Iterator[None]:
    """Disable the cyclic GC for the ``with`` block, after an optional full collection and a freeze.

    Args:
        collect: run ``gc.collect()`` first — only when no control thread is streaming (it holds the GIL
            for tens of ms).
        unfreeze: ``gc.unfreeze()`` on exit; False keeps the objects frozen until :func:`release_frozen`, and
            freezes what the block allocated as well.
    """
    was_enabled = gc.isenabled()
    if collect:
        gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        if unfreeze:
            gc.unfreeze()
        else:
            gc.freeze()  # what the block allocated and holds: no young pass after it traverses all of it
        if was_enabled:
            gc.enable()


def release_frozen() -> None:
    """Give the frozen objects back to the collector (``gc.unfreeze``, O(1)): after the control thread has
    ended, so that the next full collection, whenever it runs, stalls nothing that streams."""
    gc.unfreeze()
