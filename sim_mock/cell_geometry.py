"""Nominal geometry of the mock cell: table, tissue, attachment rectangle, retraction, frames, D405.

Every length is in metres, in the TASK frame (the frame the models were trained in, FACTS §2) unless the name
says otherwise. The task frame: the policy starts at ``TASK_START`` = (0, −0.3, 0.05) and acts inside the box
``ACTION_BOX_MIN`` … ``ACTION_BOX_MAX``; the robot stands on the +y side, so the tissue edge at larger y (the
"near" edge) is nearer the robot.

Layout (top view, task frame)::

            y = −0.35  ┌─────────── near edge (robot side) ───────────┐
                       │   attachment rectangle x∈[−.025,.025],       │
                       │   y∈[−.4125,−.3875]  (front half)            │
            y = −0.45  │               tissue centre                  │  20 cm × 20 cm, 5 mm thick,
                       │                                              │  top surface z = 0.030 when flat
            y = −0.55  └──── far edge: grasped, lifted, pulled −y ────┘
                     x = −0.1                                     x = +0.1

The table is the plane z = ``TABLE_Z`` (0.6 m × 0.6 m, centred under the tissue). The tissue's mid-surface
rests at ``TABLE_Z + TISSUE_THICKNESS / 2``; its top surface at ``TABLE_Z + TISSUE_THICKNESS`` = 0.030.

The frames here are NOMINAL. The sim cell perturbs them per seed for calibration tests, so every function of
``sim_mock`` takes the transforms as arguments; these constants are only defaults.

``NOMINAL_T_TASK_CAMERA`` places the virtual D405 (depth optical frame: z forward, x right, y down) on the
robot side of the tissue, above it, looking down at the tissue centre at 55° below the horizontal from
0.34 m, yawed 15° to +x: it sees the near half (the attachment rectangle) and the top of the lifted flap
behind it, so the flap never hides the attachment. The arm is not rendered (assumed out of view at capture).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from hardware.camera import CameraIntrinsics
from sim_mock.errors import SimError

__all__ = [
    "TASK_START",
    "ACTION_BOX_MIN",
    "ACTION_BOX_MAX",
    "TABLE_Z",
    "TABLE_SIZE",
    "TABLE_CENTRE",
    "TISSUE_SIZE",
    "TISSUE_THICKNESS",
    "TISSUE_NEAR_EDGE_Y",
    "TISSUE_CENTRE_X",
    "TISSUE_TOP_Z",
    "ATTACHMENT_X_RANGE",
    "ATTACHMENT_Y_RANGE",
    "LIFT_HEIGHT",
    "RETRACTION_PULL",
    "NOMINAL_T_BASE_TASK",
    "NOMINAL_T_TASK_CAMERA",
    "NOMINAL_INTRINSICS",
    "D405_DEPTH_SCALE",
    "D405_MIN_RANGE",
    "D405_MAX_RANGE",
    "D405_BASELINE",
    "D405_FPS",
    "tissue_centre",
    "look_at",
    "rigid_transform",
]


def _frozen(a: npt.ArrayLike) -> npt.NDArray[np.float64]:
    arr = np.array(a, dtype=np.float64)
    arr.setflags(write=False)
    return arr


# --- the models' task frame (FACTS §2) -----------------------------------------------------------------
TASK_START = _frozen([0.0, -0.3, 0.05])
"""Policy start point [m], shape (3,)."""
ACTION_BOX_MIN = _frozen([-0.1, -0.45, 0.03])
"""Lower corner of the action box [m], shape (3,)."""
ACTION_BOX_MAX = _frozen([0.1, -0.35, 0.1])
"""Upper corner of the action box [m], shape (3,)."""

# --- table ---------------------------------------------------------------------------------------------
TABLE_Z = 0.025
"""Height of the table plane [m]."""
TABLE_SIZE = (0.6, 0.6)
"""Table extent along x and y [m]."""
TABLE_CENTRE = (0.0, -0.45)
"""Table centre (x, y) [m]: under the nominal tissue centre."""

# --- tissue --------------------------------------------------------------------------------------------
TISSUE_SIZE = (0.20, 0.20)
"""Nominal tissue extent along x and y [m] (configurable per scene)."""
TISSUE_THICKNESS = 0.005
"""Tissue thickness [m]."""
TISSUE_NEAR_EDGE_Y = -0.35
"""y of the tissue's near (robot-side) edge [m]; it stays there whatever the tissue size."""
TISSUE_CENTRE_X = 0.0
"""x of the tissue centre [m]."""
TISSUE_TOP_Z = TABLE_Z + TISSUE_THICKNESS
"""Height of the flat tissue's top surface [m] (0.030)."""

