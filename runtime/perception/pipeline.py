"""The perception pipeline: depth frame → task frame → crop → voxel → outliers → grid → exactly n points (FPS).

One ``Perception`` per cell: it holds the settings and ``T_task_camera`` (from calibration) and caches, per
camera intrinsics, the crop box's image footprint, so a frame costs only the pixels that can see the box
(``cache_footprint=False`` skips the cache for one-off transforms; both paths give bit-identical clouds).
Every step is deterministic: the same frame gives a bit-identical cloud. Any doubt is a ``PerceptionError``
(no cloud, hence no plan and no motion).
"""

from __future__ import annotations

import time
from collections import OrderedDict

import numpy as np
import numpy.typing as npt

from hardware.camera import CameraIntrinsics, DepthFrame
from runtime.perception.cloud import PerceivedCloud, PerceptionCounts, PerceptionTimings
from runtime.perception.deproject import check_intrinsics, intrinsics_key, normalized_rays, raw_depth_limits
from runtime.perception.errors import EmptyCrop, InvalidPerceptionSettings, NonFiniteInput, TooFewPoints
from runtime.perception.farthest_point_sampling import farthest_point_sampling
from runtime.perception.footprint import CropFootprint, crop_footprint, task_directions
from runtime.perception.settings import PerceptionSettings
from runtime.perception.stage import PerceptionStage
from runtime.perception.transform import checked_rigid_transform
from runtime.perception.voxel import voxel_downsample_columns

__all__ = ["Perception", "perceive"]

_FOOTPRINT_CACHE = 4


