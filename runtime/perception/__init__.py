"""Perception: a D405 depth frame → exactly 256 points in the task frame, or a typed refusal.

Depth frame + intrinsics → points → ``T_task_camera`` → crop to the task volume → voxel pre-downsample →
outlier removal → deterministic farthest-point sampling. The models' training clouds go through this same
code.
"""

from runtime.perception.cloud import PerceivedCloud, PerceptionCounts, PerceptionTimings
from runtime.perception.crop import CropBox
from runtime.perception.deproject import (
    SUPPORTED_DISTORTION_MODELS,
    deproject,
    normalized_rays,
    raw_depth_limits,
    valid_depth_mask,
)
from runtime.perception.errors import (
    EmptyCrop,
    InvalidPerceptionSettings,
    InvalidTransform,
    NonFiniteInput,
    PerceptionError,
    TooFewPoints,
    UnsupportedDistortion,
)
from runtime.perception.farthest_point_sampling import farthest_point_sampling
from runtime.perception.footprint import CropFootprint, crop_footprint
from runtime.perception.outliers import (
    GridOutlierFilter,
    OutlierFilter,
    OutlierMethod,
    RadiusOutlierFilter,
    StatisticalOutlierFilter,
)
from runtime.perception.pipeline import Perception, perceive
from runtime.perception.settings import DEFAULT_CROP, PerceptionSettings
from runtime.perception.stage import PerceptionStage
from runtime.perception.transform import checked_rigid_transform
from runtime.perception.voxel import voxel_downsample

__all__ = [
    "CropBox",
    "CropFootprint",
    "DEFAULT_CROP",
    "EmptyCrop",
    "GridOutlierFilter",
    "InvalidPerceptionSettings",
    "InvalidTransform",
    "NonFiniteInput",
    "OutlierFilter",
    "OutlierMethod",
    "PerceivedCloud",
    "Perception",
    "PerceptionCounts",
    "PerceptionError",
    "PerceptionSettings",
    "PerceptionStage",
    "PerceptionTimings",
    "RadiusOutlierFilter",
    "SUPPORTED_DISTORTION_MODELS",
    "StatisticalOutlierFilter",
    "TooFewPoints",
    "UnsupportedDistortion",
    "checked_rigid_transform",
    "crop_footprint",
    "deproject",
    "farthest_point_sampling",
    "normalized_rays",
    "perceive",
    "raw_depth_limits",
    "valid_depth_mask",
    "voxel_downsample",
]
