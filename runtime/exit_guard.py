"""What a process left open is closed when its interpreter exits: control loops first, then cells.

A control loop streams setpoints from its first motion until it is closed (it holds between motions), and a
cell holds a zenoh session whose handler threads are non-daemon Python threads. A script that ends without
closing them (no ``with``, an ``Executor`` never closed) would otherwise hang in the interpreter's shutdown:
``threading._shutdown`` joins those handler threads — forever, as nothing closes the session — and plain
``atexit`` handlers run only after that join, while the control thread keeps streaming the hold.

:func:`watch_loop` and :func:`watch_cell` (called by ``StreamingLoop`` when its thread starts and by
``open_cell``) remember them weakly. One hook, registered with ``threading._register_atexit`` (run at the
*start* of that shutdown, before the join; a private CPython API since 3.9, ``atexit`` where it is missing),
closes every loop still running — abort → jerk-limited stop → hold, thread ended, cautery off — and then
every cell still open — cautery off first, then the links and the session — each with a warning, since the
owner should have closed it. The CLI and the examples close everything themselves; this is the fallback.
"""

from __future__ import annotations

import atexit
import logging
import os
import threading
import weakref
from typing import Any, Protocol

__all__ = ["close_left_open", "watch_cell", "watch_loop"]

_log = logging.getLogger(__name__)


class _Loop(Protocol):
    @property
    def running(self) -> bool: ...

    def close(self, timeout: float = 5.0) -> None: ...


class _Cell(Protocol):
    @property
    def is_closed(self) -> bool: ...

    def close(self) -> None: ...


_loops: weakref.WeakValueDictionary[int, Any] = weakref.WeakValueDictionary()
_cells: weakref.WeakValueDictionary[int, Any] = weakref.WeakValueDictionary()
_OWNER_PID = os.getpid()  # a forked child inherits the hook and these tables, not the threads or sessions


def watch_loop(loop: _Loop) -> None:
    """Close ``loop`` at interpreter exit if it is still running then (weak reference: no leak)."""
    _loops[id(loop)] = loop


def watch_cell(cell: _Cell) -> None:
    """Close ``cell`` at interpreter exit if it is still open then (weak reference: no leak)."""
    _cells[id(cell)] = cell


def close_left_open() -> None:
    """The exit hook: loops first (they send through the cells' links), then cells. Never raises. In a forked
    child (which inherits the hook but not the threads, and must not touch the parent's zenoh session) it
    does nothing. Also called by a process that ends itself without the interpreter's shutdown (``os._exit``
    after a command's final signal: :mod:`runtime.cli.interrupts`)."""
    if os.getpid() != _OWNER_PID:
        return
    for loop in list(_loops.values()):
        try:
            if loop.running:
                _log.warning("control loop still streaming at interpreter exit (never closed): closing it")
                loop.close(timeout=2.0)
        except Exception:  # noqa: BLE001, S112 - the others still get closed
            continue
    for cell in list(_cells.values()):
        try:
            if not cell.is_closed:
                _log.warning("cell still open at interpreter exit (never closed): closing it, cautery first")
                cell.close()
        except Exception:  # noqa: BLE001, S112
            continue


_close_left_open = close_left_open  # the hook's name in earlier versions (and tests)

_register = getattr(threading, "_register_atexit", None)
if callable(_register):
    _register(close_left_open)
else:  # pragma: no cover - every CPython this project supports has it
    atexit.register(close_left_open)
