"""Fixed-layout CDR codec for the two messages of the control path: ``LBRState`` in, ``LBRJointPositionCommand`` out.

Both messages hold only fixed-size fields, so their little-endian CDR encoding has one layout (FACTS §4 /
lbr_fri_idl): the 4-byte encapsulation header ``00 01 00 00`` then, aligned from the payload start,

* ``LBRState`` (372 bytes): ``sample_time`` f8 @0; eight int8 modes @8 (session_state, connection_quality,
  safety_state, operation_mode, drive_state, client_command_mode, overlay_type, control_mode);
  ``time_stamp_sec`` u4 @16; ``time_stamp_nano_sec`` u4 @20; six float64[7] arrays @24 (measured and commanded
  joint position, measured, commanded and external torque, ipo joint position); ``tracking_performance`` f8 @360;
* ``LBRJointPositionCommand`` (60 bytes): ``joint_position`` float64[7] @0.

Decoding that layout with one ``numpy.frombuffer`` and validating it in a few vectorised checks costs a few
microseconds instead of the generic decoder's tens, on the zenoh callback thread at 1 kHz that shares the
interpreter with the control loop. Anything not in that exact layout (another length, big-endian
encapsulation) is left to the generic decoder (:func:`hardware.ros_messages.decode`): the fast path never
guesses. The tests check both paths agree on every message, valid or not, and the encoder byte for byte.
"""

from __future__ import annotations

import math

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
_STATE = np.dtype(
    [
        ("sample_time", "<f8"),
        ("modes", "i1", (8,)),
        ("sec", "<u4"),
        ("nsec", "<u4"),
        ("arrays", "<f8", (len(LBR_STATE_ARRAYS), N_JOINTS)),
        ("tracking", "<f8"),
    ]
)
assert _STATE.itemsize == LBR_STATE_CDR_SIZE - len(_CDR_LE)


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
    rec = np.frombuffer(data, dtype=_STATE, count=1, offset=4)[0]
    arrays = rec["arrays"]
    if not np.isfinite(arrays).all():
        row = int(np.flatnonzero(~np.isfinite(arrays).all(axis=1))[0])
        raise MessageError(f"LBRState.{LBR_STATE_ARRAYS[row]}: must be finite, got {arrays[row].tolist()}")
    modes = rec["modes"]
    session, quality, nsec = int(modes[0]), int(modes[1]), int(rec["nsec"])
    st = float(rec["sample_time"])
    check_lbr_state_scalars(st, float(rec["tracking"]), session, quality, nsec)
    return ArmState(
        q=arrays[0].copy(),
        q_commanded=arrays[1].copy(),
        session_state=SessionState(session),
        connection_quality=ConnectionQuality(quality),
        sample_time=st,
        stamp=float(rec["sec"]) + nsec * 1e-9,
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
