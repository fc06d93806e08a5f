"""Perception settings: the numbers that turn a depth frame into the models' 256-point cloud.

A model stack's manifest carries them (``to_dict`` / ``from_dict``) so the runtime processes clouds exactly as
the training data was processed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from runtime.perception._validate import as_float, as_int, check_keys
from runtime.perception.crop import CropBox
from runtime.perception.errors import InvalidPerceptionSettings
from runtime.perception.outliers import (
    GridOutlierFilter,
    OutlierFilter,
    RadiusOutlierFilter,
    StatisticalOutlierFilter,
    outlier_filter_from_dict,
    outlier_filter_to_dict,
)

__all__ = ["PerceptionSettings", "DEFAULT_CROP"]

DEFAULT_CROP = CropBox(min=(-0.12, -0.57, 0.027), max=(0.12, -0.33, 0.15))
"""Mock cell: the 20 × 20 cm tissue centred at (0, −0.45) plus 2 cm, from 2 mm above the table (0.025) up.

Tried in session 5: the near part only (y from −0.49), so the 256 points sit denser around the attachment
rectangle. A linear probe of the cloud's height map located the attachment better (within 5 mm 0.895 →
0.95, y error RMS 2.87 → 2.34 mm; 2,000 training / 200 held-out scenes), and a whole stack retrained on it
had its reward peak within 5 mm of the attachment in 0.87 of the eval scenes (session-4 stack 0.83). But planning
did not follow: eval 0.83 (0.83), and 78/100 in the sim-cell benchmark (87/100), whose
frames carry per-seed calibration error — a crop face that cuts through the lifted tissue turns a small
pose error into a different set of points. Not used: the crop's faces stay off the tissue. What did give
the points more to say (session 6) is the sampling grid (``PerceptionSettings.sampling_grid``)."""

_MAX_DEPTH_M = 10.0
_MAX_VOXEL_M = 0.05
_MAX_POINTS = 1 << 16
_KEYS = ("crop", "depth_range", "voxel_size", "outliers", "sampling_grid", "n_points", "min_points")


@dataclass(frozen=True)
class PerceptionSettings:
    """How a depth frame becomes ``n_points`` points in the task frame.

    Attributes:
        crop: task-frame box that is kept [m].
        depth_range: (min, max) planar depth kept [m], 0 < min < max <= 10 (D405: 0.07 to 0.5 is its good
            range).
        voxel_size: edge of the pre-downsample voxel grid [m] in (0, 0.05], anchored at ``crop.min``; None
            skips the pre-downsample.
        outliers: grid, statistical or radius outlier filter, or None for none.
        sampling_grid: edge of the grid [m] in (0, 0.05] (anchored at ``crop.min``, no finer than
            ``voxel_size``) whose cell centroids farthest-point sampling chooses among, after the outlier
            filter; None samples the filtered points themselves. Default 14 mm (≈ 320–340 cells on the
            nominal tissue): each of the 256 points is then the mean of ≈ 50 surface points, so the cloud is a
            near-regular, denoised height field. Measured in session 6 with a kernel height-map ridge probe
            (4,000 training / 200 held-out scenes): the attachment's y error 1.94 → 1.27 mm RMS, x 1.48 →
            1.13 mm. Fewer than ``n_points`` cells is a ``TooFewPoints`` refusal at stage ``grid``.
        n_points: points in the output cloud (the models take 256), in [1, 65536].
        min_points: fewest points any stage may leave before sampling, >= n_points (and more than the outlier
            filter needs); fewer is a ``TooFewPoints`` refusal.
    """

    crop: CropBox = DEFAULT_CROP
    depth_range: tuple[float, float] = (0.07, 0.5)
    voxel_size: float | None = 0.002
    outliers: OutlierFilter | None = field(default_factory=GridOutlierFilter)
    sampling_grid: float | None = 0.014
    n_points: int = 256
    min_points: int = 512

    def __post_init__(self) -> None:
        if not isinstance(self.crop, CropBox):
            raise InvalidPerceptionSettings("crop", self.crop, "a CropBox")
        dr = self.depth_range
        if isinstance(dr, (str, bytes)) or not isinstance(dr, (tuple, list)) or len(dr) != 2:
            raise InvalidPerceptionSettings("depth_range", dr, "(min, max) [m]")
        d_min = as_float("depth_range[0]", dr[0], 0.0, _MAX_DEPTH_M, lo_open=True)
        d_max = as_float("depth_range[1]", dr[1], 0.0, _MAX_DEPTH_M, lo_open=True)
        if not d_min < d_max:
            raise InvalidPerceptionSettings("depth_range[1]", d_max, f"a depth > depth_range[0] = {d_min} m")
        object.__setattr__(self, "depth_range", (d_min, d_max))
        if self.voxel_size is not None:
            v = as_float("voxel_size", self.voxel_size, 0.0, _MAX_VOXEL_M, lo_open=True)
            object.__setattr__(self, "voxel_size", v)
        if self.outliers is not None and not isinstance(
            self.outliers, (GridOutlierFilter, StatisticalOutlierFilter, RadiusOutlierFilter)
        ):
            raise InvalidPerceptionSettings(
                "outliers",
                self.outliers,
                "GridOutlierFilter, StatisticalOutlierFilter, RadiusOutlierFilter or None",
            )
        if self.sampling_grid is not None:
            if self.voxel_size is None:
                g = as_float("sampling_grid", self.sampling_grid, 0.0, _MAX_VOXEL_M, lo_open=True)
            else:  # no finer than the pre-downsample (voxel_size)
                g = as_float("sampling_grid", self.sampling_grid, self.voxel_size, _MAX_VOXEL_M)
            object.__setattr__(self, "sampling_grid", g)
        as_int("n_points", self.n_points, 1, _MAX_POINTS)
        floor = self.n_points
        if self.outliers is not None:
            floor = max(floor, self.outliers.min_input_points)
        as_int("min_points", self.min_points, floor, 64 * _MAX_POINTS)

    def to_dict(self) -> dict[str, object]:
        """Plain JSON types; ``from_dict(to_dict(s)) == s``."""
        return {
            "crop": self.crop.to_dict(),
            "depth_range": list(self.depth_range),
            "voxel_size": self.voxel_size,
            "outliers": outlier_filter_to_dict(self.outliers),
            "sampling_grid": self.sampling_grid,
            "n_points": self.n_points,
            "min_points": self.min_points,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, object]) -> PerceptionSettings:
        """Settings from a manifest's ``perception`` mapping; every key required, unknown keys refused."""
        m = check_keys("perception", d, _KEYS)
        crop = m["crop"]
        outliers = m["outliers"]
        if not isinstance(crop, Mapping):
            raise InvalidPerceptionSettings("crop", crop, "a mapping with keys min, max")
        if not isinstance(outliers, Mapping):
            raise InvalidPerceptionSettings("outliers", outliers, "a mapping with a 'method' key")
        dr = m["depth_range"]
        if isinstance(dr, (str, bytes)) or not isinstance(dr, (list, tuple)):
            raise InvalidPerceptionSettings("depth_range", dr, "[min, max] [m]")
        return cls(
            crop=CropBox.from_dict(crop),
            depth_range=tuple(dr),  # validated in __post_init__
            voxel_size=m["voxel_size"],  # type: ignore[arg-type]
            outliers=outlier_filter_from_dict(outliers),
            sampling_grid=m["sampling_grid"],  # type: ignore[arg-type]
            n_points=m["n_points"],  # type: ignore[arg-type]
            min_points=m["min_points"],  # type: ignore[arg-type]
        )
