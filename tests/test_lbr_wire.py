"""The compiled common case of the control path's codec (``hardware._lbr_wire``, ``hardware/lbr_wire.c``) against
lbr_codec's Python code: it takes exactly the valid states and the 7 finite float64 commands, builds them alike
(values, types, joints nothing can write), and returns None for everything else, which Python then decides."""

from __future__ import annotations

import array

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware import lbr_codec
from hardware.arm import ArmState, ConnectionQuality, SessionState
from hardware.errors import HardwareError, MessageError
from hardware.lbr_codec import native_codec_available
from tests.conftest import assert_unwritable
from tests.test_lbr_codec import _same, _valid_state, any_float, joints, lbr_states

try:
    from hardware import _lbr_wire
except ImportError:  # the first test says so; the others fail on it
    _lbr_wire = None  # type: ignore[assignment]


def test_the_compiled_codec_is_built_and_used_by_default() -> None:
    assert _lbr_wire is not None, "hardware/_lbr_wire*.so is not built (pip install -e ., or setup.py build_ext)"
    assert lbr_codec._lbr_wire is _lbr_wire and native_codec_available()


def test_it_binds_once() -> None:
    """lbr_codec binds it at import; a second bind (another ArmState, other tables) is refused, not taken."""
    with pytest.raises(RuntimeError, match="already bound"):
        _lbr_wire.bind(ArmState, (), (), np.frombuffer, object.__new__, 1.0)


def _python_decode(data: bytes, received: float) -> object:
    try:
        return lbr_codec._arm_state_from_cdr(data, received)
    except HardwareError as e:
        return type(e)


@settings(max_examples=400, deadline=None)
@given(lbr_states(), st.one_of(st.floats(0.0, 1e6), any_float))
def test_property_the_compiled_decode_takes_exactly_the_valid_states_and_builds_them_alike(
    data: bytes, received: float
) -> None:
    """The C decode returns a state exactly when the Python code returns one, and the same state; for every
    other message (or receive time) it returns None, leaving the refusal and its message to Python."""
    native = _lbr_wire.decode_state(data, received)
    ref = _python_decode(data, received)
    if isinstance(ref, ArmState):
        assert isinstance(native, ArmState), ref
        assert _same(native, ref)
        assert vars(native).keys() == vars(ref).keys()
        for a in (native.q, native.q_commanded):
            assert a.shape == (7,) and a.dtype == np.float64
            assert_unwritable(a)
        assert type(native.session_state) is SessionState and type(native.connection_quality) is ConnectionQuality
        assert all(type(x) is float for x in (native.sample_time, native.stamp, native.received))
    else:
        assert native is None, (native, ref)


def test_the_compiled_decode_leaves_every_other_input_to_python() -> None:
    good = _valid_state()
    assert isinstance(_lbr_wire.decode_state(good, 1.0), ArmState)
    for data, received in (
        (bytearray(good), 1.0),  # not bytes
        (good, 1),  # an int time: ArmState's own check decides
        (good, float("nan")),
        (good[:-1], 1.0),
        (b"\x00\x00\x00\x00" + good[4:], 1.0),  # big-endian encapsulation
    ):
        assert _lbr_wire.decode_state(data, received) is None
    with pytest.raises(TypeError, match="takes 2 arguments"):
        _lbr_wire.decode_state(good)  # type: ignore[call-arg]


def _python_encode(q: object) -> object:
    try:
        return lbr_codec._encode_joint_position_command(q)  # type: ignore[arg-type]
    except MessageError:
        return MessageError


command_inputs = st.one_of(
    joints.map(np.array),
    st.lists(st.floats(-10, 10, width=32), min_size=7, max_size=7).map(lambda q: np.array(q, dtype=np.float32)),
    st.lists(any_float, min_size=0, max_size=9).map(np.array),
    st.lists(st.integers(-5, 5), min_size=7, max_size=7).map(np.array),
    st.lists(st.booleans(), min_size=7, max_size=7).map(np.array),
    joints.map(lambda q: np.array(q, dtype=">f8")),
    joints.map(lambda q: np.array(q + q)[::2]),  # not contiguous
    joints.map(lambda q: np.array(q).reshape(1, 7)),
    joints,  # a list
    joints.map(lambda q: array.array("d", q)),
)


@settings(max_examples=400, deadline=None)
@given(command_inputs)
def test_property_the_compiled_encode_is_byte_identical_or_leaves_it_to_python(q: object) -> None:
    native = _lbr_wire.encode_command(q)
    ref = _python_encode(q)
    if native is not None:
        assert native == ref
    qa = np.asarray(q)
    native_case = qa.dtype == np.float64 and qa.dtype.isnative and qa.shape == (7,) and bool(np.isfinite(qa).all())
    native_case = native_case and not isinstance(q, list) and (not isinstance(q, np.ndarray) or q.flags.c_contiguous)
    assert (native is not None) is native_case, (q, native)
