"""The fixed-layout codec of the control path against the generic (rosbags) CDR codec: same bytes, same
states, same refusals — on every message Hypothesis draws, valid or not, and on arbitrary bytes.

Every test here runs twice: with the compiled common case (``hardware._lbr_wire``) and with lbr_codec's Python
code alone (:func:`codec_path`); ``tests/test_lbr_wire.py`` compares the two directly."""

from __future__ import annotations

import struct
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from hardware import lbr_codec
from hardware.arm import ArmState, ConnectionQuality, SessionState
from hardware.errors import HardwareError, MessageError
from hardware.lbr_codec import (
    JOINT_POSITION_COMMAND_CDR_SIZE,
    LBR_STATE_CDR_SIZE,
    arm_state_from_cdr,
    encode_joint_position_command,
    encode_lbr_state,
)
from hardware.ros_messages import MsgType, decode, encode, joint_position_command, new
from hardware.zenoh_arm import arm_state_from_lbr_state
from tests.conftest import assert_unwritable
from tests.lbr_state_builders import lbr_state_bytes

any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)
joints = st.lists(any_float, min_size=7, max_size=7)
mostly_finite = st.one_of(st.lists(st.floats(-10, 10), min_size=7, max_size=7), joints)
int8 = st.integers(-128, 127)


@pytest.fixture(autouse=True, scope="module", params=["native", "python"])
def codec_path(request: pytest.FixtureRequest) -> Iterator[str]:
    """Each test with the compiled common case in front, then with the Python code alone."""
    with pytest.MonkeyPatch.context() as mp:
        if request.param == "python":
            mp.setattr(lbr_codec, "_native_decode", None)
            mp.setattr(lbr_codec, "_native_encode", None)
        yield request.param


#: ``encode_lbr_state``'s keyword arguments, in its order (``lbr_state_bytes`` takes the same).
ENCODER_ARGS = ("sample_time", "modes", "sec", "nanosec", "measured", "ipo", "tracking")


def _generic(data: bytes, received: float) -> object:
    """The reference: rosbags decode + the contract check + ArmState's own checks."""
    try:
        return arm_state_from_lbr_state(decode(MsgType.LBR_STATE, data), received)
    except HardwareError as e:
        return type(e)


def _fast(data: bytes, received: float) -> object:
    try:
        return arm_state_from_cdr(data, received)
    except HardwareError as e:
        return type(e)


def _same(a: object, b: object) -> bool:
    if isinstance(a, type) or isinstance(b, type):
        return a is b
    fields = ("session_state", "connection_quality", "sample_time", "stamp", "received")
    return (
        np.array_equal(a.q, b.q)  # type: ignore[attr-defined]
        and np.array_equal(a.q_commanded, b.q_commanded)  # type: ignore[attr-defined]
        and all(getattr(a, f) == getattr(b, f) for f in fields)
    )


@st.composite
def lbr_states(draw: st.DrawFn) -> bytes:
    return lbr_state_bytes(  # drawn in the order of the fields
        sample_time=draw(st.one_of(st.floats(1e-4, 1.0), any_float)),
        modes=(
            draw(st.one_of(st.integers(0, 4), int8)),  # session_state
            draw(st.one_of(st.integers(0, 3), int8)),  # connection_quality
            *(draw(int8) for _ in range(6)),
        ),
        sec=draw(st.integers(0, 2**32 - 1)),
        nanosec=draw(st.one_of(st.integers(0, 999_999_999), st.integers(0, 2**32 - 1))),
        measured=np.array(draw(mostly_finite)),
        measured_torque=np.array(draw(mostly_finite)),
        commanded_torque=np.array(draw(mostly_finite)),
        external_torque=np.array(draw(mostly_finite)),
        ipo=np.array(draw(mostly_finite)),
        tracking=draw(st.one_of(st.floats(0, 1), any_float)),
    )


@settings(max_examples=300, deadline=None)
@given(lbr_states())
def test_property_fast_decode_agrees_with_the_generic_decoder(data: bytes) -> None:
    assert len(data) == LBR_STATE_CDR_SIZE
    fast, ref = _fast(data, 12.5), _generic(data, 12.5)
    assert fast is not None  # this layout is always taken by the fast path
    assert _same(fast, ref), (fast, ref)
    if isinstance(fast, ArmState):  # built without __post_init__: what it guarantees must hold all the same
        for a in (fast.q, fast.q_commanded):
            assert a.shape == (7,) and a.dtype == np.float64
            assert_unwritable(a)
        assert type(fast.session_state) is SessionState and type(fast.connection_quality) is ConnectionQuality
        assert all(type(x) is float for x in (fast.sample_time, fast.stamp, fast.received))


