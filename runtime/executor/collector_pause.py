"""Python's cyclic garbage collector kept out of a motion: collect and freeze first, then keep it off.

A full collection of a trial process's heap holds the GIL for tens of ms (≈ 100 ms measured on this
machine with a loaded model stack and an open log), longer than the arm-state watchdog's timeout: if it
ran mid-motion the control loop would miss its deadlines and the supervisor would stop the arm on a stale
state. :func:`collector_paused` collects once *before* the motion starts (when a pause costs nothing),
moves every surviving object out of the collector's generations (``gc.freeze``), and disables automatic
collection until the motion has ended; reference counting still frees acyclic garbage meanwhile. On exit
the previous state is restored, whatever happened inside (``try/finally``).
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["collector_paused"]


@contextmanager
def collector_paused() -> Iterator[None]:
    """Collect, freeze and disable the cyclic GC for the ``with`` block; restore it afterwards."""
    was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was_enabled:
            gc.enable()
