"""Root exception of the ``calibration`` package and its refusals.

Every error raised while loading, validating or fitting a calibration derives from :class:`CalibrationError`,
so the runtime can fail closed (no motion, cautery off) on any of them with a single ``except``. Each error
keeps the offending value and the bound it broke as attributes, and says so in its message.
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "CalibrationError",
    "InvalidTransform",
    "CalibrationMissing",
    "CalibrationMalformed",
    "CalibrationStale",
    "CalibrationMismatch",
    "ResidualTooLarge",
    "TooFewPoses",
    "DegenerateData",
    "FiducialNotFound",
]


class CalibrationError(Exception):
    """Root of every error of the ``calibration`` package."""


class InvalidTransform(CalibrationError):
    """A 4×4 matrix is not a finite rigid transform (shape, bottom row, orthonormality, determinant)."""

    def __init__(self, name: str, reason: str, value: object = None) -> None:
        self.name = name
        self.reason = reason
        self.value = value
        super().__init__(f"{name} is not a rigid transform: {reason}")


class CalibrationMissing(CalibrationError):
    """The calibration file (or the data it was fitted from) does not exist."""

    def __init__(self, path: Path, what: str = "calibration file") -> None:
        self.path = path
        self.what = what
        super().__init__(
            f"{what} {str(path)!r} does not exist; calibrate this cell: "
            f"cautery calibrate all --cell CELL --out {str(path)!r} (sim), or its steps one by one (real)"
        )


class CalibrationMalformed(CalibrationError):
    """The calibration file cannot be parsed or violates its schema; the message lists every bad field."""

    def __init__(self, path: Path | str, problems: list[str]) -> None:
        self.path = path
        self.problems = problems
        body = "\n".join(f"  {p}" for p in problems)
        super().__init__(f"malformed calibration file {str(path)!r}:\n{body}")


class CalibrationStale(CalibrationError):
    """A calibrated transform is older than the allowed validity (or dated after ``now``)."""

    def __init__(self, what: str, date: object, now: object, max_age: object, reason: str) -> None:
        self.what = what
        self.date = date
        self.now = now
        self.max_age = max_age
        super().__init__(f"{what}: calibrated {date}, now {now}, validity {max_age}: {reason}; recalibrate")


class CalibrationMismatch(CalibrationError):
    """The calibration belongs to another camera (serial), robot model, cell or resolution."""

    def __init__(self, field: str, expected: object, found: object, valid: object = None) -> None:
        self.field = field
        self.expected = expected
        self.found = found
        self.valid = valid
        extra = f" (the file holds: {valid})" if valid is not None else ""
        super().__init__(
            f"calibration is for {field} {found!r}, but this cell has {field} {expected!r}{extra}; "
            f"use this cell's calibration file or recalibrate"
        )


class ResidualTooLarge(CalibrationError):
    """A fit's residual (RMS or max) exceeds its bound [m]."""

    def __init__(self, what: str, statistic: str, value: float, bound: float) -> None:
        self.what = what
        self.statistic = statistic
        self.value = value
        self.bound = bound
        super().__init__(
            f"{what}: residual {statistic} {value * 1e3:.3f} mm exceeds its bound {bound * 1e3:.3f} mm"
        )


class TooFewPoses(CalibrationError):
    """Fewer poses (or points, or inlier poses) than a fit needs."""

    def __init__(self, what: str, count: int, minimum: int) -> None:
        self.what = what
        self.count = count
        self.minimum = minimum
        super().__init__(f"{what}: got {count}, need at least {minimum}")


class DegenerateData(CalibrationError):
    """The data do not constrain the fit (no orientation spread, collinear or coincident points)."""

    def __init__(self, what: str, value: float, bound: float, hint: str = "") -> None:
        self.what = what
        self.value = value
        self.bound = bound
        self.hint = hint
        tail = f"; {hint}" if hint else ""
        super().__init__(f"degenerate data: {what} is {value:.6g}, need at least {bound:.6g}{tail}")


class FiducialNotFound(CalibrationError):
    """The fiducial sphere was not found in a cloud; ``pose_index`` names the pose (None: no pose set)."""

    def __init__(self, reason: str, pose_index: int | None = None) -> None:
        self.reason = reason
        self.pose_index = pose_index
        where = f"in the cloud of pose {pose_index}" if pose_index is not None else "in the cloud"
        super().__init__(f"fiducial sphere not found {where}: {reason}")
