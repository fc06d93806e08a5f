"""Each pure check alone: inside, exactly at the bound (passes), just past it (fails), NaN (fails closed).
Plus the limit validators and the velocity clamp (Hypothesis)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from safety import (
    JointLimits,
    LimitsError,
    SafetyError,
    SafetyLimits,
    ViolationKind,
    WorkspaceBox,
    brake_envelope,
    check_clock,
    check_connection,
    check_finite,
    check_hold,
    check_joint_acceleration,
    check_joint_positions,
    check_joint_velocity,
    check_manipulability,
    check_session,
    check_shape,
    check_staleness,
    check_step,
    check_stop_envelope,
    check_stoppable,
    check_tool_speed,
    check_tracking,
    check_workspace,
    joint_limits_from_urdf,
    scale_to_velocity_limits,
)

N = 7
DT = 0.005
UP = 1.0 + 1e-9  # "just past" factor
NAN = math.nan


def limits(**kw: object) -> JointLimits:
    args: dict[str, object] = dict(
        q_min=np.full(N, -2.0),
        q_max=np.full(N, 2.0),
        v_max=np.linspace(0.5, 1.1, N),
        a_max=5.0,
        max_step=0.004,
    )
    args.update(kw)
    return JointLimits(**args)  # type: ignore[arg-type]


def e(i: int, x: float) -> np.ndarray:
    v = np.zeros(N)
    v[i] = x
    return v


# ------------------------------------------------------------------ joint position
@pytest.mark.parametrize("i", [0, 3, 6])
def test_joint_position_bounds(i: int) -> None:
    jl = limits(margin=0.1)
    assert math.isclose(jl.upper[i], 1.9) and math.isclose(jl.lower[i], -1.9)
    assert check_joint_positions(np.zeros(N), jl) is None
    assert check_joint_positions(e(i, jl.upper[i]), jl) is None
    assert check_joint_positions(e(i, jl.lower[i]), jl) is None
    v = check_joint_positions(e(i, np.nextafter(jl.upper[i], 3.0)), jl)
    assert v is not None and v.kind is ViolationKind.JOINT_POSITION and v.index == i and v.bound == jl.upper[i]
    v = check_joint_positions(e(i, -1.95), jl)  # inside the raw limit, inside the margin
    assert v is not None and v.kind is ViolationKind.JOINT_POSITION and v.bound == jl.lower[i] and v.value == -1.95
    v = check_joint_positions(e(i, NAN), jl)
    assert v is not None and v.kind is ViolationKind.NON_FINITE and v.index == i
    v = check_joint_positions(e(i, math.inf), jl)
    assert v is not None and v.kind is ViolationKind.NON_FINITE
    v = check_joint_positions(np.zeros(6), jl)
    assert v is not None and v.kind is ViolationKind.INVALID_INPUT


def test_joint_position_reports_worst_joint() -> None:
    jl = limits()
    q = np.zeros(N)
    q[1], q[4] = 2.1, -2.5
    v = check_joint_positions(q, jl)
    assert v is not None and v.index == 4 and v.value == -2.5 and "2 joints out" in v.message


# ------------------------------------------------------------------ velocity, acceleration, step
@pytest.mark.parametrize("i", [0, 5])
def test_joint_velocity_bounds(i: int) -> None:
    jl = limits(max_step=1.0)
    q0 = np.full(N, 0.3)
    # at the bound passes: the largest step whose velocity, as computed, is not above it (a rounding or two
    # below v_max * DT); just past fails
    d = jl.v_max[i] * DT
    while (q0[i] + d - q0[i]) / DT > jl.v_max[i]:
        d = np.nextafter(d, 0.0)
    at = q0 + e(i, d)
    assert (at[i] - q0[i]) / DT == pytest.approx(jl.v_max[i], rel=1e-12)
    assert check_joint_velocity(at, q0, DT, jl) is None
    past = q0 + e(i, jl.v_max[i] * DT * (1.0 + 1e-6))
    v = check_joint_velocity(past, q0, DT, jl)
    assert v is not None and v.kind is ViolationKind.JOINT_VELOCITY and v.index == i
    assert math.isclose(v.value, jl.v_max[i] * (1 + 1e-6), rel_tol=1e-9) and v.bound == jl.v_max[i]
    back = q0 - e(i, jl.v_max[i] * DT * (1.0 + 1e-6))
    v = check_joint_velocity(back, q0, DT, jl)
    assert v is not None and v.value < 0
    v = check_joint_velocity(q0, q0 + e(i, NAN), DT, jl)
    assert v is not None and v.kind is ViolationKind.NON_FINITE
    v = check_joint_velocity(q0, q0, NAN, jl)
    assert v is not None and v.kind is ViolationKind.INVALID_INPUT


def test_joint_velocity_exact_bound_passes() -> None:
    # values chosen so that the difference is exact in binary floating point
    jl = limits(v_max=0.5, max_step=1.0)
    assert check_joint_velocity(e(2, 0.5 * 0.25), np.zeros(N), 0.25, jl) is None
    assert check_joint_velocity(e(2, np.nextafter(0.125, 1.0)), np.zeros(N), 0.25, jl) is not None


def test_joint_acceleration_bounds() -> None:
    jl = limits(a_max=4.0)
    dt = 0.5  # exact arithmetic: a = (q - 2 q1 + q2) / 0.25
    q2 = np.zeros(N)
    q1 = np.zeros(N)
    assert check_joint_acceleration(e(3, 1.0), q1, q2, dt, jl) is None  # a = 4 exactly
    v = check_joint_acceleration(e(3, np.nextafter(1.0, 2.0)), q1, q2, dt, jl)
    assert v is not None and v.kind is ViolationKind.JOINT_ACCELERATION and v.index == 3 and v.bound == 4.0
    # constant velocity has zero acceleration, whatever the speed
    assert check_joint_acceleration(e(3, 2.0), e(3, 1.0), q2, dt, jl) is None
    v = check_joint_acceleration(e(3, -1.5), q1, q2, dt, jl)
    assert v is not None and v.value == -6.0
    v = check_joint_acceleration(q1, q1, e(0, NAN), dt, jl)
    assert v is not None and v.kind is ViolationKind.NON_FINITE


def test_step_bounds() -> None:
    jl = limits(max_step=0.25)
    assert check_step(e(6, 0.25), np.zeros(N), jl) is None
    assert check_step(e(6, -0.25), np.zeros(N), jl) is None
    v = check_step(e(6, np.nextafter(0.25, 1.0)), np.zeros(N), jl)
    assert v is not None and v.kind is ViolationKind.STEP and v.index == 6 and v.bound == 0.25
    v = check_step(e(6, NAN), np.zeros(N), jl)
    assert v is not None and v.kind is ViolationKind.NON_FINITE


# ------------------------------------------------------------------ stoppability, envelope, hold
def test_stoppable_distance_and_velocity() -> None:
    jl = limits(a_max=5.0, j_max=50.0, v_max=1.0, max_step=1.0)
    v_lim = jl.v_max.copy()
    env = brake_envelope(e(0, 0.5), np.zeros(N), jl.a_max, jl.j_max)
    d = float(env.distance[0])
    assert d > 0
    # just inside: stop ends 1e-6 rad before the upper limit
    q = e(0, jl.upper[0] - d - 1e-6)
    assert check_stoppable(q, env, jl, v_lim) == ()
    q = e(0, jl.upper[0] - d + 1e-6)
    out = check_stoppable(q, env, jl, v_lim)
    assert [x.kind for x in out] == [ViolationKind.STOP_DISTANCE] and out[0].index == 0
    assert math.isclose(out[0].value, jl.upper[0] + 1e-6, abs_tol=1e-12)
    # accelerating away from rest at 0.9 rad/s with 4 rad/s²: peaks at 0.9 + 16/100 = 1.06 > 1
    env = brake_envelope(e(2, 0.9), e(2, 4.0), jl.a_max, jl.j_max)
    out = check_stoppable(np.zeros(N), env, jl, v_lim)
    assert [x.kind for x in out] == [ViolationKind.STOP_VELOCITY]
    assert math.isclose(out[0].value, 1.06, rel_tol=1e-12)
    # decelerating: no overshoot
    env = brake_envelope(e(2, 0.9), e(2, -4.0), jl.a_max, jl.j_max)
    assert check_stoppable(np.zeros(N), env, jl, v_lim) == ()
    out = check_stoppable(e(1, NAN), env, jl, v_lim)
    assert out[0].kind is ViolationKind.NON_FINITE


def test_stop_envelope_and_hold() -> None:
    lo, hi = np.full(N, -0.1), np.full(N, 0.2)
    assert check_stop_envelope(e(1, 0.2), lo, hi, 0.0) is None
    assert check_stop_envelope(e(1, 0.2 + 1e-8), lo, hi, 1e-7) is None
    v = check_stop_envelope(e(1, 0.2 + 2e-7), lo, hi, 1e-7)
    assert v is not None and v.kind is ViolationKind.STOP_ENVELOPE and v.index == 1 and v.bound == 0.2
    v = check_stop_envelope(e(1, NAN), lo, hi, 1e-7)
    assert v is not None and v.kind is ViolationKind.NON_FINITE
    hold = np.full(N, 0.5)
    assert check_hold(hold.copy(), hold, 0.0) is None
    v = check_hold(hold + e(4, 1e-6), hold, 1e-7)
    assert v is not None and v.kind is ViolationKind.HOLD_MOTION and v.index == 4
    v = check_hold(hold + e(4, NAN), hold, 1e-7)
    assert v is not None and v.kind is ViolationKind.NON_FINITE


# ------------------------------------------------------------------ workspace, tool speed, singularity
def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def test_workspace_oriented_box() -> None:
    T_base_task = _rot_z(math.pi / 2)
    T_base_task[:3, 3] = [0.5, 0.1, 0.2]
    box = WorkspaceBox.from_corners([-0.1, -0.2, 0.0], [0.1, 0.2, 0.3], T_base_task)
    # the task-frame point (0.1, 0, 0.15) is on the +x face; in the base frame (0.5, 0.2, 0.35)
    just_inside_face = np.array([0.5, 0.2 - 1e-12, 0.35])
    assert np.allclose(box.to_box(just_inside_face), [0.1, 0.0, 0.0], atol=1e-11)  # box centre frame
    assert check_workspace(just_inside_face, box) is None
    inside = np.array([0.5, 0.1 + 0.09, 0.35])
    assert check_workspace(inside, box) is None and box.contains(inside)
    past = np.array([0.5, 0.1 + 0.1 + 1e-9, 0.35])
    v = check_workspace(past, box)
    assert v is not None and v.kind is ViolationKind.WORKSPACE and v.index == 0
    assert math.isclose(v.bound, 0.1) and v.value > 0.1
    below = np.array([0.5, 0.1, 0.2 - 1e-6])  # task z = -1e-6 < 0
    v = check_workspace(below, box)
    assert v is not None and v.index == 2 and math.isclose(v.bound, -0.15)
    # task y is base -x: base x = 0.5 + 0.2 + 1e-6 gives task y = -0.2 - 1e-6
    v = check_workspace(np.array([0.7 + 1e-6, 0.1, 0.35]), box)
    assert v is not None and v.index == 1 and v.bound < 0
    v = check_workspace(np.array([NAN, 0.1, 0.35]), box)
    assert v is not None and v.kind is ViolationKind.NON_FINITE
    assert not box.contains([NAN, 0.1, 0.35])


def test_tool_speed() -> None:
    p0 = np.array([0.5, 0.0, 0.2])
    assert check_tool_speed(p0 + [0.0, 0.0, 0.25 * 0.5], p0, 0.5, 0.25) is None  # exactly at the bound
    v = check_tool_speed(p0 + [0.0, 0.0, np.nextafter(0.125, 1.0)], p0, 0.5, 0.25)
    assert v is not None and v.kind is ViolationKind.TOOL_SPEED and v.bound == 0.25
    v = check_tool_speed(p0 + [3e-4, 4e-4 * (1 - 1e-9), 0.0], p0, 0.005, 0.1)  # 0.5 mm in 5 ms = 0.1 m/s
    assert v is None  # within one part in 1e9 of the bound, below it: passes
    v = check_tool_speed(p0 + [3e-4, 4.1e-4, 0.0], p0, 0.005, 0.1)
    assert v is not None and v.value > 0.1
    v = check_tool_speed(p0 + [NAN, 0, 0], p0, 0.005, 0.1)
    assert v is not None and v.kind is ViolationKind.NON_FINITE


def test_manipulability() -> None:
    assert check_manipulability(0.02, 0.02) is None
    v = check_manipulability(np.nextafter(0.02, 0.0), 0.02)
    assert v is not None and v.kind is ViolationKind.SINGULARITY and v.bound == 0.02
    v = check_manipulability(NAN, 0.02)
    assert v is not None and v.kind is ViolationKind.NON_FINITE
    assert check_manipulability(0.0, 0.0) is None  # 0 disables the check


# ------------------------------------------------------------------ arm state, clock, session
def test_staleness() -> None:
    assert check_staleness(10.5, 10.25, 0.25) is None  # age exactly the timeout
    v = check_staleness(10.5, np.nextafter(10.25, 0.0), 0.25)
    assert v is not None and v.kind is ViolationKind.STALE_STATE and v.bound == 0.25
    assert check_staleness(10.0, 10.0005, 0.25, future_tolerance=1e-3) is None
    v = check_staleness(10.0, 10.002, 0.25, future_tolerance=1e-3)
    assert v is not None and v.kind is ViolationKind.STALE_STATE and v.value < 0
    for now, rec in ((NAN, 1.0), (1.0, NAN), (math.inf, 1.0)):
        v = check_staleness(now, rec, 0.25)
        assert v is not None and v.kind is ViolationKind.NON_FINITE


def test_clock() -> None:
    assert check_clock(1.0, None) is None and check_clock(1.0, 1.0) is None
    v = check_clock(0.999, 1.0)
    assert v is not None and v.kind is ViolationKind.CLOCK
    v = check_clock(NAN, 1.0)
    assert v is not None and v.kind is ViolationKind.NON_FINITE


def test_tracking() -> None:
    q = np.zeros(N)
    assert check_tracking(q, q + e(2, 0.25), 0.25) is None
    v = check_tracking(q, q + e(2, np.nextafter(0.25, 1.0)), 0.25)
    assert v is not None and v.kind is ViolationKind.TRACKING_ERROR and v.index == 2 and v.bound == 0.25
    v = check_tracking(q, q + e(2, NAN), 0.25)
    assert v is not None and v.kind is ViolationKind.NON_FINITE
    v = check_tracking(q, np.zeros(3), 0.25)
    assert v is not None and v.kind is ViolationKind.INVALID_INPUT


def test_session() -> None:
    assert check_session(4, frozenset({4})) is None
    for s in (0, 1, 2, 3, 5, -1, 99):
        v = check_session(s, frozenset({4}))
        assert v is not None and v.kind is ViolationKind.SESSION_STATE and v.value == s and "[4]" in v.message
    assert check_session(3, frozenset({3, 4})) is None


def test_connection() -> None:
    assert check_connection(2, 2) is None and check_connection(3, 2) is None
    for q in (1, 0, -1):
        v = check_connection(q, 2)
        assert v is not None and v.kind is ViolationKind.CONNECTION_QUALITY and (v.value, v.bound) == (q, 2.0)
        assert f"quality {q} is below 2" in v.message and "GOOD 2" in v.message
    for q in (4, 7, 2**31):  # no FRI quality: fail closed
        v = check_connection(q, 2)
        assert v is not None and v.kind is ViolationKind.CONNECTION_QUALITY and "not an FRI connection" in v.message
    assert check_connection(2, 3) is not None and check_connection(3, 3) is None


def test_shape_and_finite() -> None:
    assert check_shape("q", np.zeros(7), (7,)) is None
    v = check_shape("q", "abc", (7,))
    assert v is not None and v.kind is ViolationKind.INVALID_INPUT
    v = check_shape("q", np.zeros((7, 1)), (7,))
    assert v is not None and v.kind is ViolationKind.INVALID_INPUT
    assert check_finite("x", np.zeros((2, 2))) is None
    v = check_finite("x", np.array([[0.0, math.inf]]))
    assert v is not None and v.kind is ViolationKind.NON_FINITE and v.index == 1


# ------------------------------------------------------------------ Hypothesis: checks agree with brute force
finite = st.floats(-10.0, 10.0, allow_nan=False)


def num(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Floats in [lo, hi] plus NaN and ±inf now and then."""
    return st.one_of(st.floats(lo, hi), st.floats(lo, hi), st.sampled_from([NAN, math.inf, -math.inf]))


