"""The calibration fiducial and the operator stand-ins of the mock cell.

Fiducial: a matt sphere of radius :data:`FIDUCIAL_RADIUS` = 15 mm on a stalk fixed to the flange (``link_ee``),
its centre at :data:`NOMINAL_FIDUCIAL_FLANGE` = (−40, 0, +40) mm in the flange frame (drawing value; the true
mounted offset differs by the sim's perturbation, see ``sim_mock.cell_truth``). With the sim cell's home
pose (tool pointing down, flange x along task +y) the sphere sits 4 cm towards the tissue and 4 cm below the
flange, ≈ 0.19 m in front of the nominal D405 (ideal range 7–50 cm, FACTS §4). The arm and the tool are not
rendered; the sphere is, as a UV-sphere mesh (vertices on the sphere, ≈ 0.02 mm facet sagitta), added to the
scene by :func:`with_fiducial` so the unchanged virtual D405 films it.

Operator stand-ins (what a person does by hand on a real cell), pure functions of the TRUE frames:

- :func:`pivot_flange_poses`: flange poses that put the TRUE tool tip into a fixed divot while the tool is
  tilted through several orientations, each with a placement error (the tip's play in the divot plus the
  robot's pose error), Gaussian, σ = ``placement_noise`` per axis (default 0.05 mm);
- :func:`touch_flange_pose`: the flange pose that puts the TRUE tip on a point (a task-frame mark), with the
  same kind of placement error.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from sim_mock.errors import SimError
from sim_mock.scene import Scene

__all__ = [
    "FIDUCIAL_RADIUS",
    "NOMINAL_FIDUCIAL_FLANGE",
    "DEFAULT_PLACEMENT_NOISE",
    "PivotTilt",
    "DEFAULT_PIVOT_TILTS",
    "sphere_mesh",
    "SceneWithFiducial",
    "with_fiducial",
    "fiducial_center",
    "pivot_flange_poses",
    "touch_flange_pose",
]

FloatArray = npt.NDArray[np.float64]

FIDUCIAL_RADIUS = 0.015
"""Radius of the fiducial sphere [m]."""

NOMINAL_FIDUCIAL_FLANGE: tuple[float, float, float] = (-0.04, 0.0, 0.04)
"""Drawing position of the sphere centre in the flange frame ``link_ee`` [m]."""

DEFAULT_PLACEMENT_NOISE = 5e-5
"""σ per axis of the operator's tip placement (divot play + robot pose error) [m]."""

_SPHERE_RESOLUTION = 64


def _vec3(v: npt.ArrayLike, name: str) -> FloatArray:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise SimError(f"{name} must be a finite 3-vector [m], got {np.asarray(v).tolist()}")
    return a


