"""Real-time scheduling of one thread (hardware.realtime) and the control loop's use of it.

The kernel is asked for real: a thread that asks for SCHED_FIFO either gets it (then the kernel reports that
policy and priority for that thread, and for no other) or is refused (then its policy is unchanged and the
result says why). Which of the two happens depends on the machine's privileges; both are asserted.
"""

from __future__ import annotations

import os
import threading
from typing import Any

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from hardware.errors import HardwareError
from hardware.realtime import RealtimeResult, RealtimeStatus, fifo_priority_range, make_thread_realtime
from runtime.cell_config import load_cell_config
from runtime.errors import ConfigError
from runtime.executor.errors import ExecutorError
from runtime.executor.streaming_loop import LoopSettings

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
