"""The affine map of an axis-aligned box onto [−1, 1]³: the input scaling of the end-effector positions (the
action box, :mod:`models.training.eef_norm`) and of the encoder's clouds (the perception crop box,
:mod:`models.training.cloud_norm`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch

from models.errors import ModelError

__all__ = ["BoxNorm"]


@dataclass(frozen=True, eq=False)
class BoxNorm:
    """The affine map of a box onto [−1, 1]³: per-axis centre and half-size, shape (3,) each [m]."""

    centre: npt.NDArray[np.float64]
    half: npt.NDArray[np.float64]

    def __post_init__(self) -> None:
        if self.centre.shape != (3,) or self.half.shape != (3,) or not np.all(self.half > 0.0):
            raise ModelError(
                f"BoxNorm needs centre (3,) and half-sizes (3,) > 0 m, got {self.centre!r}, {self.half!r}"
            )

    @classmethod
    def from_box(cls, box_min: npt.ArrayLike, box_max: npt.ArrayLike) -> BoxNorm:
        """The map of the box [box_min, box_max] (3,) [m] onto [−1, 1]³."""
        lo, hi = np.asarray(box_min, np.float64), np.asarray(box_max, np.float64)
        return cls((lo + hi) / 2.0, (hi - lo) / 2.0)

    def apply(self, eef: npt.ArrayLike) -> npt.NDArray[np.float32]:
        """Scaled positions, shape of ``eef`` (..., 3) [m] → (..., 3) dimensionless."""
        out: npt.NDArray[np.float32] = ((np.asarray(eef, np.float64) - self.centre) / self.half).astype(
            np.float32
        )
        return out

    def apply_torch(self, eef: torch.Tensor) -> torch.Tensor:
        """Torch form of :meth:`apply`: eef (..., 3) [m] → (..., 3), the dtype of ``eef``."""
        c = torch.as_tensor(self.centre, dtype=eef.dtype)
        h = torch.as_tensor(self.half, dtype=eef.dtype)
        return (eef - c) / h

    def to_dict(self) -> dict[str, list[float]]:
        return {"centre": self.centre.tolist(), "half": self.half.tolist()}
