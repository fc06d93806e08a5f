"""A held key from a stream of key events: the terminal's dead-man switch for the cautery enable.

A terminal does not report key-up. While a key is held down it repeats (the auto-repeat: a first repeat after
a delay of ~0.25–0.66 s, then ~25–33 per second), and when it is let go the repeats stop. So a key counts as
*held* only while a run of repeats is arriving: consecutive events at most ``repeat_gap_s`` apart but at
least ``min_gap_s`` (no auto-repeat is faster: closer events are a paste or a queued burst, and start the run
again), the run lasting at least ``min_run_s`` so far, and its last event at most ``repeat_gap_s`` old. A tap,
a double tap or a burst of pasted characters never holds; letting go releases within ``repeat_gap_s``. The
reader breaks the run on anything else (:meth:`KeyHold.reset`: another key, several bytes in one read).

Safety over convenience: the enable starts about one auto-repeat delay plus ``min_run_s`` after the key goes
down, and a terminal whose auto-repeat is off, or slower than ``1 / repeat_gap_s``, cannot hold it at all.

:class:`KeyHold` is the pure rule (times in, held or not out), tested alone; the terminal reader that feeds it
is :class:`runtime.trial.terminal_hold_key.TerminalHoldKey`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from runtime.errors import OperatorInputError

__all__ = ["DEFAULT_MIN_GAP_S", "DEFAULT_MIN_RUN_S", "DEFAULT_REPEAT_GAP_S", "KeyHold", "KeyHoldTiming"]

DEFAULT_REPEAT_GAP_S = 0.15
"""Longest gap between two key events of a held key [s]: covers an auto-repeat of ≥ 7 per second (common
defaults repeat 25–33 per second, every 30–40 ms), and is how long energy may outlast the operator's release."""

DEFAULT_MIN_RUN_S = 0.1
"""Shortest run of repeats that counts as held [s] (≈ 3–4 repeats at common rates)."""

DEFAULT_MIN_GAP_S = 0.01
"""Shortest gap between two events of a held key [s]: an auto-repeat of at most 100 per second."""


def _seconds(name: str, v: object, low: float, high: float) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (low <= v <= high):
        raise OperatorInputError(f"KeyHoldTiming.{name} must be a number of seconds within [{low}, {high}], got {v!r}")
    return float(v)


@dataclass(frozen=True)
class KeyHoldTiming:
    """How a held key is told from taps.

    Args:
        repeat_gap_s: longest gap between consecutive events of a held key, and the longest time since the
            last one [s], within [0.02, 0.5].
        min_run_s: shortest run of such events that counts as held [s], within [0.05, 2] (a run of at least
            two repeats: a single event never holds).
        min_gap_s: shortest gap between consecutive events of a held key [s], within [0.001, 0.02] and below
            ``repeat_gap_s``.
    """

    repeat_gap_s: float = DEFAULT_REPEAT_GAP_S
    min_run_s: float = DEFAULT_MIN_RUN_S
    min_gap_s: float = DEFAULT_MIN_GAP_S

    def __post_init__(self) -> None:
        object.__setattr__(self, "repeat_gap_s", _seconds("repeat_gap_s", self.repeat_gap_s, 0.02, 0.5))
        object.__setattr__(self, "min_run_s", _seconds("min_run_s", self.min_run_s, 0.05, 2.0))
        object.__setattr__(self, "min_gap_s", _seconds("min_gap_s", self.min_gap_s, 0.001, 0.02))


class KeyHold:
    """The held-key rule over key event times (monotonic [s]).

    :meth:`press` is called by the reader for every event of the key, :meth:`held` by the control loop every
    cycle (no lock: the run is one tuple, replaced whole). An event earlier than the last one (a clock that
    went back) or a time that is not a finite number forgets the run: it must be built again.
    """

    def __init__(self, timing: KeyHoldTiming | None = None) -> None:
        self.timing = timing if timing is not None else KeyHoldTiming()
        self._gap = self.timing.repeat_gap_s
        self._min_run = self.timing.min_run_s
        self._min_gap = self.timing.min_gap_s
        self._run: tuple[float, float] | None = None  # (first, last) event of the current run [s]

    def press(self, t: float) -> None:
        """One event of the key at monotonic time ``t`` [s]."""
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
            self._run = None
            return
        t = float(t)
        run = self._run
        if run is None:
            self._run = (t, t)
        elif t < run[1]:
            self._run = None
        elif self._min_gap <= t - run[1] <= self._gap:
            self._run = (run[0], t)
        else:  # too soon (a paste, a burst) or after a gap (the first repeat after the delay): a new run starts
            self._run = (t, t)

    def held(self, now: float) -> bool:
        """True while the key repeats: a run of events ``min_gap_s``..``repeat_gap_s`` apart, lasting
        ≥ ``min_run_s``, whose last event is ≤ ``repeat_gap_s`` before ``now`` (monotonic [s]). False for a
        ``now`` before it and for one that is not a number."""
        return self._judge(self._run, now)

    def held_now(self, clock: Callable[[], float]) -> bool:
        """:meth:`held` at ``clock()``, read after the run: an event the reader stamps in between cannot make
        ``now`` look earlier than the last event (a one-cycle flicker off)."""
        run = self._run
        return self._judge(run, clock())

    def _judge(self, run: tuple[float, float] | None, now: float) -> bool:
        if run is None:
            return False
        first, last = run
        try:
            since = now - last
        except TypeError:
            return False
        return last - first >= self._min_run and 0.0 <= since <= self._gap

    def reset(self) -> None:
        """Forget every event: not held until the key repeats again."""
        self._run = None