# --- attachment (paper: 2.5 cm × 5 cm rectangle in the front half of the 20 cm × 20 cm tissue) -----------
ATTACHMENT_X_RANGE = (-0.025, 0.025)
"""Range of the attachment point's x [m] (5 cm)."""
ATTACHMENT_Y_RANGE = (-0.4125, -0.3875)
"""Range of the attachment point's y [m] (2.5 cm, front half, nearer the robot)."""

# --- retraction: the far-edge row is grasped and moved by this fixed motion ---------------------------
LIFT_HEIGHT = 0.06
"""Default lift of the grasped far edge [m] (+z)."""
RETRACTION_PULL = 0.02
"""Pull of the grasped far edge away from the robot [m] (towards −y)."""


def rigid_transform(rotation: npt.ArrayLike, translation: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Homogeneous transform from a rotation matrix, shape (3, 3), and a translation [m], shape (3,).

    Returns shape (4, 4). Raises :class:`SimError` when the rotation is not orthonormal with det +1.
    """
    r = np.asarray(rotation, dtype=np.float64)
    t = np.asarray(translation, dtype=np.float64)
    if r.shape != (3, 3) or t.shape != (3,):
        raise SimError(
            f"rigid_transform: need rotation (3, 3) and translation (3,), got {r.shape}, {t.shape}"
        )
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-9) or not math.isclose(
        np.linalg.det(r), 1.0, abs_tol=1e-9
    ):
        raise SimError(f"rigid_transform: rotation must be orthonormal with det +1, got\n{r}")
    out = np.eye(4)
    out[:3, :3] = r
    out[:3, 3] = t
    return out


def look_at(
    eye: npt.ArrayLike, target: npt.ArrayLike, up: npt.ArrayLike = (0.0, 0.0, 1.0)
) -> npt.NDArray[np.float64]:
    """``T_world_camera`` of an optical frame (z forward, x right, y down) at ``eye`` looking at ``target``.

    Args:
        eye: camera origin in the world frame [m], shape (3,).
        target: point the optical axis passes through [m], shape (3,).
        up: world direction that appears "up" in the image, shape (3,); must not be parallel to the view.
    Returns:
        shape (4, 4), mapping camera coordinates to world coordinates.
    """
    e = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - e
    n = np.linalg.norm(z)
    if not n > 1e-9:
        raise SimError(f"look_at: eye {e} and target {np.asarray(target)} coincide")
    z /= n
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    nx = np.linalg.norm(x)
    if not nx > 1e-9:
        raise SimError(f"look_at: up {np.asarray(up)} is parallel to the viewing direction {z}")
    x /= nx
    y = np.cross(z, x)
    return rigid_transform(np.column_stack([x, y, z]), e)


def tissue_centre(size: tuple[float, float]) -> tuple[float, float]:
    """Centre (x, y) [m] of a tissue of extent ``size`` [m] whose near edge is at ``TISSUE_NEAR_EDGE_Y``."""
    return (TISSUE_CENTRE_X, TISSUE_NEAR_EDGE_Y - size[1] / 2.0)


def _nominal_camera() -> npt.NDArray[np.float64]:
    cx, cy = tissue_centre(TISSUE_SIZE)
    target = np.array([cx, cy + 0.02, TISSUE_TOP_Z + 0.01])
    distance, elevation, azimuth = 0.34, math.radians(55.0), math.radians(15.0)
    # horizontal direction from the target towards the camera: +y (robot side), yawed towards +x
    horiz = np.array([math.sin(azimuth), math.cos(azimuth), 0.0])
    eye = target + distance * (math.cos(elevation) * horiz + np.array([0.0, 0.0, math.sin(elevation)]))
    t = look_at(eye, target)
    t.setflags(write=False)
    return t


# --- frames ---------------------------------------------------------------------------------------------
NOMINAL_T_BASE_TASK = _frozen(
    [[0.0, -1.0, 0.0, 0.2], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)
"""Nominal ``T_base_task``: Rz(+90°), translation (0.2, 0, 0) m;
the task start maps to base (0.5, 0, 0.05)."""

NOMINAL_T_TASK_CAMERA = _nominal_camera()
"""Nominal ``T_task_camera`` of the D405 depth optical frame, shape (4, 4) (see the module docstring)."""

# --- Intel RealSense D405 (FACTS §4) -------------------------------------------------------------------
NOMINAL_INTRINSICS = CameraIntrinsics(width=848, height=480, fx=426.6, fy=426.6, ppx=434.6, ppy=242.0)
"""Nominal D405 depth intrinsics at 848×480 [px], no distortion."""
D405_DEPTH_SCALE = 1e-4
"""Metres per depth unit [m]."""
D405_MIN_RANGE = 0.07
"""Minimum depth [m] at 848×480; nearer pixels read 0."""
D405_MAX_RANGE = 0.5
"""Maximum depth [m] of the virtual D405; farther pixels read 0."""
D405_BASELINE = 0.018
"""Stereo baseline [m] (used by librealsense's disparity transform)."""
D405_FPS = 30
"""Nominal frame rate [Hz]."""
