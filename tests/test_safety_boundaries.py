"""Review findings in ``safety/``: re-arming of the cautery interlock, never-raising control-path entry points,
a watchdog that cannot be kept alive by a state from the future, and the validators of every state value.

Each test fails on the code before the fix (named in the test's docstring).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from hardware.robot_description import urdf
from safety import (
    COMMANDING_ACTIVE,
    CONNECTION_GOOD,
    ArmSnapshot,
    CauteryInterlock,
    EStopError,
    EStopRecord,
    EStopSource,
    InterlockReason,
    MotionState,
    SafetyAction,
    SafetyError,
    SafetyEvent,
    SafetyLimits,
    SetpointSupervisor,
    StateWatchdog,
    StopPlanningError,
    SupervisorMode,
    Violation,
    ViolationKind,
    WorkspaceBox,
    cautery_allowed,
    joint_limits_from_urdf,
)

N = 7
DT = 0.005
MAX_D = 0.01
URDF = urdf("med7", np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.15], [0, 0, 0, 1]], dtype=float))
HOME = np.array([0.0, 0.7034, 0.0, -1.7907, 0.0, 0.6475, 0.0])
LIMITS = SafetyLimits(
    joints=joint_limits_from_urdf(URDF, margin=math.radians(5.0), velocity_scale=0.5, a_max=5.0, max_step=0.005),
    workspace=WorkspaceBox.from_corners([-3.0, -3.0, -3.0], [3.0, 3.0, 3.0]),
    max_tool_speed=0.1,
    min_manipulability=0.02,
    state_timeout=0.05,
    max_tracking_error=0.02,
    cautery_max_distance=MAX_D,
)


class Hostile:
    """An object whose every conversion raises something unusual."""

    def __float__(self) -> float:
        raise RuntimeError("no float for you")

    def __array__(self, *args: object, **kwargs: object) -> np.ndarray:
        raise RuntimeError("no array for you")

    def __repr__(self) -> str:
        raise RuntimeError("no repr either")


# anything a caller could hand over by mistake
junk = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.complex_numbers(),
    st.text(max_size=5),
    st.binary(max_size=5),
    st.lists(st.floats(), max_size=8),
    st.just(Hostile()),
    st.just(object()),
)


def valid_or_junk(valid: st.SearchStrategy[Any]) -> st.SearchStrategy[tuple[bool, Any]]:
    """``(True, v)`` with ``v`` from ``valid``, or ``(False, v)`` with ``v`` from :data:`junk` (which may be
    valid by chance: only a True tag is a promise). A property over several arguments drawn this way reaches
    its all-valid branch in about 1 / 2**n of the examples, instead of almost never from junk alone."""
    return st.one_of(valid.map(lambda v: (True, v)), junk.map(lambda v: (False, v)))


# ============================================================================ interlock re-arming
@dataclass(frozen=True)
class Op:
    kind: str  # "press", "release", "glitch", "nan press", "deny", "eval"
    near: bool = True  # eval: tip near the target
    cut: bool = True  # eval: cut phase


ops = st.lists(
    st.one_of(
        st.sampled_from(
            [Op("press"), Op("press"), Op("release"), Op("glitch"), Op("nan press"), Op("deny"), Op("stale")]
        ),
        st.builds(Op, st.just("eval"), st.booleans(), st.booleans()),
        st.builds(Op, st.just("eval")),
    ),
    max_size=60,
)


@settings(max_examples=400, deadline=None)
@given(ops)
def test_property_energy_after_a_cut_needs_an_explicit_release_then_a_press(seq: list[Op]) -> None:
    """After energy was cut for any reason but an explicit release, it comes back only after a release
    (``held`` exactly False) followed by a press. Before the fix an enable glitch (``held`` None, or a press
    stamped NaN) counted as a release and re-armed the interlock without the operator letting go."""
    il = CauteryInterlock(MAX_D, enable_timeout=0.05)
    t = 0.0
    last_input = "release"  # what the operator's input last said: "press", "release", "unknown"
    was_allowed = False
    rearm_needed = False  # a cut happened that was not caused by a release
    released_since_cut = False
    pressed_since_release = False
    for op in seq:
        t += 0.01
        if op.kind == "press":
            il.set_operator_enable(True, t)
            last_input = "press"
            pressed_since_release = released_since_cut
        elif op.kind == "release":
            il.set_operator_enable(False, t)
            last_input = "release"
            released_since_cut, pressed_since_release = True, False
        elif op.kind == "glitch":
            il.set_operator_enable(None, t)  # type: ignore[arg-type]
            last_input = "unknown"
        elif op.kind == "nan press":
            il.set_operator_enable(True, math.nan)
            last_input = "unknown"
        elif op.kind == "stale":
            t += 0.2  # the operator input thread stalls: the enable goes stale
        elif op.kind == "deny":
            il.deny()
            if last_input != "release":
                rearm_needed, released_since_cut, pressed_since_release = True, False, False
            was_allowed = False
            continue
        if op.kind != "eval":
            continue
        d = il.evaluate(t, op.cut, 0.002 if op.near else 0.05, False, True)
        if d.allowed:
            assert last_input == "press", "energy without a held enable"
            assert op.cut and op.near
            assert not rearm_needed or (released_since_cut and pressed_since_release), (
                "energy came back after a cut-off without an explicit release and a new press"
            )
            rearm_needed = False
        elif was_allowed and last_input != "release":
            rearm_needed, released_since_cut, pressed_since_release = True, False, False
        was_allowed = d.allowed


def test_enable_glitch_does_not_rearm() -> None:
    """The concrete sequence the property found on the old code."""
    for glitch in ((None, 0.25), (True, math.nan), ("yes", 0.25), (1, 0.25)):
        il = CauteryInterlock(MAX_D, enable_timeout=1.0)
        il.set_operator_enable(True, 0.0)
        assert il.evaluate(0.1, True, 0.002, False, True).allowed
        assert il.evaluate(0.2, True, 0.02, False, True).reasons == (InterlockReason.TOO_FAR,)
        il.set_operator_enable(*glitch)  # type: ignore[arg-type]
        il.set_operator_enable(True, 0.3)
        d = il.evaluate(0.4, True, 0.002, False, True)
        assert not d.allowed and InterlockReason.REARM_REQUIRED in d.reasons, glitch
        il.set_operator_enable(False, 0.5)
        il.set_operator_enable(True, 0.6)
        assert il.evaluate(0.7, True, 0.002, False, True).allowed


def test_glitch_while_energised_cuts_and_needs_rearm() -> None:
    il = CauteryInterlock(MAX_D, enable_timeout=1.0)
    il.set_operator_enable(True, 0.0)
    assert il.evaluate(0.1, True, 0.002, False, True).allowed
    il.set_operator_enable(None, 0.15)  # type: ignore[arg-type]
    d = il.evaluate(0.2, True, 0.002, False, True)
    assert not d.allowed and InterlockReason.ENABLE_NOT_HELD in d.reasons
    il.set_operator_enable(True, 0.25)
    assert il.evaluate(0.3, True, 0.002, False, True).reasons == (InterlockReason.REARM_REQUIRED,)


@settings(max_examples=300, deadline=None)
@given(junk, junk, junk, junk, junk, junk)
@example(now="0", cut=None, dist=None, estop=None, sup=None, held=True)  # a text time parsed as 0 s
@example(now=0.0, cut=True, dist="0.001", estop=False, sup=True, held=True)  # a text distance: no energy
@example(now=np.array("1.0"), cut=True, dist=np.array("0.0"), estop=False, sup=True, held=True)  # numpy text
def test_property_interlock_never_raises_and_allows_only_exact_inputs(
    now: object, cut: object, dist: object, estop: object, sup: object, held: object
) -> None:
    """Before the fix a huge int distance raised OverflowError and a non-numeric time TypeError."""
    d = cautery_allowed(cut, dist, MAX_D, held, estop, sup)  # type: ignore[arg-type]
    assert d.allowed == (
        cut is True and held is True and estop is False and sup is True and 0.0 <= _real(dist) <= MAX_D
    )
    il = CauteryInterlock(MAX_D)
    il.set_operator_enable(held, now)  # type: ignore[arg-type]
    d2 = il.evaluate(now, True, 0.001, False, True)  # type: ignore[arg-type]
    assert d2.allowed == (held is True and math.isfinite(_real(now)))


def _real(x: object) -> float:
    """The test's own reading of "a real number": int or float (not bool) that fits a double, else NaN."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return math.nan
    try:
        return float(x)
    except OverflowError:
        return math.nan