maybe_nan = st.one_of(finite, finite, finite, st.just(NAN), st.just(math.inf), st.just(-math.inf))


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # inf - inf in the input
@settings(max_examples=200, deadline=None)
@given(st.lists(maybe_nan, min_size=N, max_size=N), st.lists(maybe_nan, min_size=N, max_size=N))
def test_velocity_and_position_checks_match_brute_force(qa: list[float], qb: list[float]) -> None:
    jl = limits(q_min=np.full(N, -3.0), q_max=np.full(N, 3.0), margin=0.05, max_step=0.02)
    q, qp = np.array(qa), np.array(qb)
    all_finite = all(math.isfinite(x) for x in qa + qb)
    pos_ok = all(math.isfinite(x) and jl.lower[i] <= x <= jl.upper[i] for i, x in enumerate(qa))
    assert (check_joint_positions(q, jl) is None) == pos_ok
    vel_ok = all_finite and all(abs((qa[i] - qb[i]) / DT) <= jl.v_max[i] for i in range(N))
    assert (check_joint_velocity(q, qp, DT, jl) is None) == vel_ok
    step_ok = all_finite and all(abs(qa[i] - qb[i]) <= jl.max_step[i] for i in range(N))
    assert (check_step(q, qp, jl) is None) == step_ok
    if not all_finite:
        v = check_joint_velocity(q, qp, DT, jl)
        assert v is not None and v.kind is ViolationKind.NON_FINITE


