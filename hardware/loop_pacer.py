"""The project's one loop-pacing utility: fixed-rate cycles on absolute deadlines.

``LoopPacer(rate_hz).wait()`` returns when the next deadline ``t0 + k / rate_hz`` is reached: it sleeps until
``spin_s`` before the deadline, then spins on the clock (Linux ``time.sleep`` overshoots by ~0.1 ms, more on a
loaded machine). Deadlines are absolute, so the loop does not drift. When a cycle overran by one or more whole
periods, the missed deadlines are skipped (no burst of catch-up cycles) and counted; the grid stays the same.

The sleep releases the interpreter lock (GIL); when the kernel wakes the thread, the thread must take the lock
back before it can run a line of Python, and another thread of the process that holds it — or that the kernel
preempted while holding it — makes the wake late whatever the thread's own priority. With the compiled
``hardware._precise_sleep`` (built with the package) and a ``CLOCK_MONOTONIC`` clock, the pacer sleeps to the
absolute deadline and reports, per cycle, that wait apart from the kernel's own lateness
(:attr:`CycleTiming.gil_wait`); without it (or with an injected clock or sleep) it uses ``time.sleep`` and the
wait is unknown (NaN).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hardware.errors import HardwareError
from hardware.value_checks import integer, real

try:
    from hardware import _precise_sleep
except ImportError:  # built optionally (setup.py): the pacer then falls back to time.sleep
    _precise_sleep = None  # type: ignore[assignment]

__all__ = ["CycleTiming", "PacerStats", "LoopPacer", "precise_sleep_available"]

_MONOTONIC = "clock_gettime(CLOCK_MONOTONIC)"


def precise_sleep_available() -> bool:
    """True when the compiled absolute-deadline sleep (``hardware._precise_sleep``) is built and importable."""
    return _precise_sleep is not None


def _is_monotonic(clock: Callable[[], float]) -> bool:
    """True when ``clock`` is ``time.monotonic`` or ``time.perf_counter`` and reads ``CLOCK_MONOTONIC``."""
    for name in ("monotonic", "perf_counter"):
        if clock is getattr(time, name):
            return time.get_clock_info(name).implementation == _MONOTONIC
    return False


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
        gil_wait: time from the kernel waking the thread out of the sleep to the thread holding the
            interpreter lock again [s], >= 0; 0.0 when the wait did not sleep (only spun); NaN when unknown (the
            pacer sleeps with ``time.sleep``: see :attr:`LoopPacer.measures_gil_wait`). Not included: the lock
            lost and retaken during the spin after the sleep (another thread can take it there when the
            interpreter's switch interval is shorter than ``spin_s``); that shows in ``lateness`` only.
    """

    index: int
    deadline: float
    wake: float
    period: float
    lateness: float
    missed: bool
    skipped: int
    gil_wait: float = math.nan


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
        gil_wait_p99, gil_wait_max: :attr:`CycleTiming.gil_wait` over the recorded cycles [s]; NaN when the
            pacer does not measure it.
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
    gil_wait_p99: float = math.nan
    gil_wait_max: float = math.nan

    def summary(self) -> str:
        """One line in milliseconds."""
        ms = 1e3
        return (
            f"{self.cycles} cycles at {self.rate_hz:g} Hz: period p50 {self.period_p50 * ms:.3f} ms, "
            f"p99 {self.period_p99 * ms:.3f} ms, max {self.period_max * ms:.3f} ms, min "
            f"{self.period_min * ms:.3f} ms; jitter std {self.jitter_std * ms:.3f} ms, max "
            f"{self.jitter_max * ms:.3f} ms; lateness p99 {self.lateness_p99 * ms:.3f} ms, max "
            f"{self.lateness_max * ms:.3f} ms; missed {self.missed}, skipped deadlines {self.skipped}; "
            + (
                "GIL wait after wake not measured"
                if math.isnan(self.gil_wait_max)
                else f"GIL wait after wake p99 {self.gil_wait_p99 * ms:.3f} ms, max {self.gil_wait_max * ms:.3f} ms"
            )
        )


class LoopPacer:
    """Paces a loop at ``rate_hz`` on absolute deadlines.

    Args:
        rate_hz: cycle rate [Hz], in (0, 10000].
        spin_s: how long before the deadline to stop sleeping and spin [s], in [0, period]. 0 = sleep only
            (cheap, ~0.1 ms late); 2e-4 suits a 1 kHz loop.
        miss_tolerance_s: lateness above which a cycle counts as missed [s]; default half a period.
        history: number of cycles kept for percentiles.
        clock, sleep: time source [s] and relative sleep function [s] (injectable for tests); default
            ``time.perf_counter`` and, when ``sleep`` is None, the compiled absolute-deadline sleep if it is built
            and ``clock`` reads ``CLOCK_MONOTONIC`` (``time.monotonic``, or ``time.perf_counter`` on Linux), else
            ``time.sleep``. Only the compiled sleep measures :attr:`CycleTiming.gil_wait`.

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
        sleep: Callable[[float], None] | None = None,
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
        precise = sleep is None and _precise_sleep is not None and _is_monotonic(clock)
        self._sleep_until = _precise_sleep.sleep_until if precise else None
        self._sleep = time.sleep if sleep is None else sleep
        self._history = int(history)
        self._periods = np.zeros(self._history)
        self._lateness = np.zeros(self._history)
        self._gil_waits = np.full(self._history, math.nan)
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

    def period_times(self) -> npt.NDArray[np.float64]:
        """:attr:`CycleTiming.period` of each recorded cycle [s], shape (min(cycles, history),) (ring order:
        cycle k at index k % history)."""
        return self._periods[: min(self._cycles, self._history)].copy()

    def gil_wait_times(self) -> npt.NDArray[np.float64]:
        """:attr:`CycleTiming.gil_wait` of each recorded cycle [s], shape (min(cycles, history),) (ring order:
        cycle k at index k % history)."""
        return self._gil_waits[: min(self._cycles, self._history)].copy()

    @property
    def measures_gil_wait(self) -> bool:
        """True when the pacer sleeps with the compiled sleep and so reports :attr:`CycleTiming.gil_wait`."""
        return self._sleep_until is not None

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
        gil_wait = 0.0 if self._sleep_until is not None else math.nan
        if remaining > self.spin_s:
            if self._sleep_until is not None:
                os_wake, resumed = self._sleep_until(deadline - self.spin_s)
                gil_wait = max(0.0, resumed - os_wake)
            else:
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
        self._gil_waits[i] = gil_wait
        index = k - 1
        self._cycles += 1
        self._missed += int(missed)
        self._skipped += skipped
        return CycleTiming(index, deadline, wake, period, lateness, missed, skipped, gil_wait)

    def stats(self) -> PacerStats:
        """Statistics of the cycles so far (percentiles over the last ``history`` cycles)."""
        n = min(self._cycles, self._history)
        if n == 0:
            raise HardwareError("loop pacer: no cycles recorded yet (call wait() first)")
        p = self._periods[:n]
        late = self._lateness[:n]
        gil = self._gil_waits[:n]
        known = gil[~np.isnan(gil)]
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
            gil_wait_p99=float(np.percentile(known, 99)) if known.size else math.nan,
            gil_wait_max=float(known.max()) if known.size else math.nan,
        )