@settings(max_examples=200, deadline=None)
@given(junk, junk)
def test_property_interlock_construction_raises_only_safety_error(max_distance: object, timeout: object) -> None:
    try:
        il = CauteryInterlock(max_distance, timeout)  # type: ignore[arg-type]
    except SafetyError as e:
        assert "max_distance" in str(e) or "enable_timeout" in str(e)
    else:
        assert math.isfinite(il.max_distance) and il.max_distance > 0.0
        assert math.isfinite(il.enable_timeout) and il.enable_timeout > 0.0


# ============================================================================ the supervisor never raises
def _running_supervisor() -> tuple[SetpointSupervisor, float]:
    sup = SetpointSupervisor(URDF, LIMITS, dt=DT)
    now = 10.0
    for _ in range(3):
        assert sup.check(HOME, now, ArmSnapshot(HOME, COMMANDING_ACTIVE, now, connection_quality=CONNECTION_GOOD)).ok
        now += DT
    return sup, now


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(q=junk, now=junk, fast=st.booleans())
def test_property_check_never_raises_and_rejects_junk(q: object, now: object, fast: bool) -> None:
    """Before the fix a setpoint whose conversion raised anything but TypeError/ValueError, or a ``now``
    too large for a double (OverflowError), escaped ``check`` as an exception."""
    sup = SetpointSupervisor(URDF, LIMITS, dt=DT, fast_path=fast)
    snap = ArmSnapshot(HOME, COMMANDING_ACTIVE, 1.0, connection_quality=CONNECTION_GOOD)
    v = sup.check(q, now, snap)  # type: ignore[arg-type]
    assert not v.ok and v.q is None and v.violations and not v.cautery_allowed
    assert sup.mode is not SupervisorMode.RUNNING


