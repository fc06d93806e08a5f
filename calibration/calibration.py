"""A cell's calibration as the runtime uses it: camera, ``T_base_camera``, ``T_flange_tcp``, ``T_base_task``.

Each transform keeps how it was obtained (method, date, residuals, bounds, the data it was fitted from).
:meth:`Calibration.check` is the runtime's refusal gate (serial, robot, residual bounds, validity); the file
format and :func:`~calibration.calibration_file.load_calibration` live in ``calibration_file.py``.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from datetime import datetime, timedelta
from enum import Enum
from pathlib import Path

import numpy as np
import numpy.typing as npt

from calibration.errors import CalibrationError, CalibrationMismatch, CalibrationStale
from calibration.residuals import ResidualBounds, Residuals
from calibration.transform import compose, invert, validate_transform

__all__ = [
    "TransformName",
    "CalibrationMethod",
    "DistortionModel",
    "ALLOWED_METHODS",
    "CLOCK_SKEW",
    "StreamIntrinsics",
    "CameraCalibration",
    "CalibratedTransform",
    "Calibration",
]

FloatArray = npt.NDArray[np.float64]

CLOCK_SKEW = timedelta(minutes=5)
"""How far in the future a calibration date may lie before it is refused (clock differences)."""

_SHA256 = re.compile(r"^[0-9a-f]{64}$")


class TransformName(str, Enum):
    """The three calibrated transforms (``T_a_b`` maps frame b to frame a)."""

    T_BASE_CAMERA = "T_base_camera"
    T_FLANGE_TCP = "T_flange_tcp"
    T_BASE_TASK = "T_base_task"


class CalibrationMethod(str, Enum):
    """How a transform was fitted."""

    SPHERE_REGISTRATION = "sphere_registration"
    """Hand–eye: sphere on the flange at a known offset, robust rigid registration."""
    SPHERE_JOINT_OFFSET = "sphere_joint_offset"
    """Hand–eye: sphere on the flange, offset solved jointly with the transform."""
    PIVOT = "pivot"
    """Tool tip: pivot about a fixed point, linear least squares."""
    TOUCHED_POINTS = "touched_points"
    """Task frame: origin, x axis and plane touched with the calibrated tip."""


ALLOWED_METHODS: dict[TransformName, frozenset[CalibrationMethod]] = {
    TransformName.T_BASE_CAMERA: frozenset(
        {CalibrationMethod.SPHERE_REGISTRATION, CalibrationMethod.SPHERE_JOINT_OFFSET}
    ),
    TransformName.T_FLANGE_TCP: frozenset({CalibrationMethod.PIVOT}),
    TransformName.T_BASE_TASK: frozenset({CalibrationMethod.TOUCHED_POINTS}),
}


class DistortionModel(str, Enum):
    """librealsense distortion models (``rs.distortion`` names)."""

    NONE = "none"
    BROWN_CONRADY = "brown_conrady"
    MODIFIED_BROWN_CONRADY = "modified_brown_conrady"
    INVERSE_BROWN_CONRADY = "inverse_brown_conrady"
    FTHETA = "ftheta"
    KANNALA_BRANDT4 = "kannala_brandt4"


@dataclass(frozen=True)
class StreamIntrinsics:
    """Intrinsics of the depth stream at one resolution, as read from the device.

    Attributes:
        width, height: image size [px].
        fx, fy: focal lengths [px]; ppx, ppy: principal point [px].
        model: distortion model; coeffs: its five coefficients.
    """

    width: int
    height: int
    fx: float
    fy: float
    ppx: float
    ppy: float
    model: DistortionModel = DistortionModel.NONE
    coeffs: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (0 < self.width <= 10_000 and 0 < self.height <= 10_000):
            raise CalibrationError(
                f"intrinsics: width/height must be in (0, 10000] px, got {self.width}x{self.height}"
            )
        for name in ("fx", "fy"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise CalibrationError(f"intrinsics: {name} must be finite and > 0 px, got {v}")
        for name, bound in (("ppx", self.width), ("ppy", self.height)):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v <= bound):
                raise CalibrationError(f"intrinsics: {name} must lie in [0, {bound}] px, got {v}")
        if not isinstance(self.model, DistortionModel):
            raise CalibrationError(f"intrinsics: model must be one of {[m.value for m in DistortionModel]}")
        if len(self.coeffs) != 5 or not all(math.isfinite(c) for c in self.coeffs):
            raise CalibrationError(f"intrinsics: coeffs must be 5 finite values, got {self.coeffs}")


@dataclass(frozen=True)
class CameraCalibration:
    """The camera the calibration belongs to.

    Attributes:
        serial: device serial number.
        depth_scale: metres per depth unit [m] (D405: 1e-4), read from the device.
        intrinsics: one entry per calibrated resolution (unique ``(width, height)``).
    """

    serial: str
    depth_scale: float
    intrinsics: tuple[StreamIntrinsics, ...]

    def __post_init__(self) -> None:
        if not self.serial:
            raise CalibrationError("camera: serial must not be empty")
        if not (math.isfinite(self.depth_scale) and 0 < self.depth_scale < 1):
            raise CalibrationError(f"camera: depth_scale must be in (0, 1) m/unit, got {self.depth_scale}")
        if not self.intrinsics:
            raise CalibrationError("camera: at least one resolution's intrinsics are needed")
        sizes = [(i.width, i.height) for i in self.intrinsics]
        if len(set(sizes)) != len(sizes):
            raise CalibrationError(f"camera: duplicate resolutions in intrinsics {sizes}")

    def for_resolution(self, width: int, height: int) -> StreamIntrinsics:
        """The intrinsics at ``width × height`` [px]; :class:`CalibrationMismatch` listing those held."""
        for i in self.intrinsics:
            if (i.width, i.height) == (width, height):
                return i
        held = [f"{i.width}x{i.height}" for i in self.intrinsics]
        raise CalibrationMismatch("resolution", f"{width}x{height}", ", ".join(held))


@dataclass(frozen=True)
class CalibratedTransform:
    """One calibrated transform with its provenance.

    Attributes:
        name: which transform.
        matrix: the transform, shape (4, 4) [m]; read-only.
        method: how it was fitted (must be allowed for ``name``, see :data:`ALLOWED_METHODS`).
        date: when it was fitted (timezone-aware).
        residuals: the fit's residuals [m]; bounds: the bounds they must stay within [m].
        data_path: the data it was fitted from (``.npz``); a relative path is relative to the calibration
            file.
        data_sha256: lowercase hex sha256 of that data file.
    """

    name: TransformName
    matrix: FloatArray
    method: CalibrationMethod
    date: datetime
    residuals: Residuals
    bounds: ResidualBounds
    data_path: Path
    data_sha256: str

    def __post_init__(self) -> None:
        T = validate_transform(self.matrix, self.name.value)
        T.setflags(write=False)
        object.__setattr__(self, "matrix", T)
        if self.method not in ALLOWED_METHODS[self.name]:
            raise CalibrationError(
                f"{self.name.value}: method {self.method.value!r} not allowed; valid: "
                f"{sorted(m.value for m in ALLOWED_METHODS[self.name])}"
            )
        if self.date.tzinfo is None or self.date.utcoffset() is None:
            raise CalibrationError(f"{self.name.value}: date {self.date.isoformat()} must be timezone-aware")
        if not _SHA256.match(self.data_sha256):
            raise CalibrationError(
                f"{self.name.value}: data_sha256 must be 64 lowercase hex digits, got {self.data_sha256!r}"
            )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CalibratedTransform):
            return NotImplemented
        return bool(np.array_equal(self.matrix, other.matrix)) and (
            self.name,
            self.method,
            self.date,
            self.residuals,
            self.bounds,
            self.data_path,
            self.data_sha256,
        ) == (
            other.name,
            other.method,
            other.date,
            other.residuals,
            other.bounds,
            other.data_path,
            other.data_sha256,
        )

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class Calibration:
    """A cell's calibration.

    Attributes:
        cell: the cell's name; robot_model: ``"med7"``, ``"med14"``, ...; camera: the camera it belongs to.
        T_base_camera, T_flange_tcp, T_base_task: the calibrated transforms.
    """

    cell: str
    robot_model: str
    camera: CameraCalibration
    T_base_camera: CalibratedTransform
    T_flange_tcp: CalibratedTransform
    T_base_task: CalibratedTransform

    def __post_init__(self) -> None:
        if not self.cell or not self.robot_model:
            raise CalibrationError(
                f"calibration: cell {self.cell!r} and robot_model {self.robot_model!r} must be set"
            )
        for name in TransformName:
            got = getattr(self, name.value)
            if got.name != name:
                raise CalibrationError(f"calibration: field {name.value} holds a {got.name.value} transform")

    def transforms(self) -> tuple[CalibratedTransform, CalibratedTransform, CalibratedTransform]:
        """The three transforms, in :class:`TransformName` order."""
        return (self.T_base_camera, self.T_flange_tcp, self.T_base_task)

    def T_task_camera(self) -> FloatArray:
        """Camera pose in the task frame, ``inv(T_base_task) @ T_base_camera``, shape (4, 4) [m]."""
        return compose(invert(self.T_base_task.matrix), self.T_base_camera.matrix)

    def check(
        self,
        *,
        expected_serial: str,
        expected_robot: str,
        now: datetime,
        max_age: timedelta,
        expected_cell: str | None = None,
        resolution: tuple[int, int] | None = None,
    ) -> None:
        """Refuse this calibration for a cell it does not fit, in this order.

        Raises:
            CalibrationMismatch: other camera serial, robot model, cell, or no intrinsics at ``resolution``.
            ResidualTooLarge: a transform's residual RMS or max exceeds its bounds.
            CalibrationStale: a transform is older than ``max_age`` or dated more than :data:`CLOCK_SKEW`
                after ``now``.
            CalibrationError: ``now`` not timezone-aware, ``max_age`` not positive.
        """
        if now.tzinfo is None or now.utcoffset() is None:
            raise CalibrationError(f"check: now {now.isoformat()} must be timezone-aware")
        if max_age <= timedelta(0):
            raise CalibrationError(f"check: max_age must be > 0, got {max_age}")
        if self.camera.serial != expected_serial:
            raise CalibrationMismatch("camera serial", expected_serial, self.camera.serial)
        if self.robot_model != expected_robot:
            raise CalibrationMismatch("robot model", expected_robot, self.robot_model)
        if expected_cell is not None and self.cell != expected_cell:
            raise CalibrationMismatch("cell", expected_cell, self.cell)
        if resolution is not None:
            self.camera.for_resolution(*resolution)
        for t in self.transforms():
            t.residuals.check(t.bounds, f"{t.name.value} ({t.method.value})")
        for t in self.transforms():
            age = now - t.date
            if age > max_age:
                raise CalibrationStale(
                    t.name.value,
                    t.date.isoformat(),
                    now.isoformat(),
                    max_age,
                    f"{age} old, older than its validity",
                )
            if -age > CLOCK_SKEW:
                raise CalibrationStale(
                    t.name.value,
                    t.date.isoformat(),
                    now.isoformat(),
                    max_age,
                    "dated in the future (wrong clock or wrong file)",
                )
