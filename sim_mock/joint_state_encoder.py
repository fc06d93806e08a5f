"""The mock KUKA's ``sensor_msgs/JointState`` (published every 1 ms) encoded from a fixed template.

With the joint names and the frame fixed, the CDR encoding of a 7-joint ``JointState`` has one layout: only
the stamp and the three arrays change. :class:`JointStateEncoder` encodes one template with the generic
encoder (rosbags), finds where the arrays lie in it, and for each message writes the stamp and the 21 values
into a copy of it — byte-identical to the generic encoder (tested), at a tenth of its cost in the mock's
1 kHz loop (the generic ``new`` + ``encode`` of this message took about a third of the mock's CPU).
"""

from __future__ import annotations

import struct

import numpy as np
import numpy.typing as npt

from hardware.arm import N_JOINTS
from hardware.ros_messages import MsgType, encode, joint_state, time_parts
from sim_mock.errors import SimError

__all__ = ["JointStateEncoder"]

_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time at the payload's start (after the 4-byte header)
_ARRAY = struct.Struct(f"<{N_JOINTS}d")
_SENTINELS = (
    np.array([1.0 + 0.125 * i for i in range(N_JOINTS)]) * 1e-300,
    np.array([2.0 + 0.125 * i for i in range(N_JOINTS)]) * 1e-300,
    np.array([3.0 + 0.125 * i for i in range(N_JOINTS)]) * 1e-300,
)


class JointStateEncoder:
    """Encodes ``JointState`` messages of ``names`` (7 joints) in ``frame_id``.

    Raises:
        SimError: not 7 names, or the template's arrays cannot be located (a layout this encoder does not
            know: use the generic encoder).
    """

    def __init__(self, names: tuple[str, ...], frame_id: str = "") -> None:
        if len(names) != N_JOINTS:
            raise SimError(f"JointStateEncoder: needs {N_JOINTS} joint names, got {len(names)}: {names!r}")
        msg = joint_state(0.0, names, *_SENTINELS)
        msg.header.frame_id = frame_id
        template = encode(MsgType.JOINT_STATE, msg)
        offsets = []
        for values in _SENTINELS:
            packed = _ARRAY.pack(*values.tolist())
            at = template.find(packed)
            if at < 0 or template.find(packed, at + 1) >= 0:
                raise SimError("JointStateEncoder: the template's arrays are not where a fixed layout has them")
            offsets.append(at)
        self._template = template
        self._position_at, self._velocity_at, self._effort_at = offsets
        self.names = tuple(names)
        self.frame_id = frame_id

    def encode(
        self,
        t: float,
        position: npt.ArrayLike,
        velocity: npt.ArrayLike,
        effort: npt.ArrayLike,
    ) -> bytes:
        """CDR bytes of the ``JointState`` at ``t`` [s since the epoch]: positions [rad], velocities [rad/s],
        efforts [N m], shape (7,) each.

        Raises:
            MessageError: ``t`` outside [0, 2^31) s (as the generic encoder's stamp).
            SimError: an array that is not 7 numbers.
        """
        sec, nsec = time_parts(t)
        out = bytearray(self._template)
        _STAMP.pack_into(out, 4, sec, nsec)
        for at, values, name in (
            (self._position_at, position, "position"),
            (self._velocity_at, velocity, "velocity"),
            (self._effort_at, effort, "effort"),
        ):
            a = np.asarray(values, dtype=np.float64)
            if a.shape != (N_JOINTS,):
                raise SimError(f"JointStateEncoder: {name} must have shape (7,), got {a.shape}")
            _ARRAY.pack_into(out, at, *a.tolist())
        return bytes(out)
