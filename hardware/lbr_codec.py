"""Fixed-layout CDR codec for the two messages of the control path: ``LBRState`` in, ``LBRJointPositionCommand`` out.

Both messages hold only fixed-size fields, so their little-endian CDR encoding has one layout (FACTS §4 /
lbr_fri_idl): the 4-byte encapsulation header ``00 01 00 00`` then, aligned from the payload start,

* ``LBRState`` (372 bytes): ``sample_time`` f8 @0; eight int8 modes @8 (session_state, connection_quality,
  safety_state, operation_mode, drive_state, client_command_mode, overlay_type, control_mode);
  ``time_stamp_sec`` u4 @16; ``time_stamp_nano_sec`` u4 @20; six float64[7] arrays @24 (measured and commanded
  joint position, measured, commanded and external torque, ipo joint position); ``tracking_performance`` f8 @360;
* ``LBRJointPositionCommand`` (60 bytes): ``joint_position`` float64[7] @0.

Decoding that layout with one ``struct`` unpack and one ``numpy.frombuffer`` and validating it in a few checks
costs ~10 µs instead of the generic decoder's tens, on the control loop's own thread at 1 kHz (``ZenohArm``
reads its state ring there). Anything not in that exact layout (another length, big-endian
encapsulation) is left to the generic decoder (:func:`hardware.ros_messages.decode`): the fast path never
guesses. The tests check both paths agree on every message, valid or not, and the encoder byte for byte.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import numpy.typing as npt

from hardware.arm import N_JOINTS, ArmState, ConnectionQuality, SessionState
from hardware.errors import MessageError
from hardware.ros_messages import LBR_STATE_ARRAYS, check_lbr_state_scalars

__all__ = [
    "LBR_STATE_CDR_SIZE",
    "JOINT_POSITION_COMMAND_CDR_SIZE",
    "arm_state_from_cdr",
    "encode_joint_position_command",
]

_CDR_LE = b"\x00\x01\x00\x00"
LBR_STATE_CDR_SIZE = 372
JOINT_POSITION_COMMAND_CDR_SIZE = 60
# the fixed part before the arrays (sample_time, the eight modes, the stamp) and the arrays, from the payload
# start (after the 4-byte encapsulation header): one struct unpack and one frombuffer per state
_HEAD = struct.Struct("<d8bII")
_ARRAYS_AT = 4 + _HEAD.size
_TRACKING = struct.Struct("<d")
_TRACKING_AT = _ARRAYS_AT + len(LBR_STATE_ARRAYS) * N_JOINTS * 8
assert _TRACKING_AT + _TRACKING.size == LBR_STATE_CDR_SIZE


def arm_state_from_cdr(data: bytes, received: float) -> ArmState | None:
    """The :class:`ArmState` of an ``LBRState`` CDR payload in the fixed layout, received at ``received`` [s].

    Args:
        data: the payload bytes as published (encapsulation header included).
        received: local monotonic receive time [s].
    Returns:
        the state; None when ``data`` is not in the fixed little-endian layout (decode it generically).
    Raises:
        MessageError: the payload is in the layout but breaks the LBRState contract (non-finite joints or
            torques, ``sample_time`` outside (0, 1] s, an unknown session state or quality, nanoseconds ≥ 1e9),
            named as :func:`hardware.ros_messages.validate_lbr_state` names it.
    """
    if len(data) != LBR_STATE_CDR_SIZE or data[:4] != _CDR_LE:
        return None
    st, session, quality, _, _, _, _, _, _, sec, nsec = _HEAD.unpack_from(data, 4)
    arrays = np.frombuffer(data, dtype="<f8", count=len(LBR_STATE_ARRAYS) * N_JOINTS, offset=_ARRAYS_AT)
    # one Python sum over the 42 values: a NaN or ±inf anywhere makes it non-finite (so does an overflowing sum
    # of huge finite values: the exact per-row check below decides) — a third of np.isfinite's cost
    if not math.isfinite(sum(arrays.tolist())):
        rows = arrays.reshape(len(LBR_STATE_ARRAYS), N_JOINTS)
        bad = ~np.isfinite(rows).all(axis=1)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise MessageError(f"LBRState.{LBR_STATE_ARRAYS[row]}: must be finite, got {rows[row].tolist()}")
    (tracking,) = _TRACKING.unpack_from(data, _TRACKING_AT)
    check_lbr_state_scalars(st, tracking, session, quality, nsec)
    return ArmState(
        q=arrays[:N_JOINTS],  # views into the payload: ArmState keeps read-only copies
        q_commanded=arrays[N_JOINTS : 2 * N_JOINTS],
        session_state=SessionState(session),
        connection_quality=ConnectionQuality(quality),
        sample_time=st,
        stamp=sec + nsec * 1e-9,
        received=received,
    )


def encode_joint_position_command(q: npt.NDArray[np.float64]) -> bytes:
    """CDR bytes of ``LBRJointPositionCommand`` for joint positions ``q`` [rad], shape (7,), finite.

    Raises:
        MessageError: wrong shape or a non-finite entry (nothing is encoded).
    """
    qa = np.asarray(q, dtype="<f8")
    # all(map(math.isfinite, ...)) over 7 floats: the same test as np.isfinite(qa).all() at a third of its cost
    # (per-cycle path of the 1 kHz loop)
    if qa.shape != (N_JOINTS,) or not all(map(math.isfinite, qa.tolist())):
        raise MessageError(f"joint position command must be 7 finite values [rad], got {qa.tolist()}")
    return _CDR_LE + qa.tobytes()