@pytest.mark.parametrize("fast", [True, False])
def test_text_and_bools_are_not_numbers_for_the_supervisor(fast: bool) -> None:
    """numpy and float() parse text ("0.5") and take True for 1.0: the fast path accepted a setpoint checked at
    the time "1.010" (and the reference path a setpoint written as strings) — both paths now refuse them."""
    for bad in range(5):
        sup = SetpointSupervisor(URDF, LIMITS, dt=DT, fast_path=fast)
        now = 10.0
        for _ in range(3):
            assert sup.check(HOME, now, ArmSnapshot(HOME, COMMANDING_ACTIVE, now, connection_quality=2)).ok
            now += DT
        t = (f"{now:.3f}", f"{now:.3f}".encode(), np.array(f"{now:.3f}"), np.True_, True)[bad]
        v = sup.check(HOME, t, ArmSnapshot(HOME, COMMANDING_ACTIVE, now, connection_quality=2))  # type: ignore[arg-type]
        assert not v.ok and v.q is None, (t, v)
    for q_bad in ([str(x) for x in HOME], [True] + [float(x) for x in HOME[1:]], np.array([str(x) for x in HOME])):
        sup, now = _running_supervisor()
        v = sup.check(q_bad, now, ArmSnapshot(HOME, COMMANDING_ACTIVE, now, connection_quality=2))  # type: ignore[arg-type]
        assert not v.ok and ViolationKind.INVALID_INPUT in {x.kind for x in v.violations}, (q_bad, v.violations)
    with pytest.raises(SafetyError, match="q_measured must be numeric"):
        ArmSnapshot([True] * 7, COMMANDING_ACTIVE, 1.0, connection_quality=2)
    with pytest.raises(SafetyError, match="q_measured must be numeric"):
        ArmSnapshot([str(x) for x in HOME], COMMANDING_ACTIVE, 1.0, connection_quality=2)


@settings(max_examples=300, deadline=None)
@given(
    x=st.one_of(
        junk, st.lists(st.one_of(st.floats(), st.integers(-5, 5), st.booleans(), st.text(max_size=3)), max_size=8)
    )
)
@example(x=[True, 1])  # a bool among ints: numpy makes it int64 1
def test_property_real_array_and_as_float_take_only_numbers(x: object) -> None:
    from safety.numeric import as_float, real_array

    def has_text_or_bool(v: object) -> bool:
        if isinstance(v, (list, tuple)):
            return any(has_text_or_bool(e) for e in v)
        return isinstance(v, (bool, np.bool_, str, bytes))

    a = real_array(x)
    if has_text_or_bool(x):
        assert a is None
    if a is not None:
        assert a.dtype == np.float64
    f = as_float(x)
    if isinstance(x, (bool, str, bytes)):
        assert math.isnan(f)
    if isinstance(x, (int, float)) and not isinstance(x, bool) and abs(x) < 1e300:  # a real number: its value
        assert f == float(x) or (math.isnan(f) and math.isnan(float(x)))
    if isinstance(x, list) and not has_text_or_bool(x) and all(isinstance(e, (int, float)) for e in x):
        assert a is not None  # a list of real numbers is taken, value for value
        np.testing.assert_array_equal(a, np.asarray(x, dtype=np.float64))
    for text in (np.array("0.5"), np.array(b"1"), np.True_, np.array([True])):
        assert math.isnan(as_float(text)) and real_array(text) is None


