"""Watchdogs: the age of the newest arm state, and a counter of consecutive missed control deadlines."""

from __future__ import annotations

import math
import threading

from safety.errors import SafetyError
from safety.numeric import as_float, require_number, safe_repr
from safety.violation import Violation, ViolationKind

__all__ = ["StateWatchdog", "DeadlineCounter"]


class StateWatchdog:
    """Expires when no arm state has been received for longer than ``timeout``.

    ``feed`` is cheap and thread-safe (meant for the thread that receives states; it does not block on
    anything but a short lock). Fails closed: expired before the first feed, for a ``now`` that is not a
    finite number, and when the newest state's time lies more than ``future_tolerance`` after ``now`` (a
    time from another clock, e.g. the sender's stamp, must not keep it alive: feed local monotonic receive
    times only). A state time from the future therefore keeps it expired until :meth:`reset`.

    Args:
        timeout: largest allowed age of the newest state [s], finite and > 0.
        future_tolerance: how far the newest state's time may lie after ``now`` [s], finite and >= 0
            (a race between the receiving and the checking thread).
    """

    def __init__(self, timeout: float, future_tolerance: float = 1e-3) -> None:
        self.timeout = require_number("StateWatchdog timeout", timeout, "s", low=0.0, low_open=True)
        self.future_tolerance = require_number("StateWatchdog future_tolerance", future_tolerance, "s", low=0.0)
        self._last: float | None = None
        self._lock = threading.Lock()

    def feed(self, received: float) -> None:
        """Record that a state arrived at monotonic time ``received`` [s] (older times than the newest are
        ignored; a time that is not a finite number is ignored, so it cannot keep the watchdog alive)."""
        t = as_float(received)
        if not math.isfinite(t):
            return
        with self._lock:
            if self._last is None or t > self._last:
                self._last = t

    @property
    def last_received(self) -> float | None:
        """Monotonic time of the newest state [s], or None before the first."""
        with self._lock:
            return self._last

    def age(self, now: float) -> float:
        """Age of the newest state at ``now`` [s]; +inf before the first state, NaN for a ``now`` that is not
        a number, negative for a state from the future."""
        last = self.last_received
        return math.inf if last is None else as_float(now) - last

    def expired(self, now: float) -> bool:
        """True unless a state arrived within ``timeout`` before ``now`` [s] (and not more than
        ``future_tolerance`` after it); True for NaN."""
        age = self.age(now)
        return not (-self.future_tolerance <= age <= self.timeout)

    def violation(self, now: float) -> Violation | None:
        """``STALE_STATE`` with the age and the bound it breaks when expired at ``now`` [s], else None
        (NON_FINITE for a ``now`` that is not a finite number)."""
        if not self.expired(now):
            return None
        age = self.age(now)
        if math.isnan(age):
            return Violation(ViolationKind.NON_FINITE, age, self.timeout, None, f"watchdog time is {safe_repr(now)}")
        if age < 0.0:
            return Violation(
                ViolationKind.STALE_STATE,
                age,
                -self.future_tolerance,
                None,
                f"newest arm state is {-age:.6g} s in the future (tolerance {self.future_tolerance:.3g} s)",
            )
        return Violation(
            ViolationKind.STALE_STATE,
            age,
            self.timeout,
            None,
            f"no arm state for {age:.6g} s (timeout {self.timeout:.6g} s)",
        )

    def reset(self) -> None:
        """Forget every state (expired until the next feed)."""
        with self._lock:
            self._last = None


class DeadlineCounter:
    """Trips after more than ``max_misses`` consecutive missed control deadlines; stays tripped until reset.

    Args:
        max_misses: consecutive misses tolerated [-], >= 0 (0: the first miss trips).
    """

    def __init__(self, max_misses: int) -> None:
        if isinstance(max_misses, bool) or not isinstance(max_misses, int) or max_misses < 0:
            raise SafetyError(f"DeadlineCounter max_misses must be an int >= 0, got {safe_repr(max_misses)}")
        self.max_misses = max_misses
        self._consecutive = 0
        self._total = 0
        self._tripped = False
        self._misses_at_trip = 0
        self._lock = threading.Lock()

    def record(self, met: bool) -> bool:
        """Record one cycle (``met``: deadline held). True when the counter is (now or already) tripped."""
        with self._lock:
            if met:
                self._consecutive = 0
            else:
                self._consecutive += 1
                self._total += 1
                if self._consecutive > self.max_misses and not self._tripped:
                    self._tripped = True
                    self._misses_at_trip = self._consecutive
            return self._tripped

    @property
    def tripped(self) -> bool:
        with self._lock:
            return self._tripped

    @property
    def consecutive_misses(self) -> int:
        with self._lock:
            return self._consecutive

    @property
    def total_misses(self) -> int:
        with self._lock:
            return self._total

    def violation(self) -> Violation | None:
        """``DEADLINE`` with the consecutive misses and the allowed number when tripped, else None."""
        with self._lock:
            if not self._tripped:
                return None
            c = self._misses_at_trip
        return Violation(
            ViolationKind.DEADLINE,
            float(c),
            float(self.max_misses),
            None,
            f"{c} consecutive control deadlines missed (allowed {self.max_misses})",
        )

    def reset(self) -> None:
        """Clear the trip and the consecutive count (operator action)."""
        with self._lock:
            self._consecutive = 0
            self._tripped = False
            self._misses_at_trip = 0