# ------------------------------------------------------------------ limit validators
def test_joint_limits_validation_messages() -> None:
    with pytest.raises(LimitsError, match=r"v_max\[2\] must be > 0, got -1"):
        limits(v_max=np.array([1, 1, -1, 1, 1, 1, 1.0]))
    with pytest.raises(LimitsError, match=r"q_max\[0\] must be finite"):
        limits(q_max=np.array([NAN, 1, 1, 1, 1, 1, 1.0]))
    with pytest.raises(LimitsError, match=r"joint 0: q_min \+ margin"):
        limits(q_min=np.full(N, -0.1), q_max=np.full(N, 0.1), margin=0.1)
    with pytest.raises(LimitsError, match=r"shape \(7,\)"):
        limits(a_max=np.ones(3))
    with pytest.raises(LimitsError, match="margin"):
        limits(margin=-0.01)
    for not_numbers in ("0.5", b"0.5", [True] * N, np.array(["1.0"] * N)):  # numpy parses text, True is 1.0
        with pytest.raises(LimitsError, match="v_max must be numeric"):
            limits(v_max=not_numbers)
    with pytest.raises(LimitsError, match="T_base_box must be a numeric 4x4"):
        WorkspaceBox([[str(x) for x in row] for row in np.eye(4)], [0.1, 0.1, 0.1])
    jl = limits(margin=0.1)
    assert jl.n == N and not jl.lower.flags.writeable
    with pytest.raises(ValueError):
        jl.lower[0] = 0.0


