"""URDF of the KUKA LBR Med 7 and Med 14 with the electrocautery tool's TCP.

Joint origins, axes, position and velocity limits are those of lbr_fri_ros2_stack's ``lbr_description``
(FACTS §3): every joint revolute with ``rpy 0 0 0``, chain ``link_0 … link_7``, a fixed ``link_ee`` 35 mm
above A7's origin, and here one more fixed frame ``tcp`` at the cautery tip, given by ``T_flange_tcp``.
Effort limits are KUKA's data-sheet torques (Med 7 as iiwa 7 R800, Med 14 as iiwa 14 R820).
Zero-pose heights of ``link_ee``: Med 7 1.266 m, Med 14 1.3055 m (checked by tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hardware.errors import RobotDescriptionError
from hardware.value_checks import safe_repr

__all__ = [
    "ROBOT_MODELS",
    "RobotSpec",
    "robot_spec",
    "urdf",
    "BASE_FRAME",
    "FLANGE_FRAME",
    "TCP_FRAME",
    "JOINT_NAMES",
]

BASE_FRAME = "link_0"
FLANGE_FRAME = "link_ee"
TCP_FRAME = "tcp"
JOINT_NAMES = tuple(f"A{i}" for i in range(1, 8))

_AXES = ((0, 0, 1), (0, 1, 0), (0, 0, 1), (0, -1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1))
_POS_LIMIT_DEG = (170.0, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0)


@dataclass(frozen=True)
class RobotSpec:
    """Kinematic and limit data of one LBR Med variant.

    Attributes:
        name: ``"med7"`` or ``"med14"``.
        joint_xyz: origin of each joint A1..A7 in its parent link [m], then the fixed ``link_ee``; 8 triples.
        q_max: symmetric position limits [rad], shape (7,).
        v_max: velocity limits [rad/s], shape (7,).
        effort_max: torque limits [N m], shape (7,).
        mass: total arm mass [kg].
    """

    name: str
    joint_xyz: tuple[tuple[float, float, float], ...]
    q_max: tuple[float, ...]
    v_max: tuple[float, ...]
    effort_max: tuple[float, ...]
    mass: float

    @property
    def q_limits(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """(lower, upper) joint position limits [rad], each shape (7,)."""
        hi = np.asarray(self.q_max)
        return -hi, hi.copy()


def _deg(values: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(math.radians(v) for v in values)


ROBOT_MODELS: dict[str, RobotSpec] = {
    "med7": RobotSpec(
        name="med7",
        joint_xyz=(
            (0.0, 0.0, 0.1475),
            (0.0, -0.0105, 0.1925),
            (0.0, 0.0105, 0.2075),
            (0.0, 0.0105, 0.1925),
            (0.0, -0.0105, 0.2075),
            (0.0, -0.0707, 0.1925),
            (0.0, 0.0707, 0.091),
            (0.0, 0.0, 0.035),
        ),
        q_max=_deg(_POS_LIMIT_DEG),
        v_max=_deg((98.0, 98.0, 100.0, 130.0, 140.0, 180.0, 180.0)),
        effort_max=(176.0, 176.0, 110.0, 110.0, 110.0, 40.0, 40.0),
        mass=25.5,
    ),
    "med14": RobotSpec(
        name="med14",
        joint_xyz=(
            (0.0, 0.0, 0.147),
            (0.0, -0.01, 0.2125),
            (0.0, 0.01, 0.228),
            (0.0, 0.0105, 0.192),
            (0.0, -0.0105, 0.2075),
            (0.0, -0.0707, 0.1925),
            (0.0, 0.0707, 0.091),
            (0.0, 0.0, 0.035),
        ),
        q_max=_deg(_POS_LIMIT_DEG),
        v_max=_deg((85.0, 85.0, 100.0, 75.0, 130.0, 135.0, 135.0)),
        effort_max=(320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0),
        mass=32.3,
    ),
}


def robot_spec(model: str) -> RobotSpec:
    """The :class:`RobotSpec` of ``model``; ``RobotDescriptionError`` listing the valid names otherwise."""
    try:
        return ROBOT_MODELS[model]
    except KeyError:
        raise RobotDescriptionError(
            f"robot model {model!r} is unknown; valid models: {sorted(ROBOT_MODELS)}"
        ) from None


def _rpy_from_matrix(R: npt.NDArray[np.float64]) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw [rad] of a rotation matrix, shape (3, 3) (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    if abs(math.cos(pitch)) < 1e-9:
        roll = 0.0
        yaw = math.atan2(-R[0, 1], R[1, 1])
    else:
        roll = math.atan2(R[2, 1], R[2, 2])
        yaw = math.atan2(R[1, 0], R[0, 0])
    return roll, pitch, yaw


def urdf(model: str, T_flange_tcp: npt.NDArray[np.float64] | None = None) -> str:
    """URDF text of the arm ``model`` (``"med7"``/``"med14"``) with a fixed ``tcp`` frame.

    Args:
        model: robot model name.
        T_flange_tcp: pose of the cautery tip in ``link_ee`` as a homogeneous matrix [m], shape (4, 4);
            identity when None.
    """
    spec = robot_spec(model)
    try:
        T = np.eye(4) if T_flange_tcp is None else np.asarray(T_flange_tcp, dtype=np.float64)
    except Exception as e:  # TypeError, ValueError, OverflowError
        raise RobotDescriptionError(
            f"T_flange_tcp must be a numeric 4x4 matrix [m], got {safe_repr(T_flange_tcp)}"
        ) from e
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise RobotDescriptionError(f"T_flange_tcp must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
        raise RobotDescriptionError("T_flange_tcp: rotation block is not a proper rotation matrix (|R Rᵀ − I| ≤ 1e-6)")
    if not np.allclose(T[3], (0.0, 0.0, 0.0, 1.0), rtol=0.0, atol=1e-12):
        raise RobotDescriptionError(f"T_flange_tcp: last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    link_mass = spec.mass / 8.0
    lines = ['<?xml version="1.0"?>', f'<robot name="lbr_{spec.name}">']

    def link(name: str, mass: float) -> None:
        lines.append(
            f'  <link name="{name}"><inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="{mass:.4f}"/>'
            f'<inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/></inertial></link>'
        )

    link(BASE_FRAME, link_mass)
    for i in range(7):
        parent, child = f"link_{i}", f"link_{i + 1}"
        link(child, link_mass)
        x, y, z = spec.joint_xyz[i]
        ax = " ".join(str(a) for a in _AXES[i])
        lines.append(
            f'  <joint name="{JOINT_NAMES[i]}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{x} {y} {z}" rpy="0 0 0"/><axis xyz="{ax}"/>'
            f'<limit lower="{-spec.q_max[i]:.10f}" upper="{spec.q_max[i]:.10f}" '
            f'effort="{spec.effort_max[i]}" velocity="{spec.v_max[i]:.10f}"/></joint>'
        )
    lines.append(f'  <link name="{FLANGE_FRAME}"/>')
    x, y, z = spec.joint_xyz[7]
    lines.append(
        f'  <joint name="joint_ee" type="fixed"><parent link="link_7"/><child link="{FLANGE_FRAME}"/>'
        f'<origin xyz="{x} {y} {z}" rpy="0 0 0"/></joint>'
    )
    lines.append(f'  <link name="{TCP_FRAME}"/>')
    r, p, yw = _rpy_from_matrix(R)
    tx, ty, tz = T[:3, 3]
    lines.append(
        f'  <joint name="joint_tcp" type="fixed"><parent link="{FLANGE_FRAME}"/><child link="{TCP_FRAME}"/>'
        f'<origin xyz="{tx:.10f} {ty:.10f} {tz:.10f}" rpy="{r:.12f} {p:.12f} {yw:.12f}"/></joint>'
    )
    lines.append("</robot>")
    return "\n".join(lines) + "\n"
