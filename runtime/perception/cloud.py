"""The result of perception: exactly ``n_points`` points in the task frame, with counts and timings."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from runtime.perception.errors import PerceptionError

__all__ = ["PerceptionCounts", "PerceptionTimings", "PerceivedCloud"]


@dataclass(frozen=True)
class PerceptionCounts:
    """How many points each stage left (each stage only removes points).

    Attributes:
        valid_pixels: pixels with a depth inside the depth range (whole image).
        in_crop: of those, points inside the task-frame crop box.
        after_voxel: voxel centroids (equals ``in_crop`` without a voxel pre-downsample).
        after_outliers: points kept by the outlier filter (equals ``after_voxel`` without one).
        after_grid: sampling-grid cell centroids (equals ``after_outliers`` without a sampling grid).
        sampled: points in the output cloud.
    """

    valid_pixels: int
    in_crop: int
    after_voxel: int
    after_outliers: int
    after_grid: int
    sampled: int

    def __post_init__(self) -> None:
        chain = (
            self.valid_pixels,
            self.in_crop,
            self.after_voxel,
            self.after_outliers,
            self.after_grid,
            self.sampled,
        )
        if any(c < 0 for c in chain) or any(b > a for a, b in zip(chain[:-1], chain[1:], strict=True)):
            raise PerceptionError(f"perception counts must be >= 0 and non-increasing, got {chain}")


@dataclass(frozen=True)
class PerceptionTimings:
    """Wall time of each stage [s] (``time.perf_counter``); ``total`` covers the whole call; ``sampling``
    covers the sampling grid and farthest-point sampling."""

    deproject: float
    crop: float
    voxel: float
    outliers: float
    sampling: float
    total: float

    def __post_init__(self) -> None:
        for name in ("deproject", "crop", "voxel", "outliers", "sampling", "total"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise PerceptionError(f"perception timing {name} must be finite and >= 0 s, got {v}")


@dataclass(frozen=True, eq=False)
class PerceivedCloud:
    """A cloud ready for the encoder.

    Attributes:
        points: shape (n_points, 3) float32 [m], task frame, read-only, in farthest-point selection order.
        counts: points left by each stage.
        timings: time spent per stage [s].
        timestamp: capture time of the source frame [s].
        frame_number: the source frame's counter.
    """

    points: npt.NDArray[np.float32]
    counts: PerceptionCounts
    timings: PerceptionTimings
    timestamp: float = 0.0
    frame_number: int = 0

    def __post_init__(self) -> None:
        p = self.points
        if p.dtype != np.float32 or p.ndim != 2 or p.shape[1] != 3:
            raise PerceptionError(f"perceived cloud: expected float32 (N, 3), got {p.dtype} {p.shape}")
        if p.shape[0] != self.counts.sampled:
            raise PerceptionError(f"perceived cloud: {p.shape[0]} points but counts.sampled = {self.counts.sampled}")
        if not np.isfinite(p).all():
            raise PerceptionError("perceived cloud: points must be finite")
        if p.flags.writeable:
            p = p.copy()
            p.setflags(write=False)
            object.__setattr__(self, "points", p)
