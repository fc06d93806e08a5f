"""Real-time scheduling of one thread (hardware.realtime) and the control loop's use of it.

The kernel is asked for real: a thread that asks for SCHED_FIFO either gets it (then the kernel reports that
policy and priority for that thread, and for no other) or is refused (then its policy is unchanged and the
result says why). Which of the two happens depends on the machine's privileges; both are asserted.
"""

from __future__ import annotations

import dataclasses
import os
import threading
import time
from typing import Any

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from hardware.errors import HardwareError
from hardware.realtime import (
    ZENOH_CALLBACK_THREAD,
    ZENOH_RUNTIME_THREADS,
    RaisedThreads,
    RealtimeResult,
    RealtimeStatus,
    fifo_priority_range,
    io_threads,
    make_thread_realtime,
    mark_io_thread,
    raise_threads,
    zenoh_threads,
)
from hardware.zenoh_session import ZenohEndpoints, open_session
from runtime.cell_config import load_cell_config
from runtime.errors import ConfigError
from runtime.executor import streaming_loop
from runtime.executor.errors import ExecutorError
from runtime.executor.streaming_loop import LoopSettings
from tests.conftest import fifo_permitted, free_port

pytestmark = pytest.mark.skipif(not hasattr(os, "SCHED_FIFO"), reason="SCHED_FIFO is Linux-only")


def _in_thread(priority: int | None) -> tuple[RealtimeResult, int, int]:
    """(result, policy, priority) as the kernel reports them for a new thread after the request."""
    out: dict[str, Any] = {}

    def body() -> None:
        out["result"] = make_thread_realtime(priority)
        out["policy"] = os.sched_getscheduler(0)
        out["priority"] = os.sched_getparam(0).sched_priority

    t = threading.Thread(target=body)
    t.start()
    t.join(5.0)
    return out["result"], out["policy"], out["priority"]


def test_the_range_is_the_kernels() -> None:
    assert fifo_priority_range() == (
        os.sched_get_priority_min(os.SCHED_FIFO),
        os.sched_get_priority_max(os.SCHED_FIFO),
    )


def test_a_request_is_applied_to_the_calling_thread_only_or_refused_with_the_reason() -> None:
    before = os.sched_getscheduler(0)
    res, policy, prio = _in_thread(17)
    assert res.priority == 17
    assert res.status is (RealtimeStatus.APPLIED if fifo_permitted() else RealtimeStatus.NOT_PERMITTED), res
    if res.status is RealtimeStatus.APPLIED:
        assert (policy, prio) == (os.SCHED_FIFO, 17)
        assert res.summary() == "SCHED_FIFO 17"
    else:
        assert res.status is RealtimeStatus.NOT_PERMITTED, res
        assert policy == before and res.detail and "not_permitted" in res.summary()
    assert os.sched_getscheduler(0) == before  # this (the calling test's) thread is untouched


def test_none_leaves_the_thread_alone() -> None:
    before = os.sched_getscheduler(0)
    res, policy, _ = _in_thread(None)
    assert res.status is RealtimeStatus.NOT_REQUESTED and res.priority is None
    assert policy == before