@settings(max_examples=150, deadline=None)
@given(
    lo=num(-5, 5),
    width=num(-1, 5),
    v=num(-1, 2),
    margin=num(-0.1, 1),
)
def test_joint_limits_validator_property(lo: float, width: float, v: float, margin: float) -> None:
    valid = (
        all(math.isfinite(x) for x in (lo, width, v, margin))
        and math.isfinite(lo + width)
        and v > 0
        and margin >= 0
        and lo + margin < (lo + width) - margin
    )
    try:
        jl = JointLimits(np.full(N, lo), np.full(N, lo + width), v, 1.0, 0.01, margin=margin)
    except LimitsError:
        assert not valid
    else:
        assert valid and np.all(jl.lower < jl.upper)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(num(-1, 1), min_size=3, max_size=3),
    st.lists(num(-1, 1), min_size=3, max_size=3),
)
@example(lo=[-1.0, 0.0, -0.375], hi=[0.0, 1.0, 1e-12])  # 0.5 (hi - lo) rounded below hi - centre
def test_workspace_corners_validator_property(lo: list[float], hi: list[float]) -> None:
    valid = all(math.isfinite(a) and math.isfinite(b) and a < b for a, b in zip(lo, hi, strict=True))
    try:
        box = WorkspaceBox.from_corners(lo, hi)
    except LimitsError:
        assert not valid
    else:
        assert valid
        assert box.contains(0.5 * (np.array(lo) + np.array(hi)))
        assert box.contains(lo) and box.contains(hi)


