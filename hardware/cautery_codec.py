"""CDR codec of the cautery line's status: ``cautery_msgs/msg/CauteryStatus`` ⇄ :class:`CauteryState`.

The unit (real adapter or mock) publishes ``CauteryStatus``; :func:`cautery_state_from_status` is the one
decoder of it (used on the zenoh callback thread by :class:`~hardware.zenoh_cautery.ZenohCautery`): any
payload that is not a valid CDR ``CauteryStatus`` with a known mode, or that contradicts itself (energy on
with mode ``off``), raises :class:`~hardware.errors.MessageError` naming the field; nothing else is raised.
"""

from __future__ import annotations

from hardware.cautery import CauteryMode, CauteryState
from hardware.errors import HardwareError, MessageError
from hardware.ros_messages import MsgType, decode, encode, header, new
from hardware.value_checks import safe_repr

__all__ = ["cautery_state_from_status", "encode_cautery_status"]


def cautery_state_from_status(data: bytes, received: float) -> CauteryState:
    """The :class:`CauteryState` of a ``CauteryStatus`` CDR payload, stamped with ``received`` [s].

    Args:
        data: the payload as published (encapsulation header included).
        received: local monotonic receive time [s], finite (the message's own header stamp is the sender's
            clock and is not used).

    Raises:
        MessageError: not a ``CauteryStatus``; ``enabled`` not a bool; ``mode`` not one of
            ``"off" | "cut" | "coag"``; energy on with mode ``off``; a non-finite ``received``.
    """
    msg = decode(MsgType.CAUTERY_STATUS, data)
    if not isinstance(msg.enabled, bool):
        raise MessageError(f"CauteryStatus.enabled: must be a bool, got {safe_repr(msg.enabled)}")
    try:
        mode = CauteryMode(str(msg.mode))
    except ValueError:
        raise MessageError(
            f"CauteryStatus.mode: {safe_repr(msg.mode)} is not valid; valid: {[m.value for m in CauteryMode]}"
        ) from None
    try:
        return CauteryState(enabled=msg.enabled, mode=mode, stamp=received, fault=str(msg.fault))
    except HardwareError as e:
        raise MessageError(f"CauteryStatus: {e}") from e


def encode_cautery_status(state: CauteryState, wall_time: float) -> bytes:
    """CDR bytes of the ``CauteryStatus`` reporting ``state``, header stamped ``wall_time`` [s since the epoch].

    Raises:
        MessageError: ``state`` is not a :class:`CauteryState` or ``wall_time`` is not a valid stamp.
    """
    if not isinstance(state, CauteryState):
        raise MessageError(f"encode_cautery_status needs a CauteryState, got {type(state).__name__}")
    msg = new(
        MsgType.CAUTERY_STATUS,
        header=header(wall_time),
        enabled=state.enabled,
        mode=state.mode.value,
        fault=state.fault,
    )
    return encode(MsgType.CAUTERY_STATUS, msg)
