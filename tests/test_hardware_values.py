"""Validators of the ``hardware`` value types: arbitrary input gives a valid value or ``HardwareError`` naming
the field, never another exception; valid input is normalised (enums, floats, tuples) and kept exactly.

Before the review, ``ArmState`` took any session state / quality / time (a str session state became an
``ArmState`` whose ``commandable`` raised TypeError), ``CauteryState`` validated nothing, ``CameraIntrinsics``
took a float width, and ``urdf`` accepted a tool transform with a projective last row.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from hardware.arm import ArmState, ConnectionQuality, SessionState
from hardware.camera import CameraIntrinsics, DepthFrame
from hardware.cautery import CauteryMode, CauteryState
from hardware.errors import HardwareError, RobotDescriptionError
from hardware.kinematics import RobotKinematics
from hardware.robot_description import FLANGE_FRAME, urdf
from tests.conftest import assert_unwritable


class Hostile:
    def __float__(self) -> float:
        raise RuntimeError("no float")

    def __repr__(self) -> str:
        raise RuntimeError("no repr")


junk = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**400), max_value=10**400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
    st.lists(st.floats(), max_size=8),
    st.just(Hostile()),
)
joints = st.lists(st.floats(-3.0, 3.0), min_size=7, max_size=7)


@settings(max_examples=300, deadline=None)
@given(
    q=st.one_of(joints, junk),
    session=st.one_of(st.sampled_from(list(SessionState)), st.integers(-2, 6), junk),
    quality=st.one_of(st.sampled_from(list(ConnectionQuality)), st.integers(-2, 5), junk),
    sample_time=st.one_of(st.floats(1e-4, 1.0), junk),
    stamp=st.one_of(st.floats(0.0, 2e9), junk),
    received=st.one_of(st.floats(0.0, 1e6), junk),
)
def test_property_arm_state(
    q: object, session: object, quality: object, sample_time: object, stamp: object, received: object
) -> None:
    try:
        s = ArmState(q, q, session, quality, sample_time, stamp, received)  # type: ignore[arg-type]
    except HardwareError as e:
        assert str(e).startswith("arm state: ")
        return
    assert isinstance(s.session_state, SessionState) and isinstance(s.connection_quality, ConnectionQuality)
    assert s.q.shape == (7,)
    for a in (s.q, s.q_commanded):
        assert_unwritable(a)
    np.testing.assert_array_equal(s.q, np.asarray(q, dtype=float))
    for x in (s.sample_time, s.stamp, s.received):
        assert type(x) is float and math.isfinite(x)
    assert s.sample_time > 0.0
    assert s.commandable == (s.session_state is SessionState.COMMANDING_ACTIVE and s.connection_quality >= 2)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=7, max_size=7))
def test_property_arm_state_float64_arrays_are_checked_as_lists_are(values: list[float]) -> None:
    """A float64 (7,) array takes a quicker check (the 1 kHz state path): it must refuse and accept exactly what
    the full check does — NaN, ±inf, and huge finite values whose sum overflows (accepted) — and keep a copy."""
    q = np.array(values, dtype=np.float64)

    def build(x: object) -> ArmState | str:
        try:
            return ArmState(x, x, 4, 3, 1e-3, 0.0, 0.0)  # type: ignore[arg-type]
        except HardwareError as e:
            return str(e)

    fast, full = build(q), build(list(values))
    if isinstance(full, str):
        assert fast == full
        return
    assert isinstance(fast, ArmState)
    np.testing.assert_array_equal(fast.q, full.q)
    assert fast.q is not q
    assert_unwritable(fast.q)
    q[0] = 123.0  # the caller's array is not the state's
    assert fast.q[0] == full.q[0]


def test_arm_state_joints_must_be_numbers_not_text_or_bools() -> None:
    for not_numbers in (["0.1"] * 7, [b"1"] * 7, [True] * 7):  # numpy would parse text and take True as 1.0
        with pytest.raises(HardwareError, match="must be 7 numbers"):
            ArmState(not_numbers, np.zeros(7), 4, 3, 1e-3, 0.0, 0.0)  # type: ignore[arg-type]


def test_arm_state_accepts_huge_finite_joints_whose_sum_overflows() -> None:
    s = ArmState(np.full(7, 1e308), np.zeros(7), 4, 3, 1e-3, 0.0, 0.0)  # type: ignore[arg-type]
    assert s.q[0] == 1e308


def test_arm_state_names_the_options() -> None:
    with pytest.raises(HardwareError, match=r"session_state 'active' is not valid; valid: 0 IDLE.*4 COMMANDING_ACTIVE"):
        ArmState(np.zeros(7), np.zeros(7), "active", ConnectionQuality.GOOD, 1e-3, 0.0, 0.0)  # type: ignore[arg-type]
    with pytest.raises(HardwareError, match="received must be a finite number"):
        ArmState(np.zeros(7), np.zeros(7), 4, 3, 1e-3, 0.0, math.nan)  # type: ignore[arg-type]
    s = ArmState(np.zeros(7), np.zeros(7), np.int8(4), np.int8(3), 1e-3, 0.0, 0.0)  # type: ignore[arg-type]
    assert s.session_state is SessionState.COMMANDING_ACTIVE and s.commandable


@settings(max_examples=300, deadline=None)
@given(
    enabled=st.one_of(st.booleans(), junk),
    mode=st.one_of(st.sampled_from(list(CauteryMode)), st.sampled_from(["cut", "off", "CUT"]), junk),
    stamp=st.one_of(st.floats(0.0, 1e6), junk),
    fault=st.one_of(st.text(max_size=8), junk),
)
def test_property_cautery_state(enabled: object, mode: object, stamp: object, fault: object) -> None:
    try:
        s = CauteryState(enabled, mode, stamp, fault)  # type: ignore[arg-type]
    except HardwareError as e:
        assert str(e).startswith("cautery state: ")
        return
    assert type(s.enabled) is bool and isinstance(s.mode, CauteryMode) and isinstance(s.fault, str)
    assert not (s.enabled and s.mode is CauteryMode.OFF)  # energy on with no output mode is refused
    assert type(s.stamp) is float and math.isfinite(s.stamp)


@settings(max_examples=300, deadline=None)
@given(
    width=st.one_of(st.integers(-2, 2000), junk),
    height=st.one_of(st.integers(-2, 2000), junk),
    fx=st.one_of(st.floats(-10.0, 2000.0), junk),
    ppx=st.one_of(st.floats(-10.0, 2000.0), junk),
    coeffs=st.one_of(st.lists(st.floats(-1.0, 1.0), min_size=5, max_size=5), junk),
    model=st.one_of(st.sampled_from(["none", "brown_conrady"]), junk),
)
def test_property_camera_intrinsics(
    width: object, height: object, fx: object, ppx: object, coeffs: object, model: object
) -> None:
    try:
        ci = CameraIntrinsics(width, height, fx, fx, ppx, 0.0, model, coeffs)  # type: ignore[arg-type]
    except HardwareError as e:
        assert str(e).startswith("intrinsics: ")
        return
    assert type(ci.width) is int and type(ci.height) is int and ci.width >= 1 and ci.height >= 1
    assert ci.fx > 0.0 and 0.0 <= ci.ppx <= ci.width and isinstance(ci.model, str)
    assert isinstance(ci.coeffs, tuple) and len(ci.coeffs) == 5 and all(type(c) is float for c in ci.coeffs)
    assert ci.matrix().shape == (3, 3)


@settings(max_examples=200, deadline=None)
@given(
    shape=st.tuples(st.integers(1, 4), st.integers(1, 4)),
    dtype=st.sampled_from([np.uint16, np.uint8, np.float32]),
    scale=st.one_of(st.floats(0.0, 1.5), junk),
    timestamp=st.one_of(st.floats(-1e9, 1e9), junk),
    frame_number=st.one_of(st.integers(-2, 10**6), junk),
)
def test_property_depth_frame(
    shape: tuple[int, int], dtype: type, scale: object, timestamp: object, frame_number: object
) -> None:
    intr = CameraIntrinsics(width=3, height=2, fx=10.0, fy=10.0, ppx=1.5, ppy=1.0)
    depth = np.zeros(shape, dtype=dtype)
    try:
        f = DepthFrame(depth, scale, intr, timestamp, frame_number)  # type: ignore[arg-type]
    except HardwareError as e:
        assert str(e).startswith("depth frame: ")
        return
    assert f.depth.shape == (2, 3) and f.depth.dtype == np.uint16
    assert 0.0 < f.depth_scale < 1.0 and math.isfinite(f.timestamp) and type(f.frame_number) is int
    assert f.frame_number >= 0


def test_depth_frame_refuses_what_is_not_an_image() -> None:
    intr = CameraIntrinsics(width=3, height=2, fx=10.0, fy=10.0, ppx=1.5, ppy=1.0)
    with pytest.raises(HardwareError, match="depth must be a numpy uint16 image"):
        DepthFrame([[0, 0, 0], [0, 0, 0]], 1e-4, intr, 0.0)  # type: ignore[arg-type]
    with pytest.raises(HardwareError, match="meta"):
        DepthFrame(np.zeros((2, 3), np.uint16), 1e-4, intr, 0.0, meta={1: 2.0})  # type: ignore[dict-item]


@settings(max_examples=60, deadline=None)
@given(
    rotvec=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    t=st.lists(st.floats(-0.3, 0.3), min_size=3, max_size=3),
    last_row=st.sampled_from([(0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.1, 1.0), (0.0, 0.0, 0.0, 2.0)]),
    q=joints,
)
def test_property_tool_transform_round_trips_through_the_urdf(
    rotvec: list[float], t: list[float], last_row: tuple[float, ...], q: list[float]
) -> None:
    """A rigid T_flange_tcp gives a URDF whose tcp is exactly flange · T; anything else is refused."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    T[3] = last_row
    if last_row != (0.0, 0.0, 0.0, 1.0):
        with pytest.raises(RobotDescriptionError, match="last row"):
            urdf("med7", T)
        return
    kin = RobotKinematics("med7", T)
    qa = np.array(q)
    expected = kin.frame_pose(qa, FLANGE_FRAME) @ T
    assert np.allclose(kin.tcp_pose(qa), expected, atol=1e-9)


@pytest.mark.parametrize(
    "bad",
    [np.diag([1.0, 1.0, -1.0, 1.0]), np.zeros((4, 4)), np.eye(3), "T", [[math.nan] * 4] * 4, Hostile()],
)
def test_tool_transform_refusals(bad: object) -> None:
    with pytest.raises(RobotDescriptionError, match="T_flange_tcp"):
        urdf("med7", bad)  # type: ignore[arg-type]
