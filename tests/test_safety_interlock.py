"""The cautery interlock: energy only when every condition holds; the stateful dead-man and re-arm rules."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safety import CauteryInterlock, Decision, InterlockReason, SafetyError, cautery_allowed

R = InterlockReason
MAX_D = 0.01


def allowed_args(**kw: object) -> dict[str, object]:
    args: dict[str, object] = dict(
        phase_is_cut=True,
        tip_to_target=0.004,
        max_distance=MAX_D,
        operator_enable_held=True,
        estop=False,
        supervisor_ok=True,
    )
    args.update(kw)
    return args


def test_all_conditions_allow() -> None:
    d = cautery_allowed(**allowed_args())  # type: ignore[arg-type]
    assert d.allowed and d.reasons == () and str(d) == "cautery allowed"


@pytest.mark.parametrize(
    "change, reason",
    [
        (dict(phase_is_cut=False), R.NOT_CUT_PHASE),
        (dict(tip_to_target=0.0101), R.TOO_FAR),
        (dict(tip_to_target=math.nan), R.DISTANCE_UNKNOWN),
        (dict(tip_to_target=-0.001), R.DISTANCE_UNKNOWN),
        (dict(tip_to_target=math.inf), R.DISTANCE_UNKNOWN),
        (dict(max_distance=math.nan), R.DISTANCE_UNKNOWN),
        (dict(max_distance=0.0), R.DISTANCE_UNKNOWN),
        (dict(operator_enable_held=False), R.ENABLE_NOT_HELD),
        (dict(estop=True), R.ESTOP),
        (dict(supervisor_ok=False), R.SUPERVISOR_FAULT),
        # fail closed on anything that is not a real bool
        (dict(phase_is_cut=1), R.NOT_CUT_PHASE),
        (dict(operator_enable_held="yes"), R.ENABLE_NOT_HELD),
        (dict(estop=None), R.ESTOP),
        (dict(estop=0), R.ESTOP),
        (dict(supervisor_ok=None), R.SUPERVISOR_FAULT),
        (dict(tip_to_target="near"), R.DISTANCE_UNKNOWN),
    ],
)
def test_each_condition_alone_denies(change: dict[str, object], reason: InterlockReason) -> None:
    d = cautery_allowed(**allowed_args(**change))  # type: ignore[arg-type]
    assert not d.allowed and d.reasons == (reason,) and reason.value in str(d)


def test_distance_bound() -> None:
    assert cautery_allowed(**allowed_args(tip_to_target=MAX_D)).allowed  # type: ignore[arg-type]
    d = cautery_allowed(**allowed_args(tip_to_target=np.nextafter(MAX_D, 1.0)))  # type: ignore[arg-type]
    assert d.reasons == (R.TOO_FAR,) and d.tip_to_target > d.max_distance
    assert cautery_allowed(**allowed_args(phase_is_cut=np.True_)).allowed  # type: ignore[arg-type]


@settings(max_examples=300, deadline=None)
@given(
    cut=st.sampled_from([True, False, None, 1]),
    dist=st.one_of(st.floats(-0.01, 0.05), st.sampled_from([math.nan, math.inf])),
    held=st.sampled_from([True, False, None]),
    estop=st.sampled_from([True, False, None]),
    sup=st.sampled_from([True, False, None]),
)
def test_allowed_iff_all_hold(cut: object, dist: float, held: object, estop: object, sup: object) -> None:
    d = cautery_allowed(cut, dist, MAX_D, held, estop, sup)  # type: ignore[arg-type]
    expect = cut is True and 0.0 <= dist <= MAX_D and held is True and estop is False and sup is True
    assert d.allowed == expect
    assert d.allowed == (d.reasons == ())
    assert len(set(d.reasons)) == len(d.reasons)


def test_decision_is_consistent() -> None:
    with pytest.raises(SafetyError):
        Decision(True, (R.ESTOP,))
    with pytest.raises(SafetyError):
        Decision(False, ())


# --------------------------------------------------------------------------- stateful wrapper
def test_dead_man_enable_expires() -> None:
    il = CauteryInterlock(MAX_D, enable_timeout=0.2)
    assert not il.allowed
    il.set_operator_enable(True, 10.0)
    assert il.evaluate(10.1, True, 0.002, False, True).allowed
    assert il.evaluate(10.2, True, 0.002, False, True).allowed  # exactly at the timeout
    d = il.evaluate(10.2001, True, 0.002, False, True)
    assert not d.allowed and R.ENABLE_STALE in d.reasons and R.ENABLE_NOT_HELD in d.reasons
    # a refresh alone does not re-energise: energy was cut while the enable was held → re-arm
    il.set_operator_enable(True, 10.25)
    d = il.evaluate(10.26, True, 0.002, False, True)
    assert d.reasons == (R.REARM_REQUIRED,)
    il.set_operator_enable(False, 10.27)
    il.set_operator_enable(True, 10.28)
    assert il.evaluate(10.29, True, 0.002, False, True).allowed


def test_rearm_after_a_fault_but_not_after_a_release() -> None:
    il = CauteryInterlock(MAX_D, enable_timeout=1.0)
    il.set_operator_enable(True, 0.0)
    assert il.evaluate(0.1, True, 0.002, False, True).allowed
    # tip drifts too far: energy cut; coming back is not enough
    assert il.evaluate(0.2, True, 0.02, False, True).reasons == (R.TOO_FAR,)
    assert il.evaluate(0.3, True, 0.002, False, True).reasons == (R.REARM_REQUIRED,)
    il.set_operator_enable(False, 0.35)
    assert il.evaluate(0.4, True, 0.002, False, True).reasons == (R.ENABLE_NOT_HELD,)
    il.set_operator_enable(True, 0.45)
    assert il.evaluate(0.5, True, 0.002, False, True).allowed
    # the operator releases: energy off; pressing again is enough (the release was the re-arm)
    il.set_operator_enable(False, 0.6)
    assert not il.evaluate(0.61, True, 0.002, False, True).allowed
    il.set_operator_enable(True, 0.62)
    assert il.evaluate(0.63, True, 0.002, False, True).allowed
    # supervisor fault, then deny(): needs a re-arm
    il.deny()
    assert il.evaluate(0.64, True, 0.002, False, True).reasons == (R.REARM_REQUIRED,)
    # the e-stop alone denies regardless of everything else
    il.set_operator_enable(False, 0.65)
    il.set_operator_enable(True, 0.66)
    assert il.evaluate(0.67, True, 0.002, True, True).reasons == (R.ESTOP,)


def test_construction_and_nan_time() -> None:
    with pytest.raises(SafetyError, match="max_distance"):
        CauteryInterlock(0.0)
    with pytest.raises(SafetyError, match="enable_timeout"):
        CauteryInterlock(MAX_D, enable_timeout=math.nan)
    il = CauteryInterlock(MAX_D)
    il.set_operator_enable(True, math.nan)  # a NaN time is not a press
    assert not il.evaluate(0.0, True, 0.0, False, True).allowed
    il.set_operator_enable(True, 1.0)
    assert not il.evaluate(math.nan, True, 0.0, False, True).allowed


def test_enable_from_another_thread() -> None:
    il = CauteryInterlock(MAX_D, enable_timeout=10.0)
    stop = threading.Event()
    results: list[bool] = []

    def operator() -> None:
        t = 0.0
        while not stop.is_set():
            il.set_operator_enable(True, t)
            t = min(t + 1e-6, 0.5)  # presses between 0 and 0.5 s: every one held, within the timeout, at 1.0 s

    th = threading.Thread(target=operator)
    th.start()
    try:
        for _ in range(2000):
            results.append(il.evaluate(1.0, True, 0.001, False, True).allowed)
    finally:
        stop.set()
        th.join()
    assert True in results, "the press from the other thread was never seen"
    first = results.index(True)
    assert all(results[first:]), f"energy flapped off after {first} evaluations while the enable was held"