def test_a_refusal_by_the_kernel_is_reported_not_raised(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    res = make_thread_realtime(50)
    assert res.status is RealtimeStatus.NOT_PERMITTED and not res.applied
    assert "Operation not permitted" in res.detail and "SCHED_FIFO 50" in res.summary()


@given(st.one_of(st.integers(), st.floats(), st.booleans(), st.text(max_size=3), st.none()))
def test_only_an_integer_priority_in_range_is_taken(value: object) -> None:
    lo, hi = fifo_priority_range()
    valid = value is None or (isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi)
    assume(not valid)  # applying a valid one here would change this test thread's policy: tested above
    with pytest.raises(HardwareError, match="priority") as e:
        make_thread_realtime(value)  # type: ignore[arg-type]
    assert str(lo) in str(e.value) or "integer" in str(e.value)


@given(st.one_of(st.integers(-5, 120), st.floats(), st.booleans()))
def test_loop_settings_validate_the_priority(value: object) -> None:
    lo, hi = fifo_priority_range()
    ok = isinstance(value, int) and not isinstance(value, bool) and lo <= value <= hi
    if ok:
        assert LoopSettings(rate_hz=200.0, realtime_priority=value).realtime_priority == value  # type: ignore[arg-type]
    else:
        with pytest.raises(ExecutorError, match="realtime_priority"):
            LoopSettings(rate_hz=200.0, realtime_priority=value)  # type: ignore[arg-type]


def test_the_cell_config_asks_for_the_controller_managers_priority_and_checks_it() -> None:
    cfg = load_cell_config("sim")
    assert cfg.control.realtime_priority == 50
    assert load_cell_config("sim").with_overrides(control={"realtime_priority": None}).control.realtime_priority is None
    for bad in (0, 100, "high"):
        with pytest.raises(ConfigError, match="realtime_priority"):
            load_cell_config("sim").with_overrides(control={"realtime_priority": bad})


# ------------------------------------------------------------------ other threads: raise_threads, zenoh_threads
_RESET = getattr(os, "SCHED_RESET_ON_FORK", 0)


def _kernel_says(tid: int) -> tuple[int, int]:
    """(policy without the reset-on-fork flag, priority) as the kernel reports them for thread ``tid``."""
    return os.sched_getscheduler(tid) & ~_RESET, os.sched_getparam(tid).sched_priority


def _waiting_thread(name: str = "waiter") -> tuple[threading.Thread, threading.Event, int]:
    go = threading.Event()
    t = threading.Thread(target=go.wait, name=name, daemon=True)
    t.start()
    assert t.native_id is not None
    return t, go, t.native_id


def test_raise_threads_raises_each_named_thread_and_restore_puts_it_back() -> None:
    t, go, tid = _waiting_thread()
    before = _kernel_says(tid)
    me = _kernel_says(threading.get_native_id())
    try:
        raised = raise_threads({tid: "waiter"}, 23)
        assert bool(raised.raised) is fifo_permitted(), raised  # the kernel's answer, asked apart
        if raised.raised:  # permitted here: the kernel reports the policy for that thread, and no other
            assert dict(raised.raised) == {tid: "waiter"} and not raised.refused
            assert _kernel_says(tid) == (os.SCHED_FIFO, 23)
            assert os.sched_getscheduler(tid) & _RESET == _RESET  # what it starts does not inherit real time
            assert raised.summary() == "1 I/O threads at SCHED_FIFO 23" and raised.previous[tid] == before
        else:  # refused: reported with the reason, the thread left as it was
            assert tid in raised.refused and "waiter" in raised.refused[tid] and "refused" in raised.summary()
        assert _kernel_says(threading.get_native_id()) == me
        raised.restore()
        assert _kernel_says(tid) == before
        raised.restore()  # idempotent
        assert _kernel_says(tid) == before
    finally:
        go.set()
        t.join(5.0)


def test_two_overlapping_raises_put_a_thread_back_only_when_both_are_restored() -> None:
    """One loop closing while the next starts: the second raise must not record the first's SCHED_FIFO as the
    policy to put back (the thread would stay real-time for good)."""
    t, go, tid = _waiting_thread()
    before = _kernel_says(tid)
    try:
        first = raise_threads({tid: "waiter"}, 23)
        second = raise_threads({tid: "waiter"}, 23)
        assert bool(first.raised) is bool(second.raised) is fifo_permitted(), (first, second)
        if not first.raised:
            assert tid in first.refused and tid in second.refused  # not permitted here: nothing to hold
            return
        assert first.previous == second.previous == {tid: before}
        first.restore()  # the first loop ends: the second still runs, the thread stays raised
        assert _kernel_says(tid) == (os.SCHED_FIFO, 23)
        second.restore()
        assert _kernel_says(tid) == before
    finally:
        go.set()
        t.join(5.0)


def test_a_thread_that_has_ended_is_refused_not_raised_and_restore_skips_it() -> None:
    t, go, tid = _waiting_thread()
    go.set()
    t.join(5.0)
    deadline = time.monotonic() + 5.0
    while os.path.isdir(f"/proc/self/task/{tid}") and time.monotonic() < deadline:
        time.sleep(0.01)  # until the kernel has reaped the thread
    assert not os.path.isdir(f"/proc/self/task/{tid}")
    raised = raise_threads({tid: "gone"}, 23)
    assert not raised.raised and raised.refused == {tid: "gone: not a live thread of this process"}
    raised.restore()  # nothing to put back, no error


def test_restore_leaves_a_reused_thread_id_alone() -> None:
    """A raised thread ends and its id is (as if) reused by a new thread: restore must not touch the new one."""
    t, go, tid = _waiting_thread()
    try:
        raised = raise_threads({tid: "waiter"}, 23)
        assert bool(raised.raised) is fifo_permitted(), raised
        if not raised.raised:
            return  # not permitted here: nothing raised, nothing to put back (tested above)
        # the same id, another start time: what restore sees once the thread has ended and its id is reused
        forged = dataclasses.replace(raised, starts={tid: raised.starts[tid] + 1}, _restored=[])
        forged.restore()
        assert _kernel_says(tid) == (os.SCHED_FIFO, 23)  # not this thread: left as it is
        raised.restore()
        assert _kernel_says(tid)[0] != os.SCHED_FIFO
    finally:
        go.set()
        t.join(5.0)


@pytest.mark.parametrize("bad", [0, 100, 2.5, True, "49", None])
def test_raise_threads_validates_the_priority(bad: object) -> None:
    with pytest.raises(HardwareError, match="priority of the I/O threads"):
        raise_threads({}, bad)  # type: ignore[arg-type]


def test_zenoh_threads_are_zenohs_runtime_and_callback_threads_and_nothing_else() -> None:
    t, go, tid = _waiting_thread("rx-main")  # a name like a zenoh runtime's, but not <runtime>-<index>
    port = free_port()
    session = open_session(ZenohEndpoints(listen=(f"tcp/127.0.0.1:{port}",)))
    try:
        got = threading.Event()
        sub = session.declare_subscriber("test/realtime/zenoh_threads", lambda _s: got.set())
        session.put("test/realtime/zenoh_threads", b"x")
        assert got.wait(5.0)
        found = zenoh_threads()
        names = set(found.values())
        assert any(n.endswith(ZENOH_CALLBACK_THREAD) for n in names), names
        assert any(n.split("-")[0] in ZENOH_RUNTIME_THREADS for n in names), names
        assert threading.get_native_id() not in found and tid not in found  # ours are never picked
        sub.undeclare()
    finally:
        session.close()  # type: ignore[no-untyped-call]
        go.set()
        t.join(5.0)


def test_a_marked_thread_is_an_io_thread_while_it_lives() -> None:
    t, go, tid = _waiting_thread("helper-under-test")
    other, go_other, other_tid = _waiting_thread("not-marked")
    try:
        assert tid not in io_threads()
        mark_io_thread(t)
        mark_io_thread(t)  # twice is once
        found = io_threads()
        assert found.get(tid) == "helper-under-test"
        assert other_tid not in found  # only what was marked
    finally:
        go.set()
        go_other.set()
        t.join(5.0)
        other.join(5.0)
    assert tid not in io_threads()  # ended: left out


@pytest.mark.parametrize("bad", ["thread", 123, None])
def test_mark_io_thread_takes_only_a_thread(bad: object) -> None:
    with pytest.raises(HardwareError, match="expected a threading.Thread"):
        mark_io_thread(bad)  # type: ignore[arg-type]


def test_mark_io_thread_refuses_a_thread_not_started() -> None:
    with pytest.raises(HardwareError, match="'idle' has not been started"):
        mark_io_thread(threading.Thread(target=lambda: None, name="idle"))


def test_the_cautery_keepalive_is_marked_as_an_io_thread() -> None:
    from hardware.zenoh_cautery import ZenohCautery

    port = free_port()
    session = open_session(ZenohEndpoints(listen=(f"tcp/127.0.0.1:{port}",)))
    cautery = ZenohCautery(session=session, prefix="test_marked")
    before = set(threading.enumerate())
    try:
        cautery.connect()
        keepalive = [t for t in set(threading.enumerate()) - before if t.name == "cautery-keepalive"]
        assert len(keepalive) == 1, "connect started one keep-alive thread"
        assert io_threads().get(keepalive[0].native_id) == "cautery-keepalive"
    finally:
        cautery.disconnect()
        session.close()  # type: ignore[no-untyped-call]


def test_the_io_thread_priority_must_be_below_the_loops() -> None:
    assert LoopSettings(rate_hz=200.0, realtime_priority=50, io_thread_priority=49).io_thread_priority == 49
    assert LoopSettings(rate_hz=200.0, realtime_priority=None, io_thread_priority=49).io_thread_priority == 49
    for bad in (50, 60):
        with pytest.raises(ExecutorError, match="io_thread_priority must be below realtime_priority"):
            LoopSettings(rate_hz=200.0, realtime_priority=50, io_thread_priority=bad)
    for bad in (0, 100, 1.5, True):
        with pytest.raises(ExecutorError, match="io_thread_priority"):
            LoopSettings(rate_hz=200.0, io_thread_priority=bad)  # type: ignore[arg-type]
    cfg = load_cell_config("sim")
    assert cfg.control.io_thread_priority == 49 < cfg.control.realtime_priority  # type: ignore[operator]
    with pytest.raises(ConfigError, match="io_thread_priority .* must be below realtime_priority"):
        cfg.with_overrides(control={"realtime_priority": 45})
    lower = cfg.with_overrides(control={"realtime_priority": 45, "io_thread_priority": 44})
    assert lower.control.io_thread_priority == 44
    assert cfg.with_overrides(control={"io_thread_priority": None}).control.io_thread_priority is None


def test_the_io_threads_are_never_raised_above_a_loop_that_is_not_real_time(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[object, ...]] = []

    def fake_raise(*args: object) -> RaisedThreads:
        calls.append(args)
        return RaisedThreads(49, {}, {}, {}, {})

    monkeypatch.setattr(streaming_loop, "raise_threads", fake_raise)
    for refused in (
        RealtimeResult(RealtimeStatus.NOT_PERMITTED, 50, "Operation not permitted"),
        RealtimeResult(RealtimeStatus.UNSUPPORTED, 50, "no SCHED_FIFO"),
        RealtimeResult(RealtimeStatus.NOT_REQUESTED, None),
    ):
        raised, line = streaming_loop.raise_io_threads(refused, 49)
        assert raised is None and "the control loop is not real-time" in line
    raised, line = streaming_loop.raise_io_threads(RealtimeResult(RealtimeStatus.APPLIED, 50), None)
    assert raised is None and "no I/O thread priority requested" in line
    assert calls == []  # never asked the kernel
    raised, _ = streaming_loop.raise_io_threads(RealtimeResult(RealtimeStatus.APPLIED, 50), 49)
    assert len(calls) == 1 and calls[0][1] == 49