@settings(max_examples=150, deadline=None)
@given(now=junk, violation=st.one_of(junk, st.just(Violation(ViolationKind.DEADLINE, 11.0, 10.0))))
def test_property_trip_always_latches(now: object, violation: object) -> None:
    """Before the fix ``trip(v, None)`` raised TypeError before latching: the outside fault was lost."""
    sup, _ = _running_supervisor()
    sup.trip(violation, now)  # type: ignore[arg-type]
    assert sup.mode is SupervisorMode.STOPPING
    ev = sup.events()[-1]
    assert ev.action is SafetyAction.STOP and ev.mode is SupervisorMode.RUNNING
    v = sup.check(HOME + 0.01, 10.02, ArmSnapshot(HOME, COMMANDING_ACTIVE, 10.02, connection_quality=CONNECTION_GOOD))
    assert not v.ok  # RUNNING motion is no longer accepted


finite_q = st.lists(st.floats(-10.0, 10.0), min_size=1, max_size=8)


@settings(max_examples=200, deadline=None)
@given(
    q=valid_or_junk(st.one_of(finite_q, finite_q.map(np.array))),
    state=valid_or_junk(st.integers(0, 10)),
    received=valid_or_junk(st.one_of(st.floats(allow_nan=True), st.integers(-(10**400), 10**400))),
    quality=valid_or_junk(st.integers(0, 3)),
)
@example(q=(True, [0.1, 0.2]), state=(True, 4), received=(True, 1.5), quality=(True, 2))
def test_property_arm_snapshot_raises_only_safety_error(
    q: tuple[bool, Any], state: tuple[bool, Any], received: tuple[bool, Any], quality: tuple[bool, Any]
) -> None:
    (q_ok, q_v), (s_ok, s_v), (r_ok, r_v), (c_ok, c_v) = q, state, received, quality
    try:
        snap = ArmSnapshot(q_v, s_v, r_v, connection_quality=c_v)
    except SafetyError as e:
        assert not (q_ok and s_ok and r_ok and c_ok), f"valid arguments refused: {e}"
        assert "ArmSnapshot." in str(e)
        return
    assert snap.q_measured.dtype == np.float64 and snap.q_measured.ndim == 1 and not snap.q_measured.flags.writeable
    assert isinstance(snap.session_state, int) and isinstance(snap.received, float)
    assert isinstance(snap.connection_quality, int) and not isinstance(snap.connection_quality, bool)
    if q_ok:  # the caller's values, a copy the caller cannot change under the supervisor
        np.testing.assert_array_equal(snap.q_measured, np.asarray(q_v, dtype=np.float64))
        if isinstance(q_v, np.ndarray):
            assert q_v.flags.writeable and not np.shares_memory(q_v, snap.q_measured)
    if s_ok and c_ok:
        assert (snap.session_state, snap.connection_quality) == (s_v, c_v)


def test_arm_snapshot_huge_time_is_a_violation_not_an_exception() -> None:
    sup, now = _running_supervisor()
    v = sup.check(HOME, now, ArmSnapshot(HOME, COMMANDING_ACTIVE, 10**400, connection_quality=CONNECTION_GOOD))
    assert not v.ok and ViolationKind.NON_FINITE in {x.kind for x in v.violations}


# ============================================================================ the state watchdog
@settings(max_examples=300, deadline=None)
@given(
    feeds=st.lists(st.one_of(st.floats(-10.0, 10.0), st.sampled_from([math.nan, math.inf, -math.inf])), max_size=8),
    now=st.one_of(st.floats(-10.0, 10.0), st.sampled_from([math.nan, math.inf])),
)
def test_property_watchdog_alive_only_for_a_recent_past_state(feeds: list[float], now: float) -> None:
    """Before the fix a state time after ``now`` (another clock, a sender stamp) gave a negative age that
    kept the watchdog alive forever."""
    wd = StateWatchdog(0.25, future_tolerance=1e-3)
    for f in feeds:
        wd.feed(f)
    finite = [f for f in feeds if math.isfinite(f)]
    alive = bool(finite) and -1e-3 <= now - max(finite) <= 0.25
    assert wd.expired(now) is (not alive)
    v = wd.violation(now)
    assert (v is None) is alive
    if v is not None:
        assert v.kind in (ViolationKind.STALE_STATE, ViolationKind.NON_FINITE)