@settings(max_examples=300, deadline=None)
@given(
    st.one_of(
        st.binary(min_size=0, max_size=400),
        st.binary(min_size=LBR_STATE_CDR_SIZE, max_size=LBR_STATE_CDR_SIZE),  # the fixed length, any header
    )
)
@example(b"\x00\x01\x00\x00" + bytes(LBR_STATE_CDR_SIZE - 4 - 1))  # one byte short of the layout
@example(b"\x00\x01\x00\x00" + bytes(LBR_STATE_CDR_SIZE - 4 + 1))  # one byte over
def test_property_arbitrary_bytes_are_refused_or_left_to_the_generic_decoder(data: bytes) -> None:
    fast = _fast(data, 0.0)
    if len(data) != LBR_STATE_CDR_SIZE:
        assert fast is None, (len(data), fast)  # not the fixed layout: left to the generic decoder, never guessed
    elif fast is not None:  # the fixed layout (little-endian CDR): the same answer as the generic decoder
        assert data[:4] == b"\x00\x01\x00\x00"
        assert _same(fast, _generic(data, 0.0))


@settings(max_examples=100, deadline=None)
@given(st.binary(min_size=LBR_STATE_CDR_SIZE - 4, max_size=LBR_STATE_CDR_SIZE - 4))
def test_property_fixed_length_payloads_agree(body: bytes) -> None:
    data = b"\x00\x01\x00\x00" + body
    assert _same(_fast(data, 1.0), _generic(data, 1.0))


def test_other_layouts_are_left_to_the_generic_decoder() -> None:
    good = _valid_state()
    assert arm_state_from_cdr(good, 0.0) is not None
    assert arm_state_from_cdr(b"\x00\x00\x00\x00" + good[4:], 0.0) is None  # big-endian encapsulation
    assert arm_state_from_cdr(good + b"\x00\x00\x00\x00", 0.0) is None  # trailing padding
    assert arm_state_from_cdr(good[:-8], 0.0) is None


def _valid_state() -> bytes:
    return lbr_state_bytes(
        sample_time=0.001,
        modes=(4, 3, 0, 0, 0, 1, 0, 0),  # client_command_mode 1
        sec=5,
        nanosec=7,
        measured=np.linspace(-1, 1, 7),
        ipo=np.linspace(-1, 1, 7) + 1e-3,
        tracking=1.0,
    )  # torques zero


def test_refusals_name_the_field() -> None:
    raw = bytearray(_valid_state())
    bad = bytearray(raw)
    bad[4 + 24 + 56 : 4 + 24 + 56 + 8] = np.float64(np.nan).tobytes()  # measured_torque[0]
    with pytest.raises(MessageError, match="measured_torque: must be finite"):
        arm_state_from_cdr(bytes(bad), 0.0)
    bad = bytearray(raw)
    bad[4 + 8] = 9  # session_state
    with pytest.raises(MessageError, match="session_state: 9 is not an FRI session state; valid: 0 IDLE"):
        arm_state_from_cdr(bytes(bad), 0.0)
    s = arm_state_from_cdr(bytes(raw), 3.0)
    assert s is not None and s.received == 3.0 and s.stamp == pytest.approx(5.000000007)
    assert np.array_equal(s.q, np.linspace(-1, 1, 7))
    assert_unwritable(s.q)


@settings(max_examples=300, deadline=None)
@given(joints)
def test_property_command_encoding_is_byte_identical_or_refused_alike(q: list[float]) -> None:
    qa = np.array(q)
    try:
        ref: bytes | type = encode(MsgType.LBR_JOINT_POSITION_COMMAND, joint_position_command(qa))
    except MessageError:
        ref = MessageError
    try:
        fast: bytes | type = encode_joint_position_command(qa)
    except MessageError:
        fast = MessageError
    assert fast == ref
    if isinstance(fast, bytes):
        assert len(fast) == JOINT_POSITION_COMMAND_CDR_SIZE


def test_command_shape_is_checked() -> None:
    with pytest.raises(MessageError, match="7 finite values"):
        encode_joint_position_command(np.zeros(6))
    for not_numbers in (["0.1"] * 7, np.array(["0.1"] * 7), [True] * 7):  # numpy parses text, takes True as 1
        with pytest.raises(MessageError, match="7 finite values"):
            encode_joint_position_command(not_numbers)  # type: ignore[arg-type]


