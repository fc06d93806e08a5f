"""The project's one loop-pacing utility: fixed-rate cycles on absolute deadlines.

``LoopPacer(rate_hz).wait()`` returns when the next deadline ``t0 + k / rate_hz`` is reached: it sleeps until
``spin_s`` before the deadline, then spins on the clock (Linux ``time.sleep`` overshoots by ~0.1 ms, more on a
loaded machine). Deadlines are absolute, so the loop does not drift. When a cycle overran by one or more whole
periods, the missed deadlines are skipped (no burst of catch-up cycles) and counted; the grid stays the same.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hardware.errors import HardwareError
from hardware.value_checks import integer, real

__all__ = ["CycleTiming", "PacerStats", "LoopPacer"]


@dataclass(frozen=True)
class CycleTiming:
    """Timing of one cycle, as returned by :meth:`LoopPacer.wait`.

    Attributes:
        index: cycle number since :meth:`LoopPacer.start` (0 for the first wait; skips included).
        deadline: the deadline this wait aimed at [s, pacer clock].
        wake: the clock when wait returned [s].
        period: time since the previous wait returned [s] (the nominal period for the first cycle).
        lateness: ``wake - deadline`` [s], >= 0.
        missed: the cycle woke later than the pacer's miss tolerance after its deadline.
        skipped: deadlines skipped before this one because the previous cycle overran (>= 0).
    """

    index: int
    deadline: float
    wake: float
    period: float
    lateness: float
    missed: bool
    skipped: int


@dataclass(frozen=True)
class PacerStats:
    """Statistics over the recorded cycles (the latest ``history`` ones for percentiles).

    Attributes:
        rate_hz: nominal rate [Hz].
        cycles: waits since start.
        missed: cycles flagged missed.
        skipped: deadlines skipped in total.
        period_p50, period_p99, period_max, period_min: achieved period [s].
        jitter_std: standard deviation of the period [s].
        jitter_max: largest |period − nominal| [s].
        lateness_p99, lateness_max: lateness after the deadline [s].
    """

    rate_hz: float
    cycles: int
    missed: int
    skipped: int
    period_p50: float
    period_p99: float
    period_max: float
    period_min: float
    jitter_std: float
    jitter_max: float
    lateness_p99: float
    lateness_max: float

    def summary(self) -> str:
        """One line in milliseconds."""
        ms = 1e3
        return (
            f"{self.cycles} cycles at {self.rate_hz:g} Hz: period p50 {self.period_p50 * ms:.3f} ms, "
            f"p99 {self.period_p99 * ms:.3f} ms, max {self.period_max * ms:.3f} ms, min "
            f"{self.period_min * ms:.3f} ms; jitter std {self.jitter_std * ms:.3f} ms, max "
            f"{self.jitter_max * ms:.3f} ms; lateness p99 {self.lateness_p99 * ms:.3f} ms, max "
            f"{self.lateness_max * ms:.3f} ms; missed {self.missed}, skipped deadlines {self.skipped}"
        )


class LoopPacer:
    """Paces a loop at ``rate_hz`` on absolute deadlines.

    Args:
        rate_hz: cycle rate [Hz], in (0, 10000].
        spin_s: how long before the deadline to stop sleeping and spin [s], in [0, period]. 0 = sleep only
            (cheap, ~0.1 ms late); 2e-4 suits a 1 kHz loop.
        miss_tolerance_s: lateness above which a cycle counts as missed [s]; default half a period.
        history: number of cycles kept for percentiles.
        clock, sleep: time source [s] and sleep function (injectable for tests); defaults
            ``time.perf_counter`` and ``time.sleep``.

    Usage::

        pacer = LoopPacer(1000.0)
        pacer.start()
        while running:
            timing = pacer.wait()
            step(timing.period)
    """

    def __init__(
        self,
        rate_hz: float,
        spin_s: float = 2e-4,
        miss_tolerance_s: float | None = None,
        history: int = 100_000,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.rate_hz = real("loop rate", rate_hz, "Hz", low=0.0, high=10_000.0, low_open=True)
        self.period = 1.0 / self.rate_hz
        self.spin_s = real("spin_s (at most one period)", spin_s, "s", low=0.0, high=self.period)
        if miss_tolerance_s is None:
            self.miss_tolerance_s = 0.5 * self.period
        else:
            self.miss_tolerance_s = real("miss_tolerance_s", miss_tolerance_s, "s", low=0.0)
        history = integer("history [cycles]", history, low=1, high=100_000_000)
        self._clock = clock
        self._sleep = sleep
        self._history = int(history)
        self._periods = np.zeros(self._history)
        self._lateness = np.zeros(self._history)
        self._t0 = 0.0
        self._k = 0
        self._last_wake: float | None = None
        self._cycles = 0
        self._missed = 0
        self._skipped = 0
        self._started = False

    def start(self) -> None:
        """(Re)start: the first deadline is one period from now; statistics are cleared."""
        self._t0 = self._clock()
        self._k = 0
        self._last_wake = None
        self._cycles = self._missed = self._skipped = 0
        self._started = True

    @property
    def cycles(self) -> int:
        return self._cycles

    def wait(self) -> CycleTiming:
        """Block until the next deadline and report the cycle (starts the pacer on first use)."""
        if not self._started:
            self.start()
        now = self._clock()
        k = self._k + 1
        skipped = 0
        deadline = self._t0 + k * self.period
        if now - deadline >= self.period:
            # overran by whole periods: skip to the latest grid deadline not after now
            skipped = int((now - deadline) // self.period)
            k += skipped
            deadline = self._t0 + k * self.period
        remaining = deadline - now
        if remaining > self.spin_s:
            self._sleep(remaining - self.spin_s)
        wake = self._clock()
        while wake < deadline:
            wake = self._clock()
        self._k = k
        period = self.period if self._last_wake is None else wake - self._last_wake
        self._last_wake = wake
        lateness = wake - deadline
        missed = lateness > self.miss_tolerance_s or skipped > 0
        i = self._cycles % self._history
        self._periods[i] = period
        self._lateness[i] = lateness
        index = k - 1
        self._cycles += 1
        self._missed += int(missed)
        self._skipped += skipped
        return CycleTiming(index, deadline, wake, period, lateness, missed, skipped)

    def stats(self) -> PacerStats:
        """Statistics of the cycles so far (percentiles over the last ``history`` cycles)."""
        n = min(self._cycles, self._history)
        if n == 0:
            raise HardwareError("loop pacer: no cycles recorded yet (call wait() first)")
        p = self._periods[:n]
        late = self._lateness[:n]
        return PacerStats(
            rate_hz=self.rate_hz,
            cycles=self._cycles,
            missed=self._missed,
            skipped=self._skipped,
            period_p50=float(np.percentile(p, 50)),
            period_p99=float(np.percentile(p, 99)),
            period_max=float(p.max()),
            period_min=float(p.min()),
            jitter_std=float(p.std()),
            jitter_max=float(np.abs(p - self.period).max()),
            lateness_p99=float(np.percentile(late, 99)),
            lateness_max=float(late.max()),
        )
