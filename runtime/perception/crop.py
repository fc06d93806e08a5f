"""The task-frame crop box: an axis-aligned box that keeps the tissue and cuts away the table and the rest."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from runtime.perception._validate import as_vec3, check_keys
from runtime.perception.errors import InvalidPerceptionSettings

__all__ = ["CropBox"]

_BOUND_M = 10.0
"""Largest coordinate a crop box may name [m] (a cell is a few metres at most)."""


@dataclass(frozen=True)
class CropBox:
    """Axis-aligned box in the task frame; a point is inside when ``min <= p <= max`` on every axis.

    Attributes:
        min: lower corner (x, y, z) [m], task frame.
        max: upper corner (x, y, z) [m], task frame; strictly above ``min`` on every axis.
    """

    min: tuple[float, float, float]
    max: tuple[float, float, float]

    def __post_init__(self) -> None:
        lo = as_vec3("crop.min", self.min, _BOUND_M)
        hi = as_vec3("crop.max", self.max, _BOUND_M)
        for axis, (a, b) in enumerate(zip(lo, hi, strict=True)):
            if not a < b:
                raise InvalidPerceptionSettings(f"crop.max[{axis}]", b, f"a number > crop.min[{axis}] = {a}")
        object.__setattr__(self, "min", lo)
        object.__setattr__(self, "max", hi)

    @property
    def extent(self) -> tuple[float, float, float]:
        """Edge lengths (x, y, z) [m]."""
        return (self.max[0] - self.min[0], self.max[1] - self.min[1], self.max[2] - self.min[2])

    def contains(
        self, x: npt.NDArray[np.floating], y: npt.NDArray[np.floating], z: npt.NDArray[np.floating]
    ) -> npt.NDArray[np.bool_]:
        """Inside mask of points given by coordinate arrays.

        Args:
            x, y, z: task-frame coordinates [m], each shape (N,), same dtype.
        Returns:
            shape (N,) bool, True where the point lies in the closed box.
        """
        dt = x.dtype
        lo = np.asarray(self.min, dtype=dt)
        hi = np.asarray(self.max, dtype=dt)
        m = x >= lo[0]
        m &= x <= hi[0]
        m &= y >= lo[1]
        m &= y <= hi[1]
        m &= z >= lo[2]
        m &= z <= hi[2]
        return np.asarray(m, dtype=bool)

    def contains_points(self, points: npt.NDArray[np.floating]) -> npt.NDArray[np.bool_]:
        """Inside mask of points, shape (N, 3) [m] task frame → shape (N,) bool."""
        return self.contains(points[:, 0], points[:, 1], points[:, 2])

    def to_dict(self) -> dict[str, list[float]]:
        """``{"min": [x, y, z], "max": [x, y, z]}`` [m], plain JSON types."""
        return {"min": list(self.min), "max": list(self.max)}

    @classmethod
    def from_dict(cls, d: Mapping[str, object]) -> CropBox:
        """Inverse of ``to_dict``; refuses missing or unknown keys."""
        m = check_keys("crop", d, ("min", "max"))
        return cls(min=m["min"], max=m["max"])  # type: ignore[arg-type]  # validated in __post_init__