def test_huge_finite_arrays_whose_sum_overflows_are_accepted_like_the_generic_decoder_does() -> None:
    """The fast path first sums the 35 array values (NaN or ±inf make it non-finite); a sum that overflows on
    finite values must fall through to the exact check and be accepted, not refused."""
    big = np.full(7, 1e308)
    msg = new(
        MsgType.LBR_STATE,
        sample_time=1e-3,
        session_state=4,
        connection_quality=3,
        measured_joint_position=big,
        commanded_torque=big,
        measured_torque=big,
        ipo_joint_position=big,
    )
    data = encode(MsgType.LBR_STATE, msg)
    fast, ref = _fast(data, 1.0), _generic(data, 1.0)
    assert isinstance(fast, ArmState) and fast.q[0] == 1e308
    assert _same(fast, ref)
    bad = big.copy()
    bad[3] = -np.inf
    data = encode(MsgType.LBR_STATE, new(MsgType.LBR_STATE, sample_time=1e-3, measured_torque=bad))
    with pytest.raises(MessageError, match=r"LBRState.measured_torque: must be finite"):
        arm_state_from_cdr(data, 1.0)


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
any_joints = st.lists(any_float, min_size=7, max_size=7)


@settings(max_examples=300, deadline=None)
@given(
    sample_time=any_float,
    modes=st.tuples(int8, int8, int8, int8, int8, int8, int8, int8),
    sec=st.integers(0, 2**32 - 1),
    nanosec=st.integers(0, 2**32 - 1),
    measured=any_joints,
    ipo=any_joints,
    tracking=any_float,
)
def test_property_the_state_encoder_is_byte_identical_to_the_generic_one(
    sample_time: float,
    modes: tuple[int, int, int, int, int, int, int, int],
    sec: int,
    nanosec: int,
    measured: list[float],
    ipo: list[float],
    tracking: float,
) -> None:
    """What the mock KUKA publishes every 1 ms: the fixed-layout encoder, checked against rosbags'."""
    values = (sample_time, modes, sec, nanosec, np.array(measured), np.array(ipo), tracking)
    fields: dict[str, object] = dict(zip(ENCODER_ARGS, values, strict=True))
    assert encode_lbr_state(**fields) == lbr_state_bytes(**fields)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "field, value",
    [("modes", (128, 3, 0, 0, 2, 1, 1, 0)), ("sec", -1), ("nanosec", 2**32), ("measured", np.zeros(6))],
)
def test_the_state_encoder_refuses_what_does_not_fit_naming_the_message(field: str, value: object) -> None:
    valid = (1e-3, (4, 3, 0, 0, 2, 1, 1, 0), 1, 2, np.zeros(7), np.zeros(7), 1.0)
    fields: dict[str, object] = dict(zip(ENCODER_ARGS, valid, strict=True))
    fields[field] = value
    with pytest.raises(MessageError, match="LBRState: cannot encode these fields"):
        encode_lbr_state(**fields)  # type: ignore[arg-type]


def test_a_fast_decode_sets_every_field_of_arm_state() -> None:
    """The fast path builds ArmState without its __init__: a field added to ArmState must be set there too."""
    import dataclasses

    data = encode(MsgType.LBR_STATE, new(MsgType.LBR_STATE, sample_time=1e-3, session_state=4, connection_quality=3))
    state = arm_state_from_cdr(data, 2.0)
    assert state is not None
    assert set(vars(state)) == {f.name for f in dataclasses.fields(ArmState)}
    for a in (state.q, state.q_commanded):  # nothing can write the joints: not the arrays, not what they view
        assert_unwritable(a)


def test_the_fri_1_layout_is_refused_not_misread() -> None:
    """The FRI 1.x build of lbr_fri_idl carries commanded_joint_position (a 6th array: 372 bytes). Read with
    the FRI >= 2 definition its arrays would shift by one (torques read as positions): it is refused."""
    fri1 = b"\x00\x01\x00\x00" + struct.pack("<d8bII42dd", 1e-3, 4, 3, 0, 0, 0, 1, 0, 0, 5, 7, *np.zeros(42), 1.0)
    assert len(fri1) == 372 and arm_state_from_cdr(fri1, 0.0) is None  # not the fixed layout
    with pytest.raises(MessageError):
        decode(MsgType.LBR_STATE, fri1)
