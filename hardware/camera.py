"""Depth camera interface: a depth frame with its intrinsics and timestamp."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from hardware.device import Device
from hardware.errors import HardwareError

__all__ = ["CameraIntrinsics", "DepthFrame", "Camera"]


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of a depth stream, as ``rs.intrinsics`` reports them.

    Attributes:
        width, height: image size [px].
        fx, fy: focal lengths [px].
        ppx, ppy: principal point [px].
        model: distortion model name (``"brown_conrady"``, ``"none"``, ...).
        coeffs: the five distortion coefficients.
    """

    width: int
    height: int
    fx: float
    fy: float
    ppx: float
    ppy: float
    model: str = "none"
    coeffs: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise HardwareError(f"intrinsics: width/height must be > 0 px, got {self.width}x{self.height}")
        for name in ("fx", "fy"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise HardwareError(f"intrinsics: {name} must be finite and > 0 px, got {v}")
        for name, bound in (("ppx", self.width), ("ppy", self.height)):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v <= bound):
                raise HardwareError(f"intrinsics: {name} must lie in [0, {bound}] px, got {v}")
        if len(self.coeffs) != 5:
            raise HardwareError(f"intrinsics: coeffs must have 5 entries, got {len(self.coeffs)}")

    def matrix(self) -> npt.NDArray[np.float64]:
        """The 3×3 camera matrix K [px], shape (3, 3)."""
        return np.array([[self.fx, 0.0, self.ppx], [0.0, self.fy, self.ppy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class DepthFrame:
    """One depth image.

    Attributes:
        depth: raw depth units, shape (height, width), dtype uint16; 0 means no data.
        depth_scale: metres per depth unit [m] (D405: 1e-4).
        intrinsics: the stream's intrinsics at this resolution.
        timestamp: capture time [s] (device clock for live cameras, the recording's for playback).
        frame_number: the stream's frame counter.
        serial: the camera's serial number.
    """

    depth: npt.NDArray[np.uint16]
    depth_scale: float
    intrinsics: CameraIntrinsics
    timestamp: float
    frame_number: int = 0
    serial: str = ""
    meta: dict[str, float] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if self.depth.dtype != np.uint16 or self.depth.ndim != 2:
            raise HardwareError(
                f"depth frame: expected a 2-D uint16 image, got dtype {self.depth.dtype} ndim {self.depth.ndim}"
            )
        expected = (self.intrinsics.height, self.intrinsics.width)
        if self.depth.shape != expected:
            raise HardwareError(f"depth frame: shape {self.depth.shape} does not match intrinsics {expected}")
        if not (math.isfinite(self.depth_scale) and 0 < self.depth_scale < 1):
            raise HardwareError(f"depth frame: depth_scale must be in (0, 1) m/unit, got {self.depth_scale}")
        if not math.isfinite(self.timestamp):
            raise HardwareError(f"depth frame: timestamp must be finite, got {self.timestamp}")

    def depth_m(self) -> npt.NDArray[np.float32]:
        """Depth in metres [m], shape (height, width); 0 where there is no data."""
        return self.depth.astype(np.float32) * np.float32(self.depth_scale)


@runtime_checkable
class Camera(Device, Protocol):
    """A depth camera (a RealSense D405, a recording of one, or the virtual D405)."""

    @property
    def serial(self) -> str: ...

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Intrinsics of the depth stream, read from the stream (valid once connected)."""
        ...

    @property
    def depth_scale(self) -> float:
        """Metres per depth unit [m], read from the device (valid once connected)."""
        ...

    def read(self, timeout_s: float = 1.0) -> DepthFrame:
        """Block until the next post-processed depth frame; raise ``DeviceTimeoutError`` past ``timeout_s``."""
        ...