def test_watchdog_state_from_the_future_expires() -> None:
    wd = StateWatchdog(0.1)
    wd.feed(100.0)  # e.g. a sender's wall-clock stamp fed by mistake
    assert wd.expired(1.0)
    v = wd.violation(1.0)
    assert v is not None and v.kind is ViolationKind.STALE_STATE and v.value < 0 and "future" in v.message
    assert not wd.expired(100.05)
    with pytest.raises(SafetyError, match="future_tolerance"):
        StateWatchdog(0.1, future_tolerance=-1.0)
    for bad in ("a", None, 10**400, True):
        with pytest.raises(SafetyError, match="timeout"):
            StateWatchdog(bad)  # type: ignore[arg-type]
    wd.feed(Hostile())  # type: ignore[arg-type]  # ignored, never raises
    assert wd.expired(Hostile())  # type: ignore[arg-type]


# ============================================================================ validators of the values
@settings(max_examples=300, deadline=None)
@given(
    kind=valid_or_junk(st.sampled_from(list(ViolationKind))),
    value=valid_or_junk(st.one_of(st.floats(), st.integers(-(10**400), 10**400))),
    bound=valid_or_junk(st.one_of(st.floats(), st.integers(-5, 5))),
    index=valid_or_junk(st.one_of(st.none(), st.integers(0, 6))),
    msg=valid_or_junk(st.text(max_size=5)),
)
@example(kind=(True, ViolationKind.STEP), value=(True, 3), bound=(True, 0.5), index=(True, 2), msg=(True, "m"))
def test_property_violation_validates(
    kind: tuple[bool, Any], value: tuple[bool, Any], bound: tuple[bool, Any], index: tuple[bool, Any],
    msg: tuple[bool, Any],
) -> None:
    args = (kind, value, bound, index, msg)
    try:
        v = Violation(*(a for _, a in args))
    except SafetyError as e:
        assert not all(ok for ok, _ in args), f"valid arguments refused: {e}"
        assert "Violation." in str(e)
        return
    assert isinstance(v.kind, ViolationKind) and isinstance(v.value, float) and isinstance(v.bound, float)
    assert v.index is None or (type(v.index) is int and v.index >= 0)
    assert isinstance(v.message, str) and str(v)
    if value[0] and abs(value[1]) < 1e300:
        assert v.value == float(value[1]) or (math.isnan(v.value) and math.isnan(value[1]))
    if bound[0]:
        assert v.bound == float(bound[1]) or (math.isnan(v.bound) and math.isnan(bound[1]))
    if index[0]:
        assert v.index == index[1]


@settings(max_examples=200, deadline=None)
@given(
    time=junk,
    mode=st.one_of(st.sampled_from(list(SupervisorMode)), junk),
    action=st.one_of(st.sampled_from(list(SafetyAction)), junk),
    phase=st.one_of(st.text(max_size=5), junk),
)
def test_property_safety_event_validates(time: object, mode: object, action: object, phase: object) -> None:
    viol = Violation(ViolationKind.STEP, 0.1, 0.005, 2, "step")
    try:
        ev = SafetyEvent(time, viol, mode, action, phase)  # type: ignore[arg-type]
    except SafetyError as e:
        assert "SafetyEvent." in str(e)
        return
    assert isinstance(ev.time, float) and (math.isfinite(ev.time) or math.isnan(ev.time))
    assert isinstance(ev.mode, SupervisorMode) and isinstance(ev.action, SafetyAction) and isinstance(ev.phase, str)


