"""LoopPacer logic on an injected clock (absolute deadlines, skipping, statistics); a real-time sanity run."""

from __future__ import annotations

import math
import sys
import threading
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware import _precise_sleep
from hardware.errors import HardwareError
from hardware.loop_pacer import LoopPacer, precise_sleep_available


class FakeTime:
    """A clock that advances by ``tick`` per read and by the requested time (+ overshoot) per sleep."""

    def __init__(self, t0: float = 100.0, tick: float = 1e-6, overshoot: float = 5e-5) -> None:
        self.t = t0
        self.tick = tick
        self.overshoot = overshoot
        self.sleeps: list[float] = []

    def clock(self) -> float:
        self.t += self.tick
        return self.t

    def sleep(self, dt: float) -> None:
        assert dt >= 0
        self.sleeps.append(dt)
        self.t += dt + self.overshoot

    def work(self, dt: float) -> None:
        self.t += dt


def make(rate: float = 1000.0, spin: float = 2e-4, **kw: float) -> tuple[LoopPacer, FakeTime]:
    ft = FakeTime()
    return LoopPacer(rate, spin_s=spin, clock=ft.clock, sleep=ft.sleep, **kw), ft  # type: ignore[arg-type]


def test_deadlines_are_absolute_no_drift() -> None:
    pacer, ft = make(1000.0)
    pacer.start()
    t0 = ft.t
    for k in range(1, 2001):
        ft.work(0.0003 + 0.0004 * (k % 3) / 2)  # varying work inside the period
        timing = pacer.wait()
        assert timing.deadline == pytest.approx(t0 + k * 1e-3, abs=1e-9)
        assert 0.0 <= timing.lateness < 1e-5  # spin catches the deadline exactly (clock tick 1 µs)
        assert not timing.missed and timing.skipped == 0
    assert ft.t - t0 == pytest.approx(2.0, abs=1e-4)  # 2000 periods, no accumulated drift
    stats = pacer.stats()
    assert stats.cycles == 2000 and stats.missed == 0 and stats.skipped == 0
    assert stats.period_p50 == pytest.approx(1e-3, abs=2e-6)
    assert stats.jitter_max < 1e-5


def test_sleeps_until_spin_margin_then_spins() -> None:
    pacer, ft = make(100.0, spin=1e-3)
    pacer.start()
    pacer.wait()
    assert len(ft.sleeps) == 1
    assert ft.sleeps[0] == pytest.approx(1e-2 - 1e-3, abs=1e-5)


def test_overrun_skips_whole_periods_and_keeps_the_grid() -> None:
    pacer, ft = make(1000.0)
    pacer.start()
    t0 = ft.t
    pacer.wait()  # deadline k=1
    ft.work(3.5e-3)  # overrun: deadlines 2, 3, 4 pass
    timing = pacer.wait()
    assert timing.missed
    assert timing.skipped == 2  # k=2 and 3 skipped; k=4 returned late
    assert timing.index == 3
    assert timing.deadline == pytest.approx(t0 + 4e-3, abs=1e-9)
    assert timing.lateness == pytest.approx(0.5e-3, abs=1e-5)
    nxt = pacer.wait()
    assert nxt.deadline == pytest.approx(t0 + 5e-3, abs=1e-9) and not nxt.missed
    stats = pacer.stats()
    assert stats.missed == 1 and stats.skipped == 2


def test_late_less_than_a_period_is_missed_without_skipping() -> None:
    pacer, ft = make(1000.0, miss_tolerance_s=1e-4)
    pacer.start()
    pacer.wait()
    ft.work(1.3e-3)
    timing = pacer.wait()
    assert timing.skipped == 0 and timing.missed
    assert timing.lateness == pytest.approx(0.3e-3, abs=1e-5)


def test_first_wait_starts_the_pacer_and_reports_nominal_period() -> None:
    pacer, ft = make(500.0)
    timing = pacer.wait()
    assert timing.index == 0 and timing.period == pytest.approx(2e-3)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0.0, 3.0), min_size=1, max_size=200))
def test_never_runs_ahead_of_its_grid(work_in_periods: list[float]) -> None:
    """Whatever the work, every wake is at or after its deadline, on the grid, with indices increasing."""
    pacer, ft = make(1000.0)
    pacer.start()
    t0 = ft.t
    last_index = -1
    for w in work_in_periods:
        ft.work(w * 1e-3)
        timing = pacer.wait()
        assert timing.wake >= timing.deadline
        assert timing.index > last_index
        assert timing.index == last_index + 1 + timing.skipped
        k = timing.index + 1
        assert timing.deadline == pytest.approx(t0 + k * 1e-3, abs=1e-9)
        assert timing.lateness < 1e-3 + 1e-5  # never more than one period late after skipping
        last_index = timing.index


