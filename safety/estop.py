"""The e-stop latch: once triggered (from zenoh, the CLI, the supervisor, ...) it stays triggered until an
operator resets it with an acknowledgement.

Thread-safe. ``trigger`` never refuses and never blocks for long: whatever the arguments, the latch is set.
Listeners run in the triggering thread after the latch is set and must be cheap (hand the record to a queue);
an exception in a listener is counted and swallowed, it never un-triggers the latch. The zenoh subscriber
that feeds the latch lives in ``runtime`` (it must copy the message out and call ``trigger``; nothing else).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

from safety.errors import EStopError
from safety.numeric import as_float, safe_repr
from safety.violation import Violation, ViolationKind

__all__ = ["EStopSource", "EStopRecord", "EStopLatch"]


class EStopSource(str, Enum):
    """Where an e-stop came from."""

    ZENOH = "zenoh"
    """An e-stop message on the cell's zenoh key."""
    CLI = "cli"
    """The ``cautery`` command line (``estop`` command or Ctrl-C)."""
    OPERATOR = "operator"
    """The operator's console or pendant."""
    SUPERVISOR = "supervisor"
    """The setpoint supervisor."""
    WATCHDOG = "watchdog"
    """A watchdog (state timeout, deadline counter)."""
    INTERNAL = "internal"
    """Any other part of the runtime (an unexpected exception, a failed self-check)."""
    UNKNOWN = "unknown"
    """The caller gave no valid source (the trigger still counts)."""


@dataclass(frozen=True)
class EStopRecord:
    """One trigger of the latch.

    Attributes:
        source: where it came from.
        reason: free text given by the source.
        time: monotonic time of the trigger [s].
    """

    source: EStopSource
    reason: str
    time: float

    def __post_init__(self) -> None:
        if not isinstance(self.source, EStopSource):
            raise EStopError(
                f"EStopRecord.source must be one of {[s.value for s in EStopSource]}, got {safe_repr(self.source)}"
            )
        if not isinstance(self.reason, str):
            raise EStopError(f"EStopRecord.reason must be a str, got {safe_repr(self.reason)}")
        t = as_float(self.time)  # unknown (the clock failed): NaN
        object.__setattr__(self, "time", t if math.isfinite(t) else math.nan)


class EStopLatch:
    """A thread-safe e-stop latch.

    Args:
        max_history: how many triggers to keep (the first one of a latch period is always kept).
        clock: monotonic clock [s] used to stamp triggers.
    """

    def __init__(self, max_history: int = 100, clock: Callable[[], float] = time.monotonic) -> None:
        if isinstance(max_history, bool) or not isinstance(max_history, int) or max_history < 1:
            raise EStopError(f"max_history must be an int >= 1, got {safe_repr(max_history)}")
        self._clock = clock
        self._lock = threading.Lock()
        self._event = threading.Event()
        self._first: EStopRecord | None = None
        self._history: deque[EStopRecord] = deque(maxlen=max_history)
        self._listeners: list[Callable[[EStopRecord], None]] = []
        self._listener_errors = 0
        self._resets: list[tuple[str, EStopRecord]] = []

    def trigger(self, source: EStopSource, reason: str) -> bool:
        """Latch the e-stop. Returns True if this call latched it (False if it was already triggered).

        Never raises for bad arguments: an invalid ``source`` is recorded as ``UNKNOWN``, ``reason`` as text.
        """
        src = source if isinstance(source, EStopSource) else EStopSource.UNKNOWN
        try:
            text = reason if isinstance(reason, str) else repr(reason)
        except Exception:  # a hostile __repr__ must not prevent the trigger
            text = "<unprintable reason>"
        try:
            t = as_float(self._clock())
        except Exception:  # the clock itself failed
            t = math.nan
        rec = EStopRecord(src, text, t)
        with self._lock:
            first = self._first is None
            if first:
                self._first = rec
            self._history.append(rec)
            self._event.set()
            listeners = tuple(self._listeners)
        for cb in listeners:
            try:
                cb(rec)
            except Exception:
                with self._lock:
                    self._listener_errors += 1
        return first

    @property
    def is_triggered(self) -> bool:
        """True from the first trigger until the next reset (lock-free read)."""
        return self._event.is_set()

    @property
    def record(self) -> EStopRecord | None:
        """The first trigger since the last reset, or None."""
        with self._lock:
            return self._first

    @property
    def reason(self) -> str | None:
        """``"<source>: <reason>"`` of the first trigger since the last reset, or None."""
        rec = self.record
        return None if rec is None else f"{rec.source.value}: {rec.reason}"

    @property
    def history(self) -> tuple[EStopRecord, ...]:
        """The most recent triggers (all latch periods), oldest first."""
        with self._lock:
            return tuple(self._history)

    @property
    def listener_errors(self) -> int:
        """How many listener calls raised."""
        with self._lock:
            return self._listener_errors

    @property
    def resets(self) -> tuple[tuple[str, EStopRecord], ...]:
        """Every reset: (operator acknowledgement, the first trigger it cleared)."""
        with self._lock:
            return tuple(self._resets)

    def wait(self, timeout: float | None = None) -> bool:
        """Block until triggered or ``timeout`` [s] passes; True when triggered."""
        return self._event.wait(timeout)

    def add_listener(self, callback: Callable[[EStopRecord], None]) -> None:
        """Call ``callback(record)`` on every trigger (in the triggering thread; keep it cheap)."""
        if not callable(callback):
            raise EStopError(f"listener must be callable, got {safe_repr(callback)}")
        with self._lock:
            self._listeners.append(callback)

    def violation(self) -> Violation | None:
        """``ESTOP`` violation while triggered (value 1, bound 0), else None."""
        rec = self.record if self.is_triggered else None
        if rec is None:
            return None
        return Violation(ViolationKind.ESTOP, 1.0, 0.0, None, f"e-stop from {rec.source.value}: {rec.reason}")

    def reset(self, operator_ack: str) -> EStopRecord | None:
        """Clear the latch. ``operator_ack`` names who acknowledged and why (non-empty text).

        Returns the first trigger that was cleared, or None if the latch was not triggered.

        Raises:
            EStopError: the acknowledgement is missing or empty.
        """
        if not isinstance(operator_ack, str) or not operator_ack.strip():
            raise EStopError(
                f"an e-stop reset needs a non-empty operator acknowledgement string, got {safe_repr(operator_ack)}"
            )
        with self._lock:
            first = self._first
            if first is None:
                return None
            self._resets.append((operator_ack.strip(), first))
            self._first = None
            self._event.clear()
            return first
