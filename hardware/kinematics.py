"""Pinocchio kinematics of the arm with its tool: forward kinematics and Jacobians of the TCP."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from hardware.errors import RobotDescriptionError
from hardware.robot_description import FLANGE_FRAME, TCP_FRAME, RobotSpec, robot_spec, urdf

__all__ = ["RobotKinematics"]


class RobotKinematics:
    """Pinocchio model of an LBR Med with the cautery tool.

    Args:
        model: ``"med7"`` or ``"med14"``.
        T_flange_tcp: tool tip in ``link_ee`` [m], shape (4, 4); identity when None.

    Not thread-safe: each thread needs its own instance (Pinocchio's ``Data`` is mutable scratch).
    """

    def __init__(self, model: str, T_flange_tcp: npt.NDArray[np.float64] | None = None) -> None:
        self.spec: RobotSpec = robot_spec(model)
        self.urdf: str = urdf(model, T_flange_tcp)
        try:
            self.model = pin.buildModelFromXML(self.urdf)
        except Exception as e:  # pinocchio raises plain RuntimeError/ValueError
            raise RobotDescriptionError(f"pinocchio could not build the {model} model: {e}") from e
        self.data = self.model.createData()
        self.tcp_id = self.model.getFrameId(TCP_FRAME)
        self.flange_id = self.model.getFrameId(FLANGE_FRAME)
        self.q_lower = np.asarray(self.model.lowerPositionLimit, dtype=np.float64).copy()
        self.q_upper = np.asarray(self.model.upperPositionLimit, dtype=np.float64).copy()
        self.v_max = np.asarray(self.model.velocityLimit, dtype=np.float64).copy()

    @property
    def nq(self) -> int:
        return int(self.model.nq)

    def _check_q(self, q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        qa = np.asarray(q, dtype=np.float64)
        if qa.shape != (self.nq,) or not np.all(np.isfinite(qa)):
            raise RobotDescriptionError(f"q must be finite with shape ({self.nq},), got {qa.shape}: {qa}")
        return qa

    def frame_pose(self, q: npt.NDArray[np.float64], frame: str = TCP_FRAME) -> npt.NDArray[np.float64]:
        """Pose of ``frame`` in the base ``link_0`` [m], shape (4, 4), at joint positions ``q`` [rad] (7,)."""
        qa = self._check_q(q)
        fid = self.model.getFrameId(frame)
        if fid >= self.model.nframes:
            names = [f.name for f in self.model.frames]
            raise RobotDescriptionError(f"frame {frame!r} unknown; valid frames: {names}")
        pin.framesForwardKinematics(self.model, self.data, qa)
        return np.asarray(self.data.oMf[fid].homogeneous, dtype=np.float64).copy()

    def tcp_pose(self, q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Pose of the cautery tip in the base frame [m], shape (4, 4)."""
        qa = self._check_q(q)
        pin.framesForwardKinematics(self.model, self.data, qa)
        return np.asarray(self.data.oMf[self.tcp_id].homogeneous, dtype=np.float64).copy()

    def tcp_position(self, q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Position of the cautery tip in the base frame [m], shape (3,)."""
        return self.tcp_pose(q)[:3, 3]

    def tcp_jacobian(self, q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Jacobian of the tip, LOCAL_WORLD_ALIGNED: rows (v [m/s], ω [rad/s]) per joint rate, shape (6, 7).

        Also leaves ``self.data.oMf`` updated at ``q``.
        """
        qa = self._check_q(q)
        pin.computeJointJacobians(self.model, self.data, qa)
        pin.updateFramePlacements(self.model, self.data)
        J = pin.getFrameJacobian(self.model, self.data, self.tcp_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return np.asarray(J, dtype=np.float64).copy()

    def manipulability(self, q: npt.NDArray[np.float64]) -> float:
        """Yoshikawa manipulability sqrt(det(J Jᵀ)) of the tip's full 6-D Jacobian [-]."""
        J = self.tcp_jacobian(q)
        return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))
