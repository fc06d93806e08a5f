"""D405 post-processing and the frame processing every depth source shares (live, recorded, virtual).

The chain runs librealsense's own processing blocks in its documented order (FACTS §4)::

    decimation → threshold (min/max depth) → depth→disparity → spatial → temporal → disparity→depth
    → hole filling

(threshold is not in that list; it runs right after decimation, where librealsense's viewer puts it, so the
edge-preserving filters never smooth across out-of-range pixels). The disparity pair runs only when
``disparity`` is set. :class:`DepthFrameProcessor` = the chain + :func:`frame_to_depth_frame`, which reads the
intrinsics and the depth scale from the processed frame itself (decimation changes the intrinsics).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np
import pyrealsense2 as rs

from hardware.camera import CameraIntrinsics, DepthFrame
from hardware.errors import HardwareError
from hardware.value_checks import real

__all__ = [
    "DepthFilterSettings",
    "FilterStage",
    "DepthFilterChain",
    "DepthFrameProcessor",
    "frame_to_depth_frame",
    "intrinsics_from_rs",
]


class FilterStage(str, Enum):
    """One stage of the post-processing chain, in the order they run."""

    DECIMATION = "decimation"
    THRESHOLD = "threshold"
    DEPTH_TO_DISPARITY = "depth_to_disparity"
    SPATIAL = "spatial"
    TEMPORAL = "temporal"
    DISPARITY_TO_DEPTH = "disparity_to_depth"
    HOLE_FILLING = "hole_filling"


@dataclass(frozen=True)
class DepthFilterSettings:
    """D405 post-processing settings (mirror of ``runtime.cell_config.DepthFilterConfig``: names, bounds).

    Attributes:
        decimation: decimation magnitude [-], 1 (off) … 8.
        disparity: run the spatial/temporal filters in the disparity domain.
        spatial: edge-preserving spatial filter on/off.
        spatial_alpha: its smoothing alpha [-], 0.25 … 1.
        spatial_delta: its step-size threshold [depth or disparity units], 1 … 50.
        temporal: temporal filter on/off (stateful: the chain keeps its history).
        hole_filling: hole-filling filter on/off.
        min_depth, max_depth: threshold range [m]; depth outside becomes 0.
    """

    decimation: int = 1
    disparity: bool = False
    spatial: bool = True
    spatial_alpha: float = 0.5
    spatial_delta: int = 20
    temporal: bool = False
    hole_filling: bool = False
    min_depth: float = 0.07
    max_depth: float = 0.5

    def __post_init__(self) -> None:
        if (
            isinstance(self.decimation, bool)
            or not isinstance(self.decimation, int)
            or not 1 <= self.decimation <= 8
        ):
            raise HardwareError(
                f"depth filters: decimation must be an int in [1, 8], got {self.decimation!r}"
            )
        alpha = real("depth filters: spatial_alpha", self.spatial_alpha, "", low=0.25, high=1.0)
        object.__setattr__(self, "spatial_alpha", alpha)
        if (
            isinstance(self.spatial_delta, bool)
            or not isinstance(self.spatial_delta, int)
            or not (1 <= self.spatial_delta <= 50)
        ):
            raise HardwareError(
                f"depth filters: spatial_delta must be an int in [1, 50], got {self.spatial_delta!r}"
            )
        object.__setattr__(self, "min_depth", real("depth filters: min_depth", self.min_depth, "m", low=0.0, high=1.0))
        object.__setattr__(
            self, "max_depth", real("depth filters: max_depth", self.max_depth, "m", low=0.0, high=2.0, low_open=True)
        )
        for name in ("disparity", "spatial", "temporal", "hole_filling"):
            if not isinstance(getattr(self, name), bool):
                raise HardwareError(f"depth filters: {name} must be a bool, got {getattr(self, name)!r}")
        if self.min_depth >= self.max_depth:
            raise HardwareError(
                f"depth filters: min_depth {self.min_depth} m must be < max_depth {self.max_depth} m"
            )

    def stages(self) -> tuple[FilterStage, ...]:
        """The stages these settings run, in order."""
        out: list[FilterStage] = []
        if self.decimation > 1:
            out.append(FilterStage.DECIMATION)
        out.append(FilterStage.THRESHOLD)
        if self.disparity:
            out.append(FilterStage.DEPTH_TO_DISPARITY)
        if self.spatial:
            out.append(FilterStage.SPATIAL)
        if self.temporal:
            out.append(FilterStage.TEMPORAL)
        if self.disparity:
            out.append(FilterStage.DISPARITY_TO_DEPTH)
        if self.hole_filling:
            out.append(FilterStage.HOLE_FILLING)
        return tuple(out)


def _make_block(stage: FilterStage, s: DepthFilterSettings) -> Any:
    try:
        if stage is FilterStage.DECIMATION:
            block = rs.decimation_filter()
            block.set_option(rs.option.filter_magnitude, float(s.decimation))
            return block
        if stage is FilterStage.THRESHOLD:
            return rs.threshold_filter(float(s.min_depth), float(s.max_depth))
        if stage is FilterStage.DEPTH_TO_DISPARITY:
            return rs.disparity_transform(True)
        if stage is FilterStage.SPATIAL:
            block = rs.spatial_filter()
            block.set_option(rs.option.filter_smooth_alpha, float(s.spatial_alpha))
            block.set_option(rs.option.filter_smooth_delta, float(s.spatial_delta))
            return block
        if stage is FilterStage.TEMPORAL:
            return rs.temporal_filter()
        if stage is FilterStage.DISPARITY_TO_DEPTH:
            return rs.disparity_transform(False)
        return rs.hole_filling_filter()
    except RuntimeError as e:
        raise HardwareError(f"librealsense refused the {stage.value} filter settings {s}: {e}") from e


class DepthFilterChain:
    """The post-processing blocks for ``settings``, in order; stateful (temporal), one per stream."""

    def __init__(self, settings: DepthFilterSettings | None = None) -> None:
        self.settings = settings if settings is not None else DepthFilterSettings()
        self.stages: tuple[FilterStage, ...] = self.settings.stages()
        self._blocks: list[Any] = [_make_block(st, self.settings) for st in self.stages]

    def process(self, frame: Any) -> Any:
        """Run every block on an ``rs.frame`` holding Z16 depth; returns the processed ``rs.frame``."""
        out = frame
        for stage, block in zip(self.stages, self._blocks, strict=True):
            try:
                out = block.process(out)
            except RuntimeError as e:
                raise HardwareError(f"depth filter {stage.value} failed: {e}") from e
        return out


def intrinsics_from_rs(intr: Any) -> CameraIntrinsics:
    """:class:`CameraIntrinsics` of an ``rs.intrinsics`` [px], distortion model named as librealsense does."""
    model = getattr(intr.model, "name", str(intr.model))
    coeffs = tuple(float(c) for c in intr.coeffs)
    if len(coeffs) != 5:
        raise HardwareError(f"rs.intrinsics: expected 5 distortion coefficients, got {coeffs}")
    return CameraIntrinsics(
        width=int(intr.width),
        height=int(intr.height),
        fx=float(intr.fx),
        fy=float(intr.fy),
        ppx=float(intr.ppx),
        ppy=float(intr.ppy),
        model=str(model),
        coeffs=(coeffs[0], coeffs[1], coeffs[2], coeffs[3], coeffs[4]),
    )


def frame_to_depth_frame(rs_frame: Any, serial: str = "") -> DepthFrame:
    """Copy a processed librealsense Z16 depth frame into a :class:`DepthFrame`.

    Intrinsics come from the frame's own stream profile, the depth scale [m/unit] from ``get_units()``, the
    timestamp [s] from the frame's timestamp [ms]. The pixels are copied (librealsense recycles its buffers).
    """
    if not rs_frame or not rs_frame.is_depth_frame():
        raise HardwareError(f"expected a depth frame, got {rs_frame!r}")
    depth = rs_frame.as_depth_frame()
    profile = depth.get_profile()
    fmt = profile.format()
    if fmt != rs.format.z16:
        raise HardwareError(
            f"expected a Z16 depth frame after processing, got format {fmt} "
            "(is depth→disparity left unpaired?)"
        )
    intr = intrinsics_from_rs(profile.as_video_stream_profile().get_intrinsics())
    data = np.array(depth.get_data(), dtype=np.uint16, copy=True)
    if data.shape != (intr.height, intr.width):
        data = data.reshape(intr.height, intr.width)
    return DepthFrame(
        depth=data,
        depth_scale=float(depth.get_units()),
        intrinsics=intr,
        timestamp=float(depth.get_timestamp()) / 1000.0,
        frame_number=int(depth.get_frame_number()),
        serial=serial,
    )


class DepthFrameProcessor:
    """Filter chain + conversion: what every source (live D405, ``.db3`` playback, virtual D405) runs."""

    def __init__(self, settings: DepthFilterSettings | None = None, serial: str = "") -> None:
        self.chain = DepthFilterChain(settings)
        self.serial = serial

    def process(self, rs_frame: Any) -> DepthFrame:
        """Post-process one raw ``rs.depth_frame`` and convert it."""
        return frame_to_depth_frame(self.chain.process(rs_frame), self.serial)
