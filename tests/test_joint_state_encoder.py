"""The mock KUKA's JointState template encoder: byte-identical to rosbags' for every stamp and value."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.errors import MessageError
from hardware.robot_description import JOINT_NAMES
from hardware.ros_messages import MsgType, decode, encode, joint_state
from sim_mock.errors import SimError
from sim_mock.joint_state_encoder import JointStateEncoder

values = st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=7, max_size=7)
stamps = st.one_of(st.floats(0.0, 2.0**31, exclude_max=True), st.sampled_from([0.0, 5.9999999999, 2.0**31 - 1e-3]))


@settings(max_examples=300, deadline=None)
@given(t=stamps, position=values, velocity=values, effort=values)
def test_property_byte_identical_to_the_generic_encoder(
    t: float, position: list[float], velocity: list[float], effort: list[float]
) -> None:
    enc = JointStateEncoder(JOINT_NAMES)
    p, v, e = np.array(position), np.array(velocity), np.array(effort)
    assert enc.encode(t, p, v, e) == encode(MsgType.JOINT_STATE, joint_state(t, JOINT_NAMES, p, v, e))


@pytest.mark.parametrize("frame_id", ["", "base", "a_longer_frame_name"])
@pytest.mark.parametrize("names", [JOINT_NAMES, ("j1", "joint_2", "x", "yy", "zzz", "wwww", "v" * 9)])
def test_other_names_and_frames_round_trip(names: tuple[str, ...], frame_id: str) -> None:
    enc = JointStateEncoder(names, frame_id)
    q = np.linspace(-1.0, 1.0, 7)
    raw = enc.encode(12.25, q, 2 * q, 3 * q)
    msg = decode(MsgType.JOINT_STATE, raw)
    assert list(msg.name) == list(names) and msg.header.frame_id == frame_id
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 250_000_000)
    np.testing.assert_array_equal(msg.position, q)
    np.testing.assert_array_equal(msg.velocity, 2 * q)
    np.testing.assert_array_equal(msg.effort, 3 * q)
    ref = joint_state(12.25, names, q, 2 * q, 3 * q)
    ref.header.frame_id = frame_id
    assert raw == encode(MsgType.JOINT_STATE, ref)


def test_refusals_name_the_input() -> None:
    with pytest.raises(SimError, match=r"needs 7 joint names, got 6"):
        JointStateEncoder(JOINT_NAMES[:6])
    enc = JointStateEncoder(JOINT_NAMES)
    with pytest.raises(SimError, match=r"velocity must have shape \(7,\), got \(8,\)"):
        enc.encode(1.0, np.zeros(7), np.zeros(8), np.zeros(7))
    with pytest.raises(MessageError, match=r"time stamp must be a finite number within \[0, 2\^31\) s"):
        enc.encode(-1.0, np.zeros(7), np.zeros(7), np.zeros(7))
