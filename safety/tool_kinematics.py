"""The supervisor's own kinematics: tool tip position and manipulability from a URDF string.

Independent of the executor's kinematics on purpose: the supervisor builds its own Pinocchio model from the
URDF text it is given and computes the tip of every setpoint itself.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from safety.errors import KinematicsError

__all__ = ["ToolKinematics"]

FloatArray = npt.NDArray[np.float64]


class ToolKinematics:
    """Tip position and manipulability of one frame of a URDF arm.

    Args:
        urdf: URDF text (every joint 1-DoF).
        tcp_frame: name of the tool tip frame in the URDF (default ``"tcp"``).

    Not thread-safe (Pinocchio's ``Data`` is scratch memory): one instance per thread.
    """

    def __init__(self, urdf: str, tcp_frame: str = "tcp") -> None:
        try:
            self._model = pin.buildModelFromXML(urdf)
        except Exception as e:  # pinocchio raises plain RuntimeError/ValueError
            raise KinematicsError(f"pinocchio could not build a model from the URDF: {e}") from e
        if self._model.nq != self._model.nv:
            raise KinematicsError(f"every joint must be 1-DoF (nq == nv), got nq={self._model.nq}, nv={self._model.nv}")
        if not self._model.existFrame(tcp_frame):
            names = [f.name for f in self._model.frames]
            raise KinematicsError(f"frame {tcp_frame!r} is not in the URDF; valid frames: {names}")
        self._data = self._model.createData()
        self._fid = self._model.getFrameId(tcp_frame)
        self.tcp_frame = tcp_frame

    @property
    def nq(self) -> int:
        """Number of joints."""
        return int(self._model.nq)

    def tip_and_manipulability(self, q: FloatArray) -> tuple[FloatArray, float]:
        """Tip position in the base frame [m], shape (3,), and sqrt(det(J Jᵀ)) [-] of the 6×n tip Jacobian.

        One forward kinematics pass and one Jacobian (LOCAL_WORLD_ALIGNED). ``q`` [rad], shape (n,), must be
        finite (the caller checks): a NaN gives NaN results, never an exception.
        """
        J = pin.computeFrameJacobian(self._model, self._data, q, self._fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        p = np.array(self._data.oMf[self._fid].translation, dtype=np.float64)
        det = float(np.linalg.det(J @ J.T))
        w = math.sqrt(det) if det > 0.0 else (0.0 if det <= 0.0 else math.nan)
        return p, w

    def tip(self, q: FloatArray) -> FloatArray:
        """Tip position in the base frame [m], shape (3,), at joint positions ``q`` [rad], shape (n,)."""
        pin.framesForwardKinematics(self._model, self._data, q)
        return np.array(self._data.oMf[self._fid].translation, dtype=np.float64)