def test_period_times_are_the_ring_of_the_reported_periods() -> None:
    pacer, ft = make(1000.0, history=5)  # type: ignore[arg-type]
    assert pacer.period_times().size == 0
    reported = []
    for k in range(8):
        ft.work(0.0 if k != 3 else 1.6e-3)  # one overrun: that wait returns at once, 1.6 ms after the last
        reported.append(pacer.wait().period)
    ring = pacer.period_times()
    assert ring.shape == (5,)
    # cycle k at index k % 5: cycles 5, 6, 7 overwrote 0, 1, 2
    assert ring.tolist() == [reported[5], reported[6], reported[7], reported[3], reported[4]]
    assert ring[3] == pytest.approx(1.6e-3, abs=1e-5)
    ring[:] = -1.0  # a copy: the pacer's record is untouched
    assert pacer.period_times()[0] == reported[5]


def test_validation() -> None:
    with pytest.raises(HardwareError, match="rate"):
        LoopPacer(0.0)
    with pytest.raises(HardwareError, match="spin_s"):
        LoopPacer(1000.0, spin_s=2e-3)
    with pytest.raises(HardwareError, match="no cycles"):
        LoopPacer(100.0).stats()


def test_real_clock_sanity() -> None:
    """Real time: 40 cycles at 200 Hz take about 0.2 s (loose bounds: the machine is shared)."""
    pacer = LoopPacer(200.0, spin_s=2e-4)
    t0 = time.perf_counter()
    pacer.start()
    for _ in range(40):
        pacer.wait()
    elapsed = time.perf_counter() - t0
    assert 0.199 <= elapsed < 0.6
    assert pacer.stats().period_p50 == pytest.approx(5e-3, abs=1e-3)


# ------------------------------------------------------------------ the compiled sleep and the GIL wait it reports
def _gil_holder(seconds: float, started: threading.Event) -> None:
    """Pure Python for ``seconds`` [s]: holds the interpreter lock except when the switch interval forces a drop."""
    started.set()
    end = time.monotonic() + seconds
    x = 0
    while time.monotonic() < end:
        x += 1


def test_precise_sleep_is_built_and_used_by_default() -> None:
    assert precise_sleep_available(), "hardware/_precise_sleep*.so is not built (setup.py build_ext --inplace)"
    assert LoopPacer(1000.0, clock=time.monotonic).measures_gil_wait
    assert LoopPacer(1000.0).measures_gil_wait == (
        time.get_clock_info("perf_counter").implementation == "clock_gettime(CLOCK_MONOTONIC)"
    )
    # an injected clock or sleep: not the kernel's CLOCK_MONOTONIC deadline, so nothing measured (NaN)
    pacer, _ = make(1000.0)
    assert not pacer.measures_gil_wait
    pacer.start()
    assert math.isnan(pacer.wait().gil_wait)
    assert math.isnan(pacer.stats().gil_wait_max) and "not measured" in pacer.stats().summary()
    assert not LoopPacer(1000.0, clock=time.monotonic, sleep=time.sleep).measures_gil_wait


def test_sleep_until_wakes_at_the_absolute_deadline() -> None:
    deadline = time.monotonic() + 0.02
    os_wake, resumed = _precise_sleep.sleep_until(deadline)
    after = time.monotonic()
    assert deadline <= os_wake <= resumed <= after
    before = time.monotonic()
    os_wake, resumed = _precise_sleep.sleep_until(before - 1.0)  # a deadline already gone: returns at once
    assert before <= os_wake <= resumed < before + 0.5


@pytest.mark.parametrize("bad", [math.nan, math.inf, -1.0, "soon"])
def test_sleep_until_rejects_a_bad_deadline(bad: object) -> None:
    with pytest.raises((ValueError, TypeError), match="sleep_until: deadline must be"):
        _precise_sleep.sleep_until(bad)  # type: ignore[arg-type]


def test_gil_wait_is_told_apart_from_the_kernels_lateness() -> None:
    """A thread that holds the lock when the sleeper wakes: the sleeper's wait for it is reported as gil_wait
    (about the switch interval, 20 ms here); time.sleep would have shown it only as lateness."""
    previous = sys.getswitchinterval()
    sys.setswitchinterval(0.02)
    try:
        pacer = LoopPacer(50.0, spin_s=0.0, clock=time.monotonic)
        started = threading.Event()
        holder = threading.Thread(target=_gil_holder, args=(0.5, started))
        holder.start()
        started.wait()
        pacer.start()
        timing = pacer.wait()  # 20 ms period: wakes while the holder runs
        holder.join()
    finally:
        sys.setswitchinterval(previous)
    assert timing.gil_wait > 5e-3, timing
    assert timing.lateness >= timing.gil_wait - 1e-4  # the wait is part of the cycle's lateness
    assert pacer.stats().gil_wait_max == timing.gil_wait


def test_no_sleep_no_gil_wait() -> None:
    """A wait that only spins never released the lock: its gil_wait is 0.0, not NaN."""
    pacer = LoopPacer(1000.0, spin_s=1e-3, clock=time.monotonic)
    pacer.start()
    assert pacer.wait().gil_wait == 0.0
