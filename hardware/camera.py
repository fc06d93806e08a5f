"""Depth camera interface: a depth frame with its intrinsics and timestamp."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from hardware.device import Device
from hardware.errors import HardwareError
from hardware.value_checks import integer, real, safe_repr

__all__ = ["CameraIntrinsics", "DepthFrame", "Camera"]


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of a depth stream, as ``rs.intrinsics`` reports them.

    Attributes:
        width, height: image size [px].
        fx, fy: focal lengths [px].
        ppx, ppy: principal point [px].
        model: distortion model name (``"brown_conrady"``, ``"none"``, ...).
        coeffs: the five distortion coefficients (numbers; stored as a tuple of floats).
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
        for name in ("width", "height"):
            object.__setattr__(self, name, integer(f"intrinsics: {name} [px]", getattr(self, name), low=1))
        for name in ("fx", "fy"):
            object.__setattr__(
                self, name, real(f"intrinsics: {name}", getattr(self, name), "px", low=0.0, low_open=True)
            )
        for name, bound in (("ppx", self.width), ("ppy", self.height)):
            object.__setattr__(self, name, real(f"intrinsics: {name}", getattr(self, name), "px", low=0.0, high=bound))
        if not isinstance(self.model, str):
            raise HardwareError(f"intrinsics: model must be a distortion model name (str), got {safe_repr(self.model)}")
        try:
            coeffs = tuple(self.coeffs)
        except TypeError as e:
            raise HardwareError(f"intrinsics: coeffs must be 5 numbers, got {safe_repr(self.coeffs)}") from e
        if len(coeffs) != 5:
            raise HardwareError(f"intrinsics: coeffs must have 5 entries, got {len(coeffs)}")
        # numbers; non-finite ones are left to the consumer to refuse (runtime.perception names them)
        c = tuple(real(f"intrinsics: coeffs[{i}]", x, "", finite=False) for i, x in enumerate(coeffs))
        object.__setattr__(self, "coeffs", (c[0], c[1], c[2], c[3], c[4]))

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
        if not isinstance(self.depth, np.ndarray):
            raise HardwareError(f"depth frame: depth must be a numpy uint16 image, got {type(self.depth).__name__}")
        if self.depth.dtype != np.uint16 or self.depth.ndim != 2:
            raise HardwareError(
                f"depth frame: expected a 2-D uint16 image, got dtype {self.depth.dtype} ndim {self.depth.ndim}"
            )
        if not isinstance(self.intrinsics, CameraIntrinsics):
            raise HardwareError(
                f"depth frame: intrinsics must be a CameraIntrinsics, got {type(self.intrinsics).__name__}"
            )
        expected = (self.intrinsics.height, self.intrinsics.width)
        if self.depth.shape != expected:
            raise HardwareError(f"depth frame: shape {self.depth.shape} does not match intrinsics {expected}")
        scale = real(
            "depth frame: depth_scale", self.depth_scale, "m/unit", low=0.0, high=1.0, low_open=True, high_open=True
        )
        object.__setattr__(self, "depth_scale", scale)
        object.__setattr__(self, "timestamp", real("depth frame: timestamp", self.timestamp, "s"))
        object.__setattr__(self, "frame_number", integer("depth frame: frame_number", self.frame_number, low=0))
        if not isinstance(self.serial, str):
            raise HardwareError(f"depth frame: serial must be a str, got {safe_repr(self.serial)}")
        if not isinstance(self.meta, dict) or not all(isinstance(k, str) for k in self.meta):
            raise HardwareError(f"depth frame: meta must be a dict with str keys, got {safe_repr(self.meta)}")
        for k, v in self.meta.items():
            real(f"depth frame: meta[{k!r}]", v, "", finite=False)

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
