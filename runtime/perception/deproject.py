"""Depth image → 3-D points in the camera frame (D405 depth optical frame: x right, y down, z forward).

Pixel (u, v) is the centre of column u, row v (librealsense's convention: [0, 0] is the centre of the top-left
pixel). A pixel with raw depth r and depth scale s lies at ``z * (x', y', 1)`` with planar depth ``z = r * s``
and (x', y') the undistorted normalised image coordinates of (u, v). Distortion follows librealsense's
``rs2_deproject_pixel_to_point`` (2.5x): ``none``; ``brown_conrady`` and ``inverse_brown_conrady``,
undistorted by its 10-step fixed-point iteration; other models are refused. (librealsense 2.59's own
``rs.pointcloud`` block disagrees for non-zero coefficients — it ignores ``brown_conrady`` and applies
``inverse_brown_conrady`` in closed form; a D405 depth stream reports zero coefficients, where all agree.)
"""

from __future__ import annotations

import functools
import math

import numpy as np
import numpy.typing as npt

from hardware.camera import CameraIntrinsics, DepthFrame
from runtime.perception.errors import InvalidPerceptionSettings, NonFiniteInput, UnsupportedDistortion

__all__ = [
    "SUPPORTED_DISTORTION_MODELS",
    "check_intrinsics",
    "intrinsics_key",
    "deproject",
    "normalized_rays",
    "raw_depth_limits",
    "valid_depth_mask",
]

SUPPORTED_DISTORTION_MODELS = ("none", "brown_conrady", "inverse_brown_conrady")
"""Distortion models ``deproject`` implements (names as ``rs.distortion`` spells them)."""

_UNDISTORT_ITERATIONS = 10
"""librealsense's iteration count for Brown–Conrady undistortion ("10 iterations determined empirically")."""

_RAW_MAX = 65535


def _model_name(intrinsics: CameraIntrinsics) -> str:
    name = intrinsics.model.strip().lower()
    return name.removeprefix("distortion.")


def check_intrinsics(intrinsics: CameraIntrinsics) -> str:
    """The normalised distortion model name; refuses non-finite coefficients and unsupported models."""
    coeffs = np.asarray(intrinsics.coeffs, dtype=np.float64)
    bad = int(np.count_nonzero(~np.isfinite(coeffs)))
    if bad:
        raise NonFiniteInput("intrinsics.coeffs", bad, coeffs.size)
    name = _model_name(intrinsics)
    if name not in SUPPORTED_DISTORTION_MODELS:
        raise UnsupportedDistortion(intrinsics.model, SUPPORTED_DISTORTION_MODELS)
    return name


def intrinsics_key(intrinsics: CameraIntrinsics) -> tuple[object, ...]:
    """A hashable key of the values that fix the pixel rays (coefficients may arrive as a list)."""
    i = intrinsics
    return (i.width, i.height, i.fx, i.fy, i.ppx, i.ppy, _model_name(i), tuple(float(c) for c in i.coeffs))


def normalized_rays(intrinsics: CameraIntrinsics) -> npt.NDArray[np.float64]:
    """Undistorted normalised coordinates (x', y') of every pixel, row-major.

    Args:
        intrinsics: the depth stream's intrinsics (cached per value).
    Returns:
        shape (height * width, 2) float64, read-only; pixel (u, v) is row ``v * width + u``; the point at
        planar depth z [m] is ``(z x', z y', z)``.
    Raises:
        UnsupportedDistortion, NonFiniteInput: see ``check_intrinsics``.
    """
    check_intrinsics(intrinsics)
    return _rays(intrinsics_key(intrinsics))


@functools.lru_cache(maxsize=8)
def _rays(key: tuple[object, ...]) -> npt.NDArray[np.float64]:
    w, h, fx, fy, ppx, ppy, model, coeffs = key
    assert isinstance(w, int) and isinstance(h, int) and isinstance(coeffs, tuple)
    assert isinstance(fx, float | int) and isinstance(fy, float | int)
    assert isinstance(ppx, float | int) and isinstance(ppy, float | int)
    u = np.arange(w, dtype=np.float64)
    v = np.arange(h, dtype=np.float64)
    x = np.broadcast_to((u - ppx) / fx, (h, w)).reshape(-1)
    y = np.broadcast_to(((v - ppy) / fy)[:, None], (h, w)).reshape(-1)
    k1, k2, p1, p2, k3 = (float(c) for c in coeffs)
    if model != "none" and any(c != 0.0 for c in (k1, k2, p1, p2, k3)):
        x, y = _undistort(x, y, k1, k2, p1, p2, k3, inverse=model == "inverse_brown_conrady")
    rays = np.stack([x, y], axis=1)
    rays.setflags(write=False)
    return rays


