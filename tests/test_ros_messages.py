"""ROS 2 messages of the wire: CDR test vectors, round trips, decoder robustness, ros2msg schemas."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from mcap_ros2._dynamic import generate_dynamic

from hardware.errors import MessageError
from hardware.ros_messages import (
    MsgType,
    decode,
    encode,
    header,
    joint_position_command,
    joint_state,
    msg_definition,
    msg_definitions,
    new,
    normalize_type,
    ros2msg_schema,
    stamp_seconds,
    time_msg,
    validate_lbr_state,
)
from tests.lbr_state_builders import MODE_FIELDS

# -- test vectors --------------------------------------------------------------------------------------
# LBRJointPositionCommand{joint_position: [1, -1, 0.5, 0, 2, -0.25, 3]}: CDR little-endian encapsulation
# (00 01 00 00), then seven IEEE-754 doubles, little endian, no padding (offset 0 is 8-aligned).
CMD_VECTOR_Q = [1.0, -1.0, 0.5, 0.0, 2.0, -0.25, 3.0]
CMD_VECTOR = bytes.fromhex(
    "00010000"
    "000000000000f03f"  # 1.0   = 0x3FF0000000000000
    "000000000000f0bf"  # -1.0  = 0xBFF0000000000000
    "000000000000e03f"  # 0.5   = 0x3FE0000000000000
    "0000000000000000"  # 0.0
    "0000000000000040"  # 2.0   = 0x4000000000000000
    "000000000000d0bf"  # -0.25 = 0xBFD0000000000000
    "0000000000000840"  # 3.0   = 0x4008000000000000
)


def test_joint_position_command_vector_encode() -> None:
    assert encode(MsgType.LBR_JOINT_POSITION_COMMAND, joint_position_command(CMD_VECTOR_Q)) == CMD_VECTOR
    assert len(CMD_VECTOR) == 4 + 7 * 8


def test_joint_position_command_vector_decode_both_endiannesses() -> None:
    msg = decode(MsgType.LBR_JOINT_POSITION_COMMAND, CMD_VECTOR)
    assert msg.joint_position.tolist() == CMD_VECTOR_Q
    big = b"\x00\x00\x00\x00" + struct.pack(">7d", *CMD_VECTOR_Q)  # CDR_BE, as a big-endian DDS host sends
    assert decode(MsgType.LBR_JOINT_POSITION_COMMAND, big).joint_position.tolist() == CMD_VECTOR_Q


def _lbr_state_fields() -> dict[str, object]:
    rng = np.random.default_rng(7)
    return {
        "sample_time": 0.005,
        "session_state": 4,
        "connection_quality": 3,
        "safety_state": 0,
        "operation_mode": 2,
        "drive_state": 2,
        "client_command_mode": 1,
        "overlay_type": 1,
        "control_mode": 0,
        "time_stamp_sec": 1_700_000_000,
        "time_stamp_nano_sec": 123_456_789,
        "measured_joint_position": rng.uniform(-2, 2, 7),
        "measured_torque": rng.uniform(-50, 50, 7),
        "commanded_torque": rng.uniform(-50, 50, 7),
        "external_torque": rng.uniform(-5, 5, 7),
        "ipo_joint_position": rng.uniform(-2, 2, 7),
        "tracking_performance": 0.75,
    }


def test_lbr_state_vector_matches_hand_layout() -> None:
    """float64 @0, 8×int8 @8, 2×uint32 @16, 5×float64[7] @24, float64 @304: 312 bytes after the header (the
    FRI >= 2 layout of lbr_fri_idl: no commanded_joint_position)."""
    f = _lbr_state_fields()
    expected = b"\x00\x01\x00\x00" + struct.pack(
        "<d8b2I35dd",
        f["sample_time"],
        *(
            int(f[k])  # type: ignore[call-overload]
            for k in MODE_FIELDS
        ),
        f["time_stamp_sec"],
        f["time_stamp_nano_sec"],
        *np.concatenate(
            [
                f[k]  # type: ignore[misc]
                for k in (
                    "measured_joint_position",
                    "measured_torque",
                    "commanded_torque",
                    "external_torque",
                    "ipo_joint_position",
                )
            ]
        ),
        f["tracking_performance"],
    )
    assert len(expected) == 4 + 312
    assert encode(MsgType.LBR_STATE, new(MsgType.LBR_STATE, **f)) == expected


def test_lbr_state_round_trip() -> None:
    f = _lbr_state_fields()
    msg = decode(MsgType.LBR_STATE, encode(MsgType.LBR_STATE, new(MsgType.LBR_STATE, **f)))
    validate_lbr_state(msg)
    for k, v in f.items():
        np.testing.assert_array_equal(getattr(msg, k), v, err_msg=k)


def test_joint_state_round_trip() -> None:
    names = tuple(f"A{i}" for i in range(1, 8))
    q = np.linspace(-1, 1, 7)
    raw = encode(MsgType.JOINT_STATE, joint_state(12.5, names, q, q * 0.1, np.zeros(7)))
    msg = decode(MsgType.JOINT_STATE, raw)
    assert tuple(msg.name) == names
    np.testing.assert_array_equal(msg.position, q)
    assert stamp_seconds(msg.header.stamp) == pytest.approx(12.5)


def test_project_messages_round_trip() -> None:
    truth = new(
        MsgType.SIM_TRUTH,
        header=header(1.25, "link_0"),
        attachment_base=new("geometry_msgs/msg/Point", x=0.5, y=-0.1, z=0.03),
        cut_radius=0.003,
        cut_dwell=1.0,
        seed=42,
    )
    out = decode(MsgType.SIM_TRUTH, encode(MsgType.SIM_TRUTH, truth))
    assert (out.attachment_base.x, out.attachment_base.y, out.cut_radius, out.seed) == (0.5, -0.1, 0.003, 42)
    assert out.header.frame_id == "link_0"
    cmd = new(MsgType.CAUTERY_COMMAND, enable=True, mode="cut", seq=2**32 - 1)
    out = decode(MsgType.CAUTERY_COMMAND, encode(MsgType.CAUTERY_COMMAND, cmd))
    assert (out.enable, out.mode, out.seq) == (True, "cut", 2**32 - 1)


def test_every_project_type_is_registered_with_its_definition() -> None:
    defs = msg_definitions()
    for t in MsgType:
        assert normalize_type(t) == t.value
        if t.value.startswith(("cautery_msgs/", "lbr_fri_idl/")):
            assert t.value in defs
    assert "github.com/lbr-stack/lbr_fri_idl" in defs["lbr_fri_idl/msg/LBRState"]
    assert "float64[7] joint_position" in defs["lbr_fri_idl/msg/LBRJointPositionCommand"]
    assert "string frame_id" in msg_definition("std_msgs/msg/Header")
    assert normalize_type("sensor_msgs/JointState") == "sensor_msgs/msg/JointState"


@pytest.mark.parametrize("msg_type", list(MsgType))
def test_ros2msg_schema_is_read_by_mcap_ros2(msg_type: MsgType) -> None:
    """The concatenated schema parses with mcap-ros2-support and decodes our CDR to the same values."""
    schema = ros2msg_schema(msg_type)
    if msg_type.value.startswith("cautery_msgs/"):
        assert "\n" + "=" * 80 + "\nMSG: std_msgs/Header\n" in schema
    decoders = generate_dynamic(msg_type.value, schema)
    fields: dict[str, object] = {}
    if msg_type == MsgType.LBR_STATE:
        fields = _lbr_state_fields()
    elif msg_type == MsgType.LBR_JOINT_POSITION_COMMAND:
        fields = {"joint_position": CMD_VECTOR_Q}
    elif msg_type != MsgType.JOINT_STATE:
        fields = {"header": header(3.5, "base")}
    raw = encode(msg_type, new(msg_type, **fields))
    decoded = decoders[msg_type.value](raw)
    for k, v in fields.items():
        if k == "header":
            assert decoded.header.frame_id == "base" and decoded.header.stamp.sec == 3
        else:
            np.testing.assert_array_equal(np.asarray(getattr(decoded, k)), np.asarray(v), err_msg=k)


# -- errors --------------------------------------------------------------------------------------------
def test_decode_error_names_type_and_length() -> None:
    with pytest.raises(MessageError, match=r"LBRJointPositionCommand: 20 bytes"):
        decode(MsgType.LBR_JOINT_POSITION_COMMAND, CMD_VECTOR[:20])
    with pytest.raises(MessageError, match="LBRState: 60 bytes"):
        decode(MsgType.LBR_STATE, CMD_VECTOR)  # a command is not a state


def test_unknown_types_and_fields_are_refused() -> None:
    with pytest.raises(MessageError, match="close matches"):
        normalize_type("sensor_msgs/msg/JointStates")
    with pytest.raises(MessageError, match="valid fields"):
        new(MsgType.SIM_EVENT, knd="x")
    with pytest.raises(MessageError, match="fixed array needs 7"):
        new(MsgType.LBR_JOINT_POSITION_COMMAND, joint_position=[0.0] * 6)
    with pytest.raises(MessageError, match="7 finite"):
        joint_position_command([0.0] * 6 + [math.inf])
    with pytest.raises(MessageError, match="expected a lbr_fri_idl/msg/LBRState"):
        encode(MsgType.LBR_STATE, joint_position_command(CMD_VECTOR_Q))
    with pytest.raises(MessageError, match="time stamp"):
        time_msg(-1.0)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("measured_joint_position", [0.0] * 6 + [math.nan], "measured_joint_position: must be finite"),
        ("external_torque", [math.inf] + [0.0] * 6, "external_torque: must be finite"),
        ("sample_time", 0.0, "sample_time"),
        ("sample_time", math.nan, "sample_time"),
        ("session_state", 5, "not an FRI session state"),
        ("session_state", -1, "not an FRI session state"),
        ("connection_quality", 4, "not an FRI quality"),
        ("time_stamp_nano_sec", 1_000_000_000, "nano_sec"),
        ("tracking_performance", math.nan, "tracking_performance"),
    ],
)
def test_lbr_state_validation(field: str, value: object, match: str) -> None:
    f = _lbr_state_fields()
    f[field] = value
    msg = decode(MsgType.LBR_STATE, encode(MsgType.LBR_STATE, new(MsgType.LBR_STATE, **f)))
    with pytest.raises(MessageError, match=match):
        validate_lbr_state(msg)


# -- properties ----------------------------------------------------------------------------------------
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
any_float = st.floats(width=64)


@settings(max_examples=200, deadline=None)
@given(st.lists(any_float, min_size=7, max_size=7))
def test_command_round_trip_is_bit_exact(q: list[float]) -> None:
    msg = new(MsgType.LBR_JOINT_POSITION_COMMAND, joint_position=q)
    raw = encode(MsgType.LBR_JOINT_POSITION_COMMAND, msg)
    assert raw == b"\x00\x01\x00\x00" + struct.pack("<7d", *q)
    out = decode(MsgType.LBR_JOINT_POSITION_COMMAND, raw).joint_position
    assert out.tobytes() == np.asarray(q, dtype=np.float64).tobytes()


@settings(max_examples=100, deadline=None)
@given(
    st.fixed_dictionaries(
        {
            "sample_time": finite,
            "session_state": st.integers(-128, 127),
            "connection_quality": st.integers(-128, 127),
            "control_mode": st.integers(-128, 127),
            "time_stamp_sec": st.integers(0, 2**32 - 1),
            "time_stamp_nano_sec": st.integers(0, 2**32 - 1),
            "measured_joint_position": st.lists(finite, min_size=7, max_size=7),
            "external_torque": st.lists(finite, min_size=7, max_size=7),
            "tracking_performance": finite,
        }
    )
)
def test_lbr_state_round_trip_property(fields: dict[str, object]) -> None:
    out = decode(MsgType.LBR_STATE, encode(MsgType.LBR_STATE, new(MsgType.LBR_STATE, **fields)))
    for k, v in fields.items():
        np.testing.assert_array_equal(getattr(out, k), v, err_msg=k)


@settings(max_examples=100, deadline=None)
@given(st.text(max_size=40), st.text(max_size=40), finite)
def test_sim_event_round_trip_property(kind: str, detail: str, value: float) -> None:
    msg = new(MsgType.SIM_EVENT, header=header(1.0), kind=kind, detail=detail, value=value)
    out = decode(MsgType.SIM_EVENT, encode(MsgType.SIM_EVENT, msg))
    assert (out.kind, out.detail, out.value) == (kind, detail, value)


DECODED_TYPES = [
    MsgType.LBR_JOINT_POSITION_COMMAND,
    MsgType.LBR_STATE,
    MsgType.JOINT_STATE,
    MsgType.CAUTERY_COMMAND,
    MsgType.CAUTERY_STATUS,
    MsgType.SIM_TRUTH,
    MsgType.SIM_CONTROL,
    MsgType.SIM_EVENT,
]


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(DECODED_TYPES), st.binary(max_size=512))
def test_decoder_raises_only_message_error_on_random_bytes(msg_type: MsgType, data: bytes) -> None:
    try:
        decode(msg_type, data)
    except MessageError as e:
        assert f"{len(data)} bytes" in str(e)


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from(DECODED_TYPES),
    st.integers(0, 400),
    st.integers(0, 255),
    st.integers(0, 400),
)
def test_decoder_on_corrupted_valid_messages(msg_type: MsgType, pos: int, byte: int, cut: int) -> None:
    """Flip one byte and truncate: a well-formed message or MessageError, nothing else."""
    fields: dict[str, object] = {}
    if msg_type not in (MsgType.LBR_JOINT_POSITION_COMMAND, MsgType.LBR_STATE, MsgType.JOINT_STATE):
        fields["header"] = header(5.0, "frame")
    if msg_type == MsgType.JOINT_STATE:
        fields = {"name": ["A1", "A2"], "position": [0.1, 0.2]}
    raw = bytearray(encode(msg_type, new(msg_type, **fields)))
    if raw:
        raw[pos % len(raw)] = byte
    data = bytes(raw[: max(len(raw) - cut % (len(raw) + 1), 0)])
    try:
        msg = decode(msg_type, data)
    except MessageError:
        return
    # what it decoded is a well-formed message of that type: it encodes, and reads back as itself
    assert repr(decode(msg_type, encode(msg_type, msg))) == repr(msg)


@settings(max_examples=300, deadline=None)
@given(
    st.one_of(
        st.floats(0.0, 2.0**31, exclude_max=True),
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(-(2**40), 2**40),
        st.text(max_size=3),
        st.none(),
        st.booleans(),
    )
)
@example(5.9999999999)  # before the review: 5.999999999 s (0.9 ns off) instead of 6 s
@example(2.0**31 - 1e-7)
@example(math.nextafter(2.0**31, 0.0))
def test_property_time_stamp_round_trip(t: object) -> None:
    """A valid stamp survives Time → CDR → Time within 1 ns; anything else is a MessageError (before the
    review a str or None raised TypeError from ``math.isfinite``)."""
    try:
        msg = time_msg(t)  # type: ignore[arg-type]
    except MessageError:
        assert isinstance(t, bool) or not isinstance(t, (int, float)) or not (0.0 <= t < 2.0**31)
        return
    hdr = new("std_msgs/msg/Header", stamp=msg)
    out = decode(MsgType.SIM_EVENT, encode(MsgType.SIM_EVENT, new(MsgType.SIM_EVENT, header=hdr)))
    assert 0 <= out.header.stamp.nanosec < 1_000_000_000
    tf = float(t)  # type: ignore[arg-type]
    assert abs(stamp_seconds(out.header.stamp) - tf) <= 0.5e-9 + 4.0 * math.ulp(tf)  # nearest ns, then rounding
