"""The crop box's footprint in the image: the pixels whose rays can reach the box inside the depth range.

Computed once per (intrinsics, ``T_task_camera``, crop box, depth range), it lets the per-frame work touch
only those pixels; it also holds each pixel's ray direction already rotated into the task frame, so a pixel at
planar depth z is at ``t + z * d`` in the task frame. The footprint is conservative (the box and the depth
range are inflated by 1 mm for the test) and the exact crop is still applied to every point, so the result is
the same as deprojecting every pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hardware.camera import CameraIntrinsics
from runtime.perception.crop import CropBox
from runtime.perception.deproject import normalized_rays

__all__ = ["CropFootprint", "crop_footprint", "task_directions"]

_MARGIN_M = 1e-3


@dataclass(frozen=True, eq=False)
class CropFootprint:
    """Pixels that can see the crop box, and their task-frame rays.

    Attributes:
        pixels: flat pixel indices (row-major), shape (M,) int64, ascending.
        directions: task-frame ray directions per pixel, shape (3, M) float32; the point at planar depth z [m]
            is ``translation + z * directions[:, j]``.
        translation: camera origin in the task frame, shape (3,) float32 [m].
    """

    pixels: npt.NDArray[np.int64]
    directions: npt.NDArray[np.float32]
    translation: npt.NDArray[np.float32]


def task_directions(rays: npt.NDArray[np.float64], rot: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Rotate pixel rays ``(x', y', 1)`` into the task frame.

    Args:
        rays: normalised coordinates (x', y'), shape (M, 2) (rows of ``normalized_rays``).
        rot: rotation block of ``T_task_camera``, shape (3, 3).
    Returns:
        shape (3, M) float64: the task-frame displacement per metre of planar depth.
    """
    out: npt.NDArray[np.float64] = rot[:, 0:1] * rays[:, 0] + rot[:, 1:2] * rays[:, 1] + rot[:, 2:3]
    return out


def crop_footprint(
    intrinsics: CameraIntrinsics,
    T_task_camera: npt.NDArray[np.float64],
    crop: CropBox,
    depth_range: tuple[float, float],
) -> CropFootprint:
    """The footprint of ``crop`` seen through ``intrinsics`` from ``T_task_camera``.

    Args:
        intrinsics: depth stream intrinsics (distortion handled by ``normalized_rays``).
        T_task_camera: validated rigid transform, shape (4, 4) [m].
        crop: task-frame box.
        depth_range: (min, max) planar depth [m].
    Returns:
        the footprint (a slab test of each pixel's ray segment against the inflated box).
    """
    rays = normalized_rays(intrinsics)
    rot = T_task_camera[:3, :3]
    t = T_task_camera[:3, 3]
    d = task_directions(rays, rot)  # (3, HW) float64
    n_pix = d.shape[1]
    enter = np.full(n_pix, depth_range[0] - _MARGIN_M)
    leave = np.full(n_pix, depth_range[1] + _MARGIN_M)
    ok = np.ones(n_pix, dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for a in range(3):
            lo = crop.min[a] - _MARGIN_M - t[a]
            hi = crop.max[a] + _MARGIN_M - t[a]
            da = d[a]
            zero = da == 0.0
            s1 = lo / da
            s2 = hi / da
            near = np.where(zero, -np.inf, np.minimum(s1, s2))
            far = np.where(zero, np.inf, np.maximum(s1, s2))
            np.maximum(enter, near, out=enter)
            np.minimum(leave, far, out=leave)
            if not (lo <= 0.0 <= hi):
                ok &= ~zero
    ok &= enter <= leave
    pixels = np.flatnonzero(ok).astype(np.int64)
    directions = np.ascontiguousarray(d[:, pixels], dtype=np.float32)
    for arr in (pixels, directions):
        arr.setflags(write=False)
    translation = t.astype(np.float32)
    translation.setflags(write=False)
    return CropFootprint(pixels=pixels, directions=directions, translation=translation)