def test_workspace_box_rejects_non_rigid() -> None:
    T = np.eye(4)
    T[0, 0] = 1.1
    with pytest.raises(LimitsError, match="proper rotation"):
        WorkspaceBox(T, [0.1, 0.1, 0.1])
    T = np.diag([1.0, 1.0, -1.0, 1.0])  # reflection
    with pytest.raises(LimitsError, match="proper rotation"):
        WorkspaceBox(T, [0.1, 0.1, 0.1])
    with pytest.raises(LimitsError, match=r"half_extents\[1\] must be > 0"):
        WorkspaceBox(np.eye(4), [0.1, 0.0, 0.1])


def test_safety_limits_validation() -> None:
    jl = limits()
    box = WorkspaceBox(np.eye(4), [0.1, 0.1, 0.1])
    ok = SafetyLimits(jl, box, 0.1, 0.02, 0.05, 0.02, 0.01)
    assert ok.commandable_states == frozenset({4}) and ok.min_connection_quality == 2
    for bad in (4, 1, 0, -1, True, 2.0):
        with pytest.raises(LimitsError, match="min_connection_quality"):
            SafetyLimits(jl, box, 0.1, 0.02, 0.05, 0.02, 0.01, min_connection_quality=bad)  # type: ignore[arg-type]
    with pytest.raises(LimitsError, match="max_tool_speed"):
        SafetyLimits(jl, box, 0.0, 0.02, 0.05, 0.02, 0.01)
    with pytest.raises(LimitsError, match="state_timeout"):
        SafetyLimits(jl, box, 0.1, 0.02, NAN, 0.02, 0.01)
    with pytest.raises(LimitsError, match="min_manipulability"):
        SafetyLimits(jl, box, 0.1, -0.1, 0.05, 0.02, 0.01)
    with pytest.raises(LimitsError, match="commandable_states"):
        SafetyLimits(jl, box, 0.1, 0.02, 0.05, 0.02, 0.01, frozenset())
    with pytest.raises(LimitsError, match="commandable_states"):
        SafetyLimits(jl, box, 0.1, 0.02, 0.05, 0.02, 0.01, frozenset({True}))  # type: ignore[arg-type]