class Perception:
    """Depth frames (or camera-frame clouds) → ``PerceivedCloud`` for fixed settings and calibration.

    Args:
        settings: crop, depth range, voxel size, outlier filter, n_points, min_points.
        T_task_camera: camera (D405 depth optical frame) → task frame, shape (4, 4) [m], rigid.
        cache_footprint: keep the crop box's image footprint per intrinsics (the first frame pays ~30 ms,
            later frames touch only the footprint's pixels); False deprojects every valid pixel of every
            frame (for a transform used once, e.g. a perturbed training scene).
    Raises:
        NonFiniteInput, InvalidTransform: ``T_task_camera`` is not a finite rigid transform.
    """

    def __init__(
        self, settings: PerceptionSettings, T_task_camera: npt.ArrayLike, *, cache_footprint: bool = True
    ) -> None:
        if not isinstance(settings, PerceptionSettings):
            raise InvalidPerceptionSettings("settings", settings, "a PerceptionSettings")
        self._settings = settings
        self._T = checked_rigid_transform(T_task_camera, "T_task_camera")
        self._cache_footprint = bool(cache_footprint)
        self._footprints: OrderedDict[tuple[object, ...], CropFootprint] = OrderedDict()
        self._raw_limits: dict[float, tuple[int, int]] = {}

    @property
    def settings(self) -> PerceptionSettings:
        return self._settings

    @property
    def T_task_camera(self) -> npt.NDArray[np.float64]:
        """Camera → task transform, shape (4, 4), read-only."""
        return self._T

    def footprint(self, intrinsics: CameraIntrinsics) -> CropFootprint:
        """The crop box's image footprint for these intrinsics (computed once, then cached)."""
        check_intrinsics(intrinsics)
        key = intrinsics_key(intrinsics)
        fp = self._footprints.get(key)
        if fp is None:
            s = self._settings
            fp = crop_footprint(intrinsics, self._T, s.crop, s.depth_range)
            self._footprints[key] = fp
            while len(self._footprints) > _FOOTPRINT_CACHE:
                self._footprints.popitem(last=False)
        else:
            self._footprints.move_to_end(key)
        return fp

    def perceive(self, frame: DepthFrame) -> PerceivedCloud:
        """The cloud of one depth frame.

        Args:
            frame: uint16 depth (H, W) with its depth scale [m/unit] and intrinsics.
        Returns:
            ``settings.n_points`` points, float32 (n, 3) [m], task frame, with counts and timings.
        Raises:
            UnsupportedDistortion, NonFiniteInput: the intrinsics cannot be deprojected.
            TooFewPoints: a stage left fewer than ``min_points`` (which stage, how many).
            EmptyCrop: no valid point in the crop box (how many valid points, the box).
        """
        t0 = time.perf_counter()
        s = self._settings
        lo, hi = self._limits(frame.depth_scale)
        raw = frame.depth.reshape(-1)
        valid = (raw >= lo) & (raw <= hi)
        n_valid = int(np.count_nonzero(valid))
        if self._cache_footprint:
            fp = self.footprint(frame.intrinsics)
        else:
            check_intrinsics(frame.intrinsics)
        if n_valid < s.min_points:
            raise TooFewPoints(PerceptionStage.DEPTH, n_valid, s.min_points)
        if self._cache_footprint:
            r = raw[fp.pixels]
            sel = np.flatnonzero((r >= lo) & (r <= hi))
            r_sel = r[sel]
            d = fp.directions[:, sel]
            t = fp.translation
        else:
            sel = np.flatnonzero(valid)
            r_sel = raw[sel]
            d = task_directions(normalized_rays(frame.intrinsics)[sel], self._T[:3, :3]).astype(np.float32)
            t = self._T[:3, 3].astype(np.float32)
        z = r_sel.astype(np.float32)
        z *= np.float32(frame.depth_scale)
        x = d[0] * z
        x += t[0]
        y = d[1] * z
        y += t[1]
        z_task = d[2] * z
        z_task += t[2]
        t1 = time.perf_counter()
        inside = np.flatnonzero(s.crop.contains(x, y, z_task))
        cols = np.empty((3, inside.size), dtype=np.float32)
        np.take(x, inside, out=cols[0])
        np.take(y, inside, out=cols[1])
        np.take(z_task, inside, out=cols[2])
        t2 = time.perf_counter()
        return self._finish(cols, n_valid, t0, t1, t2, frame.timestamp, frame.frame_number)

    def perceive_points(
        self, points_camera: npt.NDArray[np.floating], *, timestamp: float = 0.0, frame_number: int = 0
    ) -> PerceivedCloud:
        """The cloud of camera-frame points (e.g. a logged raw cloud), through the same stages.

        Args:
            points_camera: shape (N, 3) [m], camera frame; points whose z lies outside the depth range are
                dropped like invalid pixels (so an all-zero "no data" point is dropped).
            timestamp, frame_number: copied into the result.
        Raises:
            NonFiniteInput: NaN/inf coordinates (how many); then as ``perceive``.
        """
        t0 = time.perf_counter()
        s = self._settings
        p = np.asarray(points_camera)
        if p.ndim != 2 or p.shape[1] != 3:
            raise InvalidPerceptionSettings("points_camera.shape", p.shape, "(N, 3)")
        bad = int(np.count_nonzero(~np.isfinite(p)))
        if bad:
            raise NonFiniteInput("points_camera", bad, p.size)
        p64 = p.astype(np.float64, copy=False)
        zc = p64[:, 2]
        valid = np.flatnonzero((zc >= s.depth_range[0]) & (zc <= s.depth_range[1]))
        n_valid = int(valid.size)
        if n_valid < s.min_points:
            raise TooFewPoints(PerceptionStage.DEPTH, n_valid, s.min_points)
        cam = np.ascontiguousarray(p64[valid].T)  # (3, N)
        rot = self._T[:3, :3]
        task = (rot @ cam + self._T[:3, 3:4]).astype(np.float32)
        t1 = time.perf_counter()
        cols = np.compress(s.crop.contains(task[0], task[1], task[2]), task, axis=1)
        t2 = time.perf_counter()
        return self._finish(cols, n_valid, t0, t1, t2, timestamp, frame_number)

    def _limits(self, depth_scale: float) -> tuple[int, int]:
        lim = self._raw_limits.get(depth_scale)
        if lim is None:
            lim = raw_depth_limits(depth_scale, *self._settings.depth_range)
            self._raw_limits[depth_scale] = lim
        return lim

    def _finish(
        self,
        cols: npt.NDArray[np.float32],
        n_valid: int,
        t0: float,
        t1: float,
        t2: float,
        timestamp: float,
        frame_number: int,
    ) -> PerceivedCloud:
        """Voxel, outliers, sampling grid and FPS of the in-crop points ``cols``, shape (3, N) float32 [m] (task)."""
        s = self._settings
        n_crop = int(cols.shape[1])
        if n_crop == 0:
            raise EmptyCrop(n_valid, s.crop.min, s.crop.max)
        if n_crop < s.min_points:
            raise TooFewPoints(PerceptionStage.CROP, n_crop, s.min_points)
        if s.voxel_size is not None:
            cols = voxel_downsample_columns(cols, s.voxel_size, s.crop.min)
        n_vox = int(cols.shape[1])
        if n_vox < s.min_points:
            raise TooFewPoints(PerceptionStage.VOXEL, n_vox, s.min_points)
        t3 = time.perf_counter()
        if s.outliers is not None:
            cols = np.compress(s.outliers.inlier_mask(cols.T), cols, axis=1)
        n_out = int(cols.shape[1])
        if n_out < s.min_points:
            raise TooFewPoints(PerceptionStage.OUTLIERS, n_out, s.min_points)
        t4 = time.perf_counter()
        if s.sampling_grid is not None:
            cols = voxel_downsample_columns(cols, s.sampling_grid, s.crop.min)
        n_grid = int(cols.shape[1])
        if n_grid < s.n_points:
            raise TooFewPoints(PerceptionStage.GRID, n_grid, s.n_points)
        idx = farthest_point_sampling(cols.T, s.n_points)
        out = np.ascontiguousarray(cols.T[idx])
        out.setflags(write=False)
        t5 = time.perf_counter()
        counts = PerceptionCounts(
            valid_pixels=n_valid,
            in_crop=n_crop,
            after_voxel=n_vox,
            after_outliers=n_out,
            after_grid=n_grid,
            sampled=int(idx.size),
        )
        timings = PerceptionTimings(
            deproject=t1 - t0, crop=t2 - t1, voxel=t3 - t2, outliers=t4 - t3, sampling=t5 - t4, total=t5 - t0
        )
        return PerceivedCloud(
            points=out,
            counts=counts,
            timings=timings,
            timestamp=float(timestamp),
            frame_number=int(frame_number),
        )


def perceive(
    frame: DepthFrame, T_task_camera: npt.ArrayLike, settings: PerceptionSettings | None = None
) -> PerceivedCloud:
    """One-shot ``Perception(settings, T_task_camera, cache_footprint=False).perceive(frame)``."""
    settings = settings if settings is not None else PerceptionSettings()
    return Perception(settings, T_task_camera, cache_footprint=False).perceive(frame)
