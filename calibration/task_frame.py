"""The task frame ``T_base_task`` from points touched with the calibrated tool tip.

Inputs (all in the base frame): the origin, one or more points on the +x axis, and points on the task plane.

1. Plane: total least squares (SVD) through every point (origin, axis points, plane points); the normal is
   the task ``z`` axis, signed to point along ``z_hint`` (default: base +z, i.e. up, away from the table).
2. ``x``: direction of the line fitted through the origin and the axis points, projected onto the plane.
3. ``y = z × x`` (right-handed); origin: the touched origin projected onto the fitted plane.

Residuals: the distance of every point to the plane [m].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from calibration.errors import CalibrationError, DegenerateData, TooFewPoses
from calibration.residuals import ResidualBounds, Residuals
from calibration.transform import validate_transform

__all__ = ["TaskFrameResult", "DEFAULT_TASK_BOUNDS", "fit_task_frame"]

FloatArray = npt.NDArray[np.float64]

DEFAULT_TASK_BOUNDS = ResidualBounds(rms=0.5e-3, max=1.5e-3)
"""Plane-fit residual bounds [m] (a flat fixture touched with a calibrated tip)."""


@dataclass(frozen=True, eq=False)
class TaskFrameResult:
    """Result of a task-frame fit.

    Attributes:
        T_base_task: the task frame in the base frame, shape (4, 4) [m].
        residuals: distance of each touched point to the fitted plane [m] (order: origin, axis points,
            plane points).
        points_base: every touched point [m], shape (N, 3), same order.
    """

    T_base_task: FloatArray
    residuals: Residuals
    points_base: FloatArray

    def __post_init__(self) -> None:
        T = validate_transform(self.T_base_task, "T_base_task")
        p = np.array(self.points_base, dtype=np.float64)
        T.setflags(write=False)
        p.setflags(write=False)
        object.__setattr__(self, "T_base_task", T)
        object.__setattr__(self, "points_base", p)

    def data_arrays(self) -> dict[str, FloatArray]:
        """The touched points and the fit as named arrays (for the ``.npz`` beside the calibration file)."""
        return {
            "T_base_task": np.asarray(self.T_base_task),
            "points_base": np.asarray(self.points_base),
            "plane_distances": np.asarray(self.residuals.per_point),
        }


def _points(a: Any, name: str) -> FloatArray:
    p = np.asarray(a, dtype=np.float64)
    if p.ndim == 1:
        p = p.reshape(1, -1)
    if p.ndim != 2 or p.shape[1] != 3 or not np.all(np.isfinite(p)):
        raise CalibrationError(f"task frame: {name} must be finite with shape (N, 3) or (3,), got {p.shape}")
    return p


def fit_task_frame(
    origin: Any,
    x_axis_points: Any,
    plane_points: Any,
    *,
    z_hint: Any = (0.0, 0.0, 1.0),
    min_plane_points: int = 3,
    min_axis_length: float = 0.05,
    min_plane_extent: float = 0.02,
    bounds: ResidualBounds = DEFAULT_TASK_BOUNDS,
) -> TaskFrameResult:
    """``T_base_task`` from touched points (base frame).

    Args:
        origin: the touched task origin [m], shape (3,).
        x_axis_points: points on the +x axis [m], shape (L, 3) or (3,), L >= 1.
        plane_points: further points on the task plane, off the x axis [m], shape (M, 3),
            M >= ``min_plane_points``.
        z_hint: direction the task ``z`` must point along, base frame, shape (3,) [-].
        min_plane_points: fewest plane points accepted.
        min_axis_length: the farthest axis point must be at least this far from the origin [m].
        min_plane_extent: the points' extent across the x axis (second principal RMS extent) must reach
            this [m], else the plane is not constrained.
        bounds: plane-distance residual bounds [m].

    Raises:
        TooFewPoses: too few plane points.
        DegenerateData: axis too short, points (nearly) collinear, x axis along the normal, ``z_hint`` in
            the plane.
        ResidualTooLarge: the points are not on a plane within ``bounds``.
    """
    o = _points(origin, "origin")
    if o.shape[0] != 1:
        raise CalibrationError(f"task frame: origin must be one point (3,), got {o.shape}")
    xa = _points(x_axis_points, "x_axis_points")
    pl = _points(plane_points, "plane_points") if np.size(plane_points) else np.zeros((0, 3))
    if pl.shape[0] < min_plane_points:
        raise TooFewPoses("task plane points", pl.shape[0], min_plane_points)
    hint = np.asarray(z_hint, dtype=np.float64).reshape(-1)
    if hint.shape != (3,) or not np.all(np.isfinite(hint)) or float(np.linalg.norm(hint)) < 1e-9:
        raise CalibrationError(f"task frame: z_hint must be a finite non-zero (3,) vector, got {z_hint}")

    axis_len = float(np.max(np.linalg.norm(xa - o, axis=1)))
    if axis_len < min_axis_length:
        raise DegenerateData(
            "distance from the origin to the farthest x-axis point [m]", axis_len, min_axis_length
        )
    pts = np.vstack([o, xa, pl])
    mu = pts.mean(axis=0)
    _, sv, Vt = np.linalg.svd(pts - mu)
    extent = float(sv[1] / np.sqrt(pts.shape[0]))
    if extent < min_plane_extent:
        raise DegenerateData(
            "extent of the touched points across their main axis [m]",
            extent,
            min_plane_extent,
            "touch plane points away from the x axis",
        )
    z = Vt[2]
    if abs(float(z @ hint)) < 1e-3 * float(np.linalg.norm(hint)):
        raise DegenerateData("|cos| between the plane normal and z_hint", abs(float(z @ hint)), 1e-3)
    if float(z @ hint) < 0:
        z = -z
    # x: line through the origin and the axis points (principal direction), signed towards the axis points
    line = np.vstack([o, xa])
    if line.shape[0] == 2:
        d = xa[0] - o[0]
    else:
        d = np.linalg.svd(line - line.mean(axis=0))[2][0]
        if float(d @ (xa.mean(axis=0) - o[0])) < 0:
            d = -d
    d = d / np.linalg.norm(d)
    x = d - float(d @ z) * z
    nx = float(np.linalg.norm(x))
    if nx < 0.5:
        raise DegenerateData(
            "in-plane part of the x axis direction [-]", nx, 0.5, "the x points leave the plane"
        )
    x /= nx
    y = np.cross(z, x)
    dist = (pts - mu) @ z
    origin_on_plane = o[0] - float((o[0] - mu) @ z) * z
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, origin_on_plane
    residuals = Residuals.from_per_point(np.abs(dist))
    residuals.check(bounds, "task frame plane fit T_base_task")
    return TaskFrameResult(T_base_task=T, residuals=residuals, points_base=pts)
