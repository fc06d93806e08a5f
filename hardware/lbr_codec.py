"""Fixed-layout CDR codec for the two messages of the control path: ``LBRState`` in, ``LBRJointPositionCommand`` out.

Both messages hold only fixed-size fields, so their little-endian CDR encoding has one layout (FACTS §4 /
lbr_fri_idl): the 4-byte encapsulation header ``00 01 00 00`` then, aligned from the payload start,

* ``LBRState`` (316 bytes, lbr_fri_idl's FRI >= 2 definition): ``sample_time`` f8 @0; eight int8 modes @8
  (session_state, connection_quality, safety_state, operation_mode, drive_state, client_command_mode,
  overlay_type, control_mode); ``time_stamp_sec`` u4 @16; ``time_stamp_nano_sec`` u4 @20; five float64[7]
  arrays @24 (measured joint position, measured, commanded and external torque, ipo joint position — the
  commanded position as the robot interpolates it, :attr:`ArmState.q_commanded`); ``tracking_performance`` f8
  @304;
* ``LBRJointPositionCommand`` (60 bytes): ``joint_position`` float64[7] @0.

Decoding that layout with one ``struct`` unpack and validating it in a few checks costs ~5 µs warm (~20 µs
with the caches cold after the loop's sleep) instead of the generic decoder's tens, on the control loop's own
thread at 1 kHz (``ZenohArm`` reads its state ring there). Anything not in that exact layout (another length, big-endian
encapsulation) is left to the generic decoder (:func:`hardware.ros_messages.decode`): the fast path never
guesses. The tests check that the fixed-layout and the generic decoder agree on every message, valid or not, and
the encoder byte for byte.

The common case — a state within its contract, a command of 7 finite float64 — is taken by the compiled
``hardware._lbr_wire`` (``hardware/lbr_wire.c``, built with the package) when it is there: ~5 µs for the decode
and ~1 µs for the encode with the caches cold, against ~20 and ~6 µs in Python. It takes only that case and
returns None for every other input, which then runs the Python code below exactly as without it (so the errors
are named in one place). :func:`native_codec_available` says whether it is used; the tests compare the two on
every message.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from hardware.arm import N_JOINTS, ArmState, ConnectionQuality, SessionState
from hardware.errors import MessageError
from hardware.ros_messages import LBR_STATE_ARRAYS, MAX_SAMPLE_TIME, check_lbr_state_scalars
from hardware.value_checks import safe_repr

try:
    from hardware import _lbr_wire
except ImportError:  # built optionally (setup.py): the Python code below then does it all
    _lbr_wire = None  # type: ignore[assignment]

__all__ = [
    "LBR_STATE_CDR_SIZE",
    "JOINT_POSITION_COMMAND_CDR_SIZE",
    "arm_state_from_cdr",
    "encode_joint_position_command",
    "encode_lbr_state",
    "native_codec_available",
]

_CDR_LE = b"\x00\x01\x00\x00"
LBR_STATE_CDR_SIZE = 316
JOINT_POSITION_COMMAND_CDR_SIZE = 60
_N_ARRAYS = len(LBR_STATE_ARRAYS) * N_JOINTS
# the whole payload after the 4-byte encapsulation header in one unpack: sample_time, the eight modes, the
# stamp (sec, nanosec), the five joint arrays (35 values), tracking_performance
_STATE = struct.Struct(f"<d8bII{_N_ARRAYS}dd")
_ARRAYS = slice(11, 11 + _N_ARRAYS)
_IPO = LBR_STATE_ARRAYS.index("ipo_joint_position") * N_JOINTS  # its first value within the arrays
assert 4 + _STATE.size == LBR_STATE_CDR_SIZE
_LE_F64 = np.dtype("<f8")
_Q_BYTES = slice(4 + 24, 4 + 24 + 8 * N_JOINTS)  # measured_joint_position in the payload
_IPO_BYTES = slice(4 + 24 + 8 * _IPO, 4 + 24 + 8 * (_IPO + N_JOINTS))  # ipo_joint_position
_SESSIONS = {int(s): s for s in SessionState}
_QUALITIES = {int(c): c for c in ConnectionQuality}
_new = object.__new__
_set = object.__setattr__


def _by_value(members: Mapping[int, object]) -> tuple[object | None, ...]:
    """The enum members indexed by wire value, None where a value is not one."""
    return tuple(members.get(v) for v in range(max(members) + 1))


if _lbr_wire is not None:  # once per process: the module refuses a second bind (so does a reload of this one)
    _lbr_wire.bind(ArmState, _by_value(_SESSIONS), _by_value(_QUALITIES), np.frombuffer, _new, MAX_SAMPLE_TIME)
    _native_decode = _lbr_wire.decode_state
    _native_encode = _lbr_wire.encode_command
else:
    _native_decode = _native_encode = None


def native_codec_available() -> bool:
    """True when the compiled common case (``hardware._lbr_wire``) is built and used."""
    return _native_decode is not None


def arm_state_from_cdr(data: bytes, received: float) -> ArmState | None:
    """The :class:`ArmState` of an ``LBRState`` CDR payload in the fixed layout, received at ``received`` [s].

    Args:
        data: the payload bytes as published (encapsulation header included).
        received: local monotonic receive time [s] (``ZenohArm``: a lower bound of the arrival).
    Returns:
        the state; None when ``data`` is not in the fixed little-endian layout (decode it generically).
    Raises:
        MessageError: the payload is in the layout but breaks the LBRState contract (non-finite joints or
            torques, ``sample_time`` outside (0, 1] s, an unknown session state or quality, nanoseconds ≥ 1e9),
            named as :func:`hardware.ros_messages.validate_lbr_state` names it.
    """
    if _native_decode is not None:
        state: ArmState | None = _native_decode(data, received)
        if state is not None:
            return state
    return _arm_state_from_cdr(data, received)


def _arm_state_from_cdr(data: bytes, received: float) -> ArmState | None:
    """:func:`arm_state_from_cdr` in Python: every input, the errors named."""
    if len(data) != LBR_STATE_CDR_SIZE or data[:4] != _CDR_LE:
        return None
    v = _STATE.unpack_from(data, 4)
    st, session, quality, sec, nsec, tracking = v[0], v[1], v[2], v[9], v[10], v[-1]
    arrays = v[_ARRAYS]
    # one Python sum over the 35 values: a NaN or ±inf anywhere makes it non-finite (so does an overflowing sum
    # of huge finite values: the exact per-row check below decides)
    if not math.isfinite(sum(arrays)):
        rows = np.array(arrays).reshape(len(LBR_STATE_ARRAYS), N_JOINTS)
        bad = ~np.isfinite(rows).all(axis=1)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise MessageError(f"LBRState.{LBR_STATE_ARRAYS[row]}: must be finite, got {rows[row].tolist()}")
    check_lbr_state_scalars(st, tracking, session, quality, nsec)
    # measured and ipo (commanded, interpolated) joints: read-only arrays over bytes of their own (sliced from
    # the payload), which nothing can write — not even through setflags(write=True), which numpy refuses on them
    q = np.frombuffer(data[_Q_BYTES], dtype=_LE_F64)
    q_ipo = np.frombuffer(data[_IPO_BYTES], dtype=_LE_F64)
    if type(received) is not float or not math.isfinite(received):  # ArmState's own check says why
        return ArmState(q, q_ipo, _SESSIONS[session], _QUALITIES[quality], st, sec + nsec * 1e-9, received)
    # Every field is checked above as ArmState.__post_init__ checks it (7 finite float64 joints each that
    # nothing can write, like its own copies; enum members, sample_time in (0, 1] s, a finite stamp and receive time),
    # so the state is built without running those checks again: on the control loop's thread, after its
    # sleep, __post_init__ alone costs ~20 µs. The property tests compare every decode, valid or not, with the
    # generic decoder, which builds through __post_init__.
    state = _new(ArmState)
    _set(state, "q", q)
    _set(state, "q_commanded", q_ipo)
    _set(state, "session_state", _SESSIONS[session])
    _set(state, "connection_quality", _QUALITIES[quality])
    _set(state, "sample_time", st)
    _set(state, "stamp", sec + nsec * 1e-9)
    _set(state, "received", received)
    return state


def encode_joint_position_command(q: npt.NDArray[np.float64]) -> bytes:
    """CDR bytes of ``LBRJointPositionCommand`` for joint positions ``q`` [rad], shape (7,), finite.

    Raises:
        MessageError: not numbers, wrong shape or a non-finite entry (nothing is encoded).
    """
    if _native_encode is not None:
        data: bytes | None = _native_encode(q)
        if data is not None:
            return data
    return _encode_joint_position_command(q)


def _encode_joint_position_command(q: npt.NDArray[np.float64]) -> bytes:
    """:func:`encode_joint_position_command` in Python: every input, the errors named."""
    try:
        qa = np.asarray(q)
        if qa.dtype.kind not in "iuf":  # text ("0.1" parses), bools, objects: not joint values
            raise TypeError("not numbers")
        qa = qa.astype("<f8", copy=False)
    except Exception as e:  # TypeError, ValueError, OverflowError
        raise MessageError(f"joint position command must be 7 finite values [rad], got {safe_repr(q)}") from e
    # all(map(math.isfinite, ...)) over 7 floats: the same test as np.isfinite(qa).all() at a third of its cost
    # (per-cycle path of the 1 kHz loop)
    if qa.shape != (N_JOINTS,) or not all(map(math.isfinite, qa.tolist())):
        raise MessageError(f"joint position command must be 7 finite values [rad], got {qa.tolist()}")
    return _CDR_LE + qa.tobytes()


_ZEROS = (0.0,) * N_JOINTS


def encode_lbr_state(
    *,
    sample_time: float,
    modes: tuple[int, int, int, int, int, int, int, int],
    sec: int,
    nanosec: int,
    measured: npt.NDArray[np.float64],
    ipo: npt.NDArray[np.float64],
    tracking: float,
) -> bytes:
    """CDR bytes of an ``LBRState`` (what the mock KUKA publishes every 1 ms), torques zero.

    Byte-identical to the generic encoder (``encode(MsgType.LBR_STATE, new(...))``, tested) at a fraction of
    its cost. It encodes what it is given: the contract is the decoder's to check.

    Args:
        sample_time: the arm's period [s].
        modes: session_state, connection_quality, safety_state, operation_mode, drive_state,
            client_command_mode, overlay_type, control_mode (int8 each).
        sec, nanosec: the arm's time stamp (uint32 each).
        measured, ipo: measured and interpolated commanded joint positions [rad], shape (7,).
        tracking: tracking_performance [-].
    Raises:
        MessageError: a value that does not fit its field (shape, int8/uint32 range).
    """
    try:
        joints = []
        for name, a in (("measured", measured), ("ipo", ipo)):
            v = np.asarray(a, dtype=np.float64)
            if v.shape != (N_JOINTS,):
                raise ValueError(f"{name} must have shape (7,), got {v.shape}")
            joints.append(v.tolist())
        return _CDR_LE + _STATE.pack(
            sample_time,
            *modes,
            sec,
            nanosec,
            *joints[0],
            *_ZEROS,  # measured_torque
            *_ZEROS,  # commanded_torque
            *_ZEROS,  # external_torque
            *joints[1],
            tracking,
        )
    except (struct.error, ValueError, TypeError) as e:
        raise MessageError(f"LBRState: cannot encode these fields: {e}") from e
