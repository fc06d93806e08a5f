"""``LBRState`` payloads built by the generic (rosbags) encoder, given in the fixed-layout encoder's terms
(``hardware.lbr_codec.encode_lbr_state``); shared by the codec's tests and the ZenohArm ring's tests."""

from __future__ import annotations

from collections.abc import Sequence

import numpy.typing as npt

from hardware.ros_messages import MsgType, encode, new

#: LBRState's eight int8 fields, in wire order: what ``encode_lbr_state``'s ``modes`` holds.
MODE_FIELDS = (
    "session_state",
    "connection_quality",
    "safety_state",
    "operation_mode",
    "drive_state",
    "client_command_mode",
    "overlay_type",
    "control_mode",
)


def lbr_state_bytes(
    *,
    sample_time: float,
    modes: Sequence[int],
    sec: int,
    nanosec: int,
    measured: npt.ArrayLike,
    ipo: npt.ArrayLike,
    tracking: float,
    **torques: npt.ArrayLike,
) -> bytes:
    """CDR bytes of an ``LBRState`` by ``encode(MsgType.LBR_STATE, new(...))``.

    Args:
        sample_time: the arm's period [s].
        modes: the eight int8 fields of :data:`MODE_FIELDS`, in that order.
        sec, nanosec: the arm's time stamp (``time_stamp_sec``, ``time_stamp_nano_sec``).
        measured, ipo: measured and interpolated commanded joint positions [rad], shape (7,).
        tracking: tracking_performance [-].
        torques: ``measured_torque``, ``commanded_torque``, ``external_torque`` [Nm], shape (7,); zero if not
            given.
    """
    return encode(
        MsgType.LBR_STATE,
        new(
            MsgType.LBR_STATE,
            sample_time=sample_time,
            **dict(zip(MODE_FIELDS, modes, strict=True)),
            time_stamp_sec=sec,
            time_stamp_nano_sec=nanosec,
            measured_joint_position=measured,
            ipo_joint_position=ipo,
            tracking_performance=tracking,
            **torques,
        ),
    )
