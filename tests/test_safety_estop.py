"""The e-stop latch under threads, and the watchdogs."""

from __future__ import annotations

import math
import threading

import pytest

from safety import (
    DeadlineCounter,
    EStopError,
    EStopLatch,
    EStopRecord,
    EStopSource,
    SafetyError,
    StateWatchdog,
    ViolationKind,
)


def test_latch_basics() -> None:
    latch = EStopLatch()
    assert not latch.is_triggered and latch.reason is None and latch.violation() is None
    assert latch.trigger(EStopSource.CLI, "operator typed estop") is True
    assert latch.trigger(EStopSource.ZENOH, "second") is False
    assert latch.is_triggered and latch.reason == "cli: operator typed estop"
    v = latch.violation()
    assert v is not None and v.kind is ViolationKind.ESTOP and "operator typed estop" in v.message
    with pytest.raises(EStopError, match="acknowledgement"):
        latch.reset("")
    with pytest.raises(EStopError):
        latch.reset(None)  # type: ignore[arg-type]
    assert latch.is_triggered
    cleared = latch.reset("op B: area clear")
    assert cleared is not None and cleared.source is EStopSource.CLI
    assert not latch.is_triggered and latch.resets[0][0] == "op B: area clear"
    assert latch.reset("again") is None
    assert [r.reason for r in latch.history] == ["operator typed estop", "second"]


def test_trigger_never_refuses() -> None:
    latch = EStopLatch()
    assert latch.trigger("zenoh", 42)  # type: ignore[arg-type]
    rec = latch.record
    assert rec is not None and rec.source is EStopSource.UNKNOWN and rec.reason == "42"

    def broken_clock() -> float:
        raise OSError("clock gone")

    latch2 = EStopLatch(clock=broken_clock)
    assert latch2.trigger(EStopSource.INTERNAL, "x") and latch2.is_triggered
    rec2 = latch2.record
    assert rec2 is not None and math.isnan(rec2.time)


def test_concurrent_triggers_latch_once() -> None:
    latch = EStopLatch(max_history=1000)
    seen: list[EStopRecord] = []
    latch.add_listener(seen.append)
    firsts: list[bool] = []
    lock = threading.Lock()
    barrier = threading.Barrier(8)

    def worker(k: int) -> None:
        barrier.wait()
        for i in range(50):
            r = latch.trigger(EStopSource.WATCHDOG, f"{k}-{i}")
            with lock:
                firsts.append(r)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert firsts.count(True) == 1 and len(firsts) == 400
    assert len(latch.history) == 400 and len(seen) == 400
    assert latch.record == latch.history[0]


def test_wait_wakes_on_trigger_from_another_thread() -> None:
    latch = EStopLatch()
    assert latch.wait(0.01) is False
    woke = threading.Event()

    def waiter() -> None:
        if latch.wait(5.0):
            woke.set()

    th = threading.Thread(target=waiter)
    th.start()
    threading.Timer(0.05, lambda: latch.trigger(EStopSource.OPERATOR, "pendant")).start()
    th.join(5.0)
    assert woke.is_set()


def test_listener_errors_do_not_untrigger() -> None:
    latch = EStopLatch()

    def bad(rec: EStopRecord) -> None:
        raise RuntimeError("listener broke")

    calls: list[EStopRecord] = []
    latch.add_listener(bad)
    latch.add_listener(calls.append)
    latch.trigger(EStopSource.SUPERVISOR, "violation")
    assert latch.is_triggered and latch.listener_errors == 1 and len(calls) == 1
    with pytest.raises(EStopError):
        latch.add_listener(42)  # type: ignore[arg-type]


def test_trigger_and_reset_race_is_consistent() -> None:
    latch = EStopLatch(max_history=10)
    stop = threading.Event()
    failures: list[BaseException] = []

    def run(fn: object) -> None:
        try:
            while not stop.is_set():
                fn()  # type: ignore[operator]
        except BaseException as e:  # pragma: no cover - reported below
            failures.append(e)

    ts = [
        threading.Thread(target=run, args=(lambda: latch.trigger(EStopSource.ZENOH, "spam"),)),
        threading.Thread(target=run, args=(lambda: latch.reset("op"),)),
    ]
    for t in ts:
        t.start()
    for _ in range(5000):
        _ = latch.is_triggered, latch.reason, latch.history
    stop.set()
    for t in ts:
        t.join()
    assert not failures
    # quiescent: flag and record agree, and a trigger still latches
    assert latch.is_triggered == (latch.record is not None)
    latch.reset("op")
    assert not latch.is_triggered and latch.record is None
    latch.trigger(EStopSource.CLI, "final")
    assert latch.is_triggered and latch.reason == "cli: final"
    assert len(latch.resets) >= 1 and all(ack == "op" for ack, _ in latch.resets)


# --------------------------------------------------------------------------- watchdogs
def test_state_watchdog() -> None:
    wd = StateWatchdog(0.25)
    assert wd.expired(0.0) and wd.age(0.0) == math.inf  # fail closed before the first state
    wd.feed(1.0)
    assert wd.violation(1.1) is None
    assert not wd.expired(1.25) and wd.expired(1.2500001)
    v = wd.violation(1.5)
    assert v is not None and v.kind is ViolationKind.STALE_STATE and v.bound == 0.25 and v.value == 0.5
    wd.feed(0.5)  # older than the newest: ignored
    wd.feed(math.nan)  # ignored: cannot keep it alive
    assert wd.last_received == 1.0
    assert wd.expired(math.nan)
    wd.reset()
    assert wd.expired(1.0)
    with pytest.raises(SafetyError):
        StateWatchdog(0.0)


def test_state_watchdog_fed_from_a_thread() -> None:
    wd = StateWatchdog(1.0)
    done = threading.Event()

    def feeder() -> None:
        for i in range(10000):
            wd.feed(float(i))
        done.set()

    th = threading.Thread(target=feeder)
    th.start()
    while not done.is_set():
        wd.expired(5000.0)
    th.join()
    assert wd.last_received == 9999.0 and not wd.expired(10000.0)


def test_deadline_counter() -> None:
    dc = DeadlineCounter(max_misses=2)
    assert not dc.record(False) and not dc.record(False)
    assert not dc.record(True)  # reset by a met deadline
    assert not dc.record(False) and not dc.record(False)
    assert dc.record(False) and dc.tripped  # third consecutive miss > 2
    assert dc.record(True) and dc.tripped  # latched
    v = dc.violation()
    assert v is not None and v.kind is ViolationKind.DEADLINE and v.value == 3 and v.bound == 2
    assert dc.total_misses == 5
    dc.reset()
    assert not dc.tripped and dc.violation() is None
    zero = DeadlineCounter(0)
    assert zero.record(False)
    for bad in (-1, 1.5, True):
        with pytest.raises(SafetyError):
            DeadlineCounter(bad)  # type: ignore[arg-type]
