"""The stages of the perception pipeline, named in counts and refusals."""

from __future__ import annotations

from enum import Enum

__all__ = ["PerceptionStage"]


class PerceptionStage(str, Enum):
    """A stage of depth frame → 256 points, in pipeline order.

    Each stage only removes points, so the first stage whose count falls below the minimum is the one a
    refusal names.
    """

    DEPTH = "depth"
    """Pixels with a depth reading inside the depth range (after deprojection)."""
    CROP = "crop"
    """Points inside the task-frame crop box."""
    VOXEL = "voxel"
    """Voxel centroids after the optional pre-downsample."""
    OUTLIERS = "outliers"
    """Points kept by the outlier filter."""
    GRID = "grid"
    """Cell centroids of the optional sampling grid (what farthest-point sampling chooses among)."""
    SAMPLING = "sampling"
    """Distinct points available to farthest-point sampling."""
