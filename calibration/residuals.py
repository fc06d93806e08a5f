"""Residuals of a fit (per point, RMS, max) and the bounds they must stay within."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from calibration.errors import CalibrationError, ResidualTooLarge

__all__ = ["Residuals", "ResidualBounds"]


def _rms(a: npt.NDArray[np.float64]) -> float:
    """``sqrt(mean(a²))`` [m] of residuals ``a`` [m], shape (N,), N >= 1, scaled by the largest ``|a|`` so that
    a huge finite value (a hand-edited file) does not overflow to inf; non-finite ``a`` gives a non-finite
    result (refused by the caller)."""
    m = float(np.max(np.abs(a)))
    if m == 0.0 or not math.isfinite(m):
        return m
    return m * float(np.sqrt(np.mean(np.square(a / m))))

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ResidualBounds:
    """Largest accepted residual statistics of a fit.

    Attributes:
        rms: bound on the RMS residual [m], > 0.
        max: bound on the largest residual [m], >= ``rms``.
    """

    rms: float
    max: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rms) and self.rms > 0):
            raise CalibrationError(f"residual bound rms must be finite and > 0 m, got {self.rms}")
        if not (math.isfinite(self.max) and self.max >= self.rms):
            raise CalibrationError(
                f"residual bound max must be finite and >= rms ({self.rms} m), got {self.max}"
            )


@dataclass(frozen=True)
class Residuals:
    """Per-point residual norms of a fit and their summary.

    Attributes:
        per_point: residual norm of each point (or pose) used by the fit [m], shape (N,), N >= 1; read-only.
        rms: root mean square of ``per_point`` [m].
        max: largest entry of ``per_point`` [m].
    """

    per_point: FloatArray
    rms: float
    max: float

    def __post_init__(self) -> None:
        pp = np.array(self.per_point, dtype=np.float64).reshape(-1)
        if pp.size == 0 or not np.all(np.isfinite(pp)) or np.any(pp < 0):
            raise CalibrationError(
                f"residuals: per_point must be a non-empty array of finite values >= 0 m, got {pp[:8]}"
            )
        pp.setflags(write=False)
        object.__setattr__(self, "per_point", pp)
        rms = _rms(pp)
        mx = float(np.max(pp))
        # The summary must describe the points (a hand-edited file must not claim a smaller RMS).
        for name, given, true in (("rms", self.rms, rms), ("max", self.max, mx)):
            if not (math.isfinite(given) and abs(given - true) <= 1e-9 + 1e-6 * true):
                raise CalibrationError(
                    f"residuals: {name} {given} m does not match per_point ({true} m from {pp.size} points)"
                )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Residuals):
            return NotImplemented
        return bool(np.array_equal(self.per_point, other.per_point)) and (self.rms, self.max) == (
            other.rms,
            other.max,
        )

    __hash__ = None  # type: ignore[assignment]

    @classmethod
    def from_per_point(cls, per_point: Any) -> Residuals:
        """Summarise residual norms [m], shape (N,), or residual vectors [m], shape (N, 3) (their norms)."""
        a = np.asarray(per_point, dtype=np.float64)
        if a.ndim == 2:
            a = np.linalg.norm(a, axis=1)
        a = a.reshape(-1)
        if a.size == 0:
            raise CalibrationError("residuals: no points")
        return cls(per_point=a, rms=_rms(a), max=float(np.max(a)))

    def check(self, bounds: ResidualBounds, what: str) -> None:
        """Raise :class:`ResidualTooLarge` naming ``what`` if the RMS or the max exceeds ``bounds``."""
        if self.rms > bounds.rms:
            raise ResidualTooLarge(what, "rms", self.rms, bounds.rms)
        if self.max > bounds.max:
            raise ResidualTooLarge(what, "max", self.max, bounds.max)