def _undistort(
    xo: npt.NDArray[np.float64],
    yo: npt.NDArray[np.float64],
    k1: float,
    k2: float,
    p1: float,
    p2: float,
    k3: float,
    *,
    inverse: bool,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """librealsense's fixed-point undistortion, vectorised; inputs/outputs shape (N,) normalised coordinates.

    Each step: ``r2 = x² + y²``, ``icdist = 1 / (1 + ((k3 r2 + k2) r2 + k1) r2)``, tangential terms taken at
    (x, y) for ``brown_conrady`` and at (x / icdist, y / icdist) for ``inverse_brown_conrady``, then
    ``x = (xo − dx) icdist``.
    """
    x = xo.copy()
    y = yo.copy()
    for _ in range(_UNDISTORT_ITERATIONS):
        r2 = x * x + y * y
        icdist = 1.0 / (1.0 + ((k3 * r2 + k2) * r2 + k1) * r2)
        if inverse:
            xq = x / icdist
            yq = y / icdist
        else:
            xq = x
            yq = y
        dx = 2.0 * p1 * xq * yq + p2 * (r2 + 2.0 * xq * xq)
        dy = 2.0 * p2 * xq * yq + p1 * (r2 + 2.0 * yq * yq)
        x = (xo - dx) * icdist
        y = (yo - dy) * icdist
    return x, y


def raw_depth_limits(depth_scale: float, min_depth: float, max_depth: float) -> tuple[int, int]:
    """The raw-unit interval [lo, hi] whose depths ``r * depth_scale`` (float64) lie in [min, max] depth.

    Args:
        depth_scale: metres per unit [m], > 0.
        min_depth, max_depth: planar depth range [m], 0 < min_depth <= max_depth.
    Returns:
        (lo, hi) raw units, 1 <= lo; the interval is empty when lo > hi.
    """
    if not (math.isfinite(min_depth) and math.isfinite(max_depth) and 0.0 < min_depth <= max_depth):
        raise InvalidPerceptionSettings("depth_range", (min_depth, max_depth), "0 < min <= max, finite [m]")
    lo = max(1, math.ceil(min_depth / depth_scale))
    while lo > 1 and (lo - 1) * depth_scale >= min_depth:
        lo -= 1
    while lo * depth_scale < min_depth:
        lo += 1
    hi = min(_RAW_MAX, math.floor(max_depth / depth_scale))
    while hi < _RAW_MAX and (hi + 1) * depth_scale <= max_depth:
        hi += 1
    while hi >= 1 and hi * depth_scale > max_depth:
        hi -= 1
    return lo, hi


def valid_depth_mask(frame: DepthFrame, depth_range: tuple[float, float] | None = None) -> npt.NDArray[np.bool_]:
    """Pixels with a depth reading (raw > 0), inside ``depth_range`` [m] when given; shape (height, width)."""
    if depth_range is None:
        return frame.depth > 0
    lo, hi = raw_depth_limits(frame.depth_scale, depth_range[0], depth_range[1])
    return (frame.depth >= lo) & (frame.depth <= hi)


def deproject(frame: DepthFrame, depth_range: tuple[float, float] | None = None) -> npt.NDArray[np.float32]:
    """Points of every valid pixel in the camera frame, row-major pixel order.

    Args:
        frame: the depth frame (uint16 depth (H, W), depth_scale [m/unit], intrinsics).
        depth_range: keep planar depths in [min, max] [m]; None keeps every raw > 0.
    Returns:
        shape (N, 3) float32 [m], camera frame (x right, y down, z forward), N = number of valid pixels.
    Raises:
        UnsupportedDistortion, NonFiniteInput: the intrinsics cannot be deprojected.
    """
    rays = normalized_rays(frame.intrinsics)
    mask = valid_depth_mask(frame, depth_range).reshape(-1)
    idx = np.flatnonzero(mask)
    z = frame.depth.reshape(-1)[idx].astype(np.float32) * np.float32(frame.depth_scale)
    out = np.empty((idx.size, 3), dtype=np.float32)
    out[:, 0] = rays[idx, 0].astype(np.float32) * z
    out[:, 1] = rays[idx, 1].astype(np.float32) * z
    out[:, 2] = z
    return out