@settings(max_examples=200, deadline=None)
@given(
    source=valid_or_junk(st.sampled_from(list(EStopSource))),
    reason=valid_or_junk(st.text(max_size=5)),
    time=valid_or_junk(st.one_of(st.floats(), st.integers(-(10**6), 10**6))),
)
@example(source=(True, EStopSource.CLI), reason=(True, "r"), time=(True, 2))
@example(source=(True, EStopSource.ZENOH), reason=(True, ""), time=(True, math.inf))  # a clock that failed: NaN
def test_property_estop_record_validates(
    source: tuple[bool, Any], reason: tuple[bool, Any], time: tuple[bool, Any]
) -> None:
    try:
        rec = EStopRecord(source[1], reason[1], time[1])
    except EStopError as e:
        assert not (source[0] and reason[0] and time[0]), f"valid arguments refused: {e}"
        assert "EStopRecord." in str(e)
        return
    assert isinstance(rec.source, EStopSource) and isinstance(rec.reason, str)
    assert math.isfinite(rec.time) or math.isnan(rec.time)
    if time[0]:  # a finite time kept as given, a non-finite one recorded as NaN
        assert rec.time == float(time[1]) if math.isfinite(time[1]) else math.isnan(rec.time)
    if source[0] and reason[0]:
        assert (rec.source, rec.reason) == (source[1], reason[1])


finite_vec = st.lists(st.floats(-10.0, 10.0), min_size=1, max_size=4)
# three finite vectors of one length: a valid state (sizes drawn apart almost never match)
same_size = st.integers(1, 7).flatmap(
    lambda n: st.tuples(*(st.lists(st.floats(-10.0, 10.0), min_size=n, max_size=n) for _ in range(3)))
)


@settings(max_examples=200, deadline=None)
@given(
    state=st.one_of(
        same_size.map(lambda t: (True, t)),
        st.tuples(st.one_of(finite_vec, junk), st.one_of(finite_vec, junk), st.one_of(finite_vec, junk)).map(
            lambda t: (False, t)
        ),
    )
)
@example(state=(True, ([0.0, 1.0], [0.5, -0.5], [0.0, 0.0])))
def test_property_motion_state_validates(state: tuple[bool, tuple[Any, Any, Any]]) -> None:
    """A stop cannot start from a NaN state: MotionState refuses it at construction (before: accepted)."""
    ok, (q, qd, qdd) = state
    try:
        ms = MotionState(q, qd, qdd)
    except StopPlanningError as e:
        assert not ok, f"a valid state refused: {e}"
        assert "MotionState." in str(e)
        return
    for arr in (ms.q, ms.qd, ms.qdd):
        assert arr.shape == ms.q.shape and arr.size > 0 and np.all(np.isfinite(arr))
    np.testing.assert_array_equal(ms.q, np.asarray(q, dtype=float))
    np.testing.assert_array_equal(ms.qd, np.asarray(qd, dtype=float))
    np.testing.assert_array_equal(ms.qdd, np.asarray(qdd, dtype=float))


def test_motion_state_refuses_nan() -> None:
    with pytest.raises(StopPlanningError, match=r"MotionState.qd\[1\] must be finite"):
        MotionState([0.0, 0.0], [0.0, math.nan], [0.0, 0.0])


@settings(max_examples=150, deadline=None)
@given(
    dt=valid_or_junk(st.floats(1e-4, 0.1)),
    grace=valid_or_junk(st.floats(1e-3, 10.0)),
    tol=valid_or_junk(st.floats(0.0, 0.1)),
    future=valid_or_junk(st.floats(0.0, 0.1)),
)
@example(dt=(True, 0.005), grace=(True, 0.5), tol=(True, 0.0), future=(True, 0.001))
@example(dt=(True, 0.1), grace=(True, 1e-3), tol=(True, 0.1), future=(True, 0.0))  # the documented bounds
@example(dt=(True, 1e-4), grace=(True, 10.0), tol=(True, 0.0), future=(True, 0.1))
def test_property_supervisor_parameters_raise_only_safety_error(
    dt: tuple[bool, Any], grace: tuple[bool, Any], tol: tuple[bool, Any], future: tuple[bool, Any]
) -> None:
    """Before the fix a non-numeric ``stop_grace`` (etc.) raised TypeError from ``math.isfinite``."""
    try:
        sup = SetpointSupervisor(
            URDF, LIMITS, dt=dt[1], stop_grace=grace[1], position_tolerance=tol[1], future_tolerance=future[1]
        )
    except SafetyError as e:
        assert not (dt[0] and grace[0] and tol[0] and future[0]), f"valid parameters refused: {e}"
        assert any(name in str(e) for name in ("dt", "stop_grace", "position_tolerance", "future_tolerance"))
        return
    assert 1e-4 <= sup.dt <= 0.1
    if dt[0]:
        assert sup.dt == dt[1]