def test_joint_limits_from_urdf() -> None:
    from hardware.robot_description import robot_spec, urdf

    spec = robot_spec("med14")
    jl = joint_limits_from_urdf(urdf("med14"), margin=math.radians(5), velocity_scale=0.5, a_max=5.0, max_step=0.005)
    assert np.allclose(jl.q_max, spec.q_max) and np.allclose(jl.upper, np.array(spec.q_max) - math.radians(5))
    assert np.allclose(jl.v_max, 0.5 * np.array(spec.v_max))
    with pytest.raises(LimitsError, match="velocity_scale"):
        joint_limits_from_urdf(urdf("med7"), margin=0.1, velocity_scale=1.5, a_max=5.0, max_step=0.005)
    with pytest.raises(LimitsError, match="pinocchio"):
        joint_limits_from_urdf("<robot", margin=0.1, velocity_scale=0.5, a_max=5.0, max_step=0.005)


# ------------------------------------------------------------------ clamp
@settings(max_examples=200, deadline=None)
@given(st.lists(num(-100, 100), min_size=N, max_size=N))
def test_scale_to_velocity_limits_property(qd_list: list[float]) -> None:
    qd = np.array(qd_list)
    vmax = np.linspace(0.5, 2.0, N)
    scaled, factor = scale_to_velocity_limits(qd, vmax)
    assert 0.0 <= factor <= 1.0
    assert np.all(np.abs(scaled) <= vmax)
    if not np.all(np.isfinite(qd)):
        assert factor == 0.0 and np.all(scaled == 0.0)
        return
    assert np.allclose(scaled, factor * qd, rtol=1e-12, atol=1e-300)
    if np.all(np.abs(qd) <= vmax):
        assert factor == 1.0 and np.array_equal(scaled, qd)
    else:
        # uniform scaling: at least one joint is (within rounding) at its limit
        assert np.max(np.abs(scaled) / vmax) == pytest.approx(1.0, rel=1e-12)


def test_scale_to_velocity_limits_errors() -> None:
    with pytest.raises(SafetyError, match="v_max"):
        scale_to_velocity_limits(np.zeros(N), np.zeros(N))
    with pytest.raises(SafetyError, match="shape"):
        scale_to_velocity_limits(np.zeros(N), np.ones(3))