def _pose(T: npt.ArrayLike, name: str) -> FloatArray:
    a = np.asarray(T, dtype=np.float64)
    if a.shape != (4, 4) or not np.all(np.isfinite(a)):
        raise SimError(f"{name} must be a finite (4, 4) transform, got shape {a.shape}")
    R = a[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or not np.allclose(a[3], [0.0, 0.0, 0.0, 1.0]):
        raise SimError(f"{name} must be a rigid transform, got\n{a}")
    return a


def sphere_mesh(center: npt.ArrayLike, radius: float) -> tuple[FloatArray, npt.NDArray[np.int32]]:
    """Triangle mesh of a sphere.

    Args:
        center: centre [m], shape (3,).
        radius: radius [m], in (0, 0.1].
    Returns:
        vertices [m], shape (V, 3), on the sphere; triangles, shape (F, 3) int32, outward-facing.
    """
    import open3d as o3d

    c = _vec3(center, "sphere centre")
    if not (math.isfinite(radius) and 0.0 < radius <= 0.1):
        raise SimError(f"sphere radius must lie in (0, 0.1] m, got {radius}")
    mesh = o3d.geometry.TriangleMesh.create_sphere(radius=radius, resolution=_SPHERE_RESOLUTION)
    v = np.asarray(mesh.vertices, dtype=np.float64) + c
    f = np.asarray(mesh.triangles, dtype=np.int32)
    return v, f


@dataclass(frozen=True, eq=False)
class SceneWithFiducial(Scene):
    """A scene with the fiducial sphere in it (task frame); renders like any :class:`Scene`.

    Attributes:
        fiducial_center: sphere centre in the task frame [m], shape (3,), or None (hidden: out of view,
            occluded, or not mounted).
        fiducial_radius: sphere radius [m].
    """

    fiducial_center: FloatArray | None = None
    fiducial_radius: float = FIDUCIAL_RADIUS

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.fiducial_center is not None:
            c = _vec3(self.fiducial_center, "fiducial_center")
            c.setflags(write=False)
            object.__setattr__(self, "fiducial_center", c)
        if not (math.isfinite(self.fiducial_radius) and 0.0 < self.fiducial_radius <= 0.1):
            raise SimError(f"fiducial_radius must lie in (0, 0.1] m, got {self.fiducial_radius}")

    def mesh(self, include_table: bool = True) -> tuple[FloatArray, npt.NDArray[np.int32]]:
        """The scene's mesh (see :meth:`Scene.mesh`) plus the sphere when it is shown; task frame [m]."""
        v, f = super().mesh(include_table)
        if self.fiducial_center is None:
            return v, f
        sv, sf = sphere_mesh(self.fiducial_center, self.fiducial_radius)
        return np.concatenate([v, sv]), np.concatenate([f, sf + v.shape[0]]).astype(np.int32)


def with_fiducial(
    scene: Scene, center_task: npt.ArrayLike | None, radius: float = FIDUCIAL_RADIUS
) -> SceneWithFiducial:
    """``scene`` with the fiducial sphere at ``center_task`` [m], shape (3,), task frame (None: hidden)."""
    base = {name: getattr(scene, name) for name in Scene.__dataclass_fields__}
    center = None if center_task is None else _vec3(center_task, "center_task")
    return SceneWithFiducial(**base, fiducial_center=center, fiducial_radius=radius)


def fiducial_center(
    T_task_base: npt.ArrayLike, T_base_flange: npt.ArrayLike, fiducial_flange: npt.ArrayLike
) -> FloatArray:
    """Sphere centre in the task frame [m], shape (3,): ``T_task_base @ T_base_flange @ o``.

    Args:
        T_task_base: base pose in the (true) task frame, shape (4, 4).
        T_base_flange: the (true) flange pose, shape (4, 4).
        fiducial_flange: sphere centre in the flange frame ``o`` [m], shape (3,).
    """
    T = _pose(T_task_base, "T_task_base") @ _pose(T_base_flange, "T_base_flange")
    o = _vec3(fiducial_flange, "fiducial_flange")
    return np.asarray(T[:3, :3] @ o + T[:3, 3], dtype=np.float64)


@dataclass(frozen=True)
class PivotTilt:
    """One orientation of the pivot motion.

    Attributes:
        azimuth: direction of the tilt axis in the base xy plane [rad].
        tilt: tilt of the tool about that (horizontal, through the divot) axis [rad].
        yaw: rotation about the flange z axis (the tool's roll) [rad].
    """

    azimuth: float
    tilt: float
    yaw: float = 0.0

    def __post_init__(self) -> None:
        for name in ("azimuth", "tilt", "yaw"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise SimError(f"pivot tilt {name} must be finite [rad], got {v}")
        if abs(self.tilt) > math.radians(45.0):
            raise SimError(f"pivot tilt must be within ±45° ({math.radians(45.0):.4f} rad), got {self.tilt}")


DEFAULT_PIVOT_TILTS: tuple[PivotTilt, ...] = (
    PivotTilt(0.0, 0.0, 0.0),
    *(PivotTilt(math.radians(a), math.radians(20.0)) for a in range(0, 360, 45)),
    PivotTilt(0.0, 0.0, math.radians(20.0)),
)
"""Ten orientations: upright, eight 20° tilts around the compass (neighbours 15° apart: short moves), and
upright rolled 20°."""


def pivot_flange_poses(
    T_flange_tcp: npt.ArrayLike,
    pivot_base: npt.ArrayLike,
    R_base_flange: npt.ArrayLike,
    rng: np.random.Generator,
    tilts: Sequence[PivotTilt] = DEFAULT_PIVOT_TILTS,
    placement_noise: float = DEFAULT_PLACEMENT_NOISE,
) -> FloatArray:
    """Flange poses that hold the (true) tool tip in a divot at ``pivot_base`` while the tool tilts.

    Args:
        T_flange_tcp: the TRUE tool, shape (4, 4) [m].
        pivot_base: the divot in the base frame [m], shape (3,).
        R_base_flange: the upright flange orientation, shape (3, 3) (tool pointing down).
        rng: generator of the placement error.
        tilts: the orientations (tilt axis through the divot, then the tool's roll).
        placement_noise: σ per axis of the tip placement [m], in [0, 1e-3].
    Returns:
        shape (K, 4, 4), K = ``len(tilts)``: ``T_base_flange`` with the true tip at the divot plus the error.
    """
    tool = _pose(T_flange_tcp, "T_flange_tcp")
    p = _vec3(pivot_base, "pivot_base")
    R0 = np.asarray(R_base_flange, dtype=np.float64)
    if R0.shape != (3, 3) or not np.allclose(R0 @ R0.T, np.eye(3), atol=1e-6):
        raise SimError(f"R_base_flange must be a rotation (3, 3), got\n{R0}")
    if not (math.isfinite(placement_noise) and 0.0 <= placement_noise <= 1e-3):
        raise SimError(f"placement_noise must lie in [0, 1e-3] m, got {placement_noise}")
    if len(tilts) < 1:
        raise SimError("pivot_flange_poses needs at least one tilt")
    out = np.zeros((len(tilts), 4, 4))
    for k, t in enumerate(tilts):
        axis = np.array([math.cos(t.azimuth), math.sin(t.azimuth), 0.0])
        R = Rotation.from_rotvec(axis * t.tilt).as_matrix() @ R0 @ Rotation.from_rotvec([0, 0, t.yaw]).as_matrix()
        out[k] = touch_flange_pose(tool, p, R, rng, placement_noise)
    return out


def touch_flange_pose(
    T_flange_tcp: npt.ArrayLike,
    point_base: npt.ArrayLike,
    R_base_flange: npt.ArrayLike,
    rng: np.random.Generator,
    placement_noise: float = DEFAULT_PLACEMENT_NOISE,
) -> FloatArray:
    """The flange pose with orientation ``R_base_flange`` (3, 3) that puts the (true) tip on ``point_base``.

    Args:
        T_flange_tcp: the TRUE tool, shape (4, 4) [m].
        point_base: the point touched, base frame [m], shape (3,).
        R_base_flange: flange orientation, shape (3, 3).
        rng: generator of the placement error.
        placement_noise: σ per axis of the tip placement [m], in [0, 1e-3].
    Returns:
        ``T_base_flange``, shape (4, 4).
    """
    tool = _pose(T_flange_tcp, "T_flange_tcp")
    p = _vec3(point_base, "point_base")
    R = np.asarray(R_base_flange, dtype=np.float64)
    if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
        raise SimError(f"R_base_flange must be a rotation (3, 3), got\n{R}")
    if not (math.isfinite(placement_noise) and 0.0 <= placement_noise <= 1e-3):
        raise SimError(f"placement_noise must lie in [0, 1e-3] m, got {placement_noise}")
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p - R @ tool[:3, 3] + rng.normal(0.0, placement_noise, size=3)
    return T
