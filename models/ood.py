"""The out-of-distribution metric: symmetric Chamfer distance between a cloud and its reconstruction.

Definition (the unit of ``manifest.ood.threshold``, m²)::

    chamfer(A, B) = mean_{a∈A} min_{b∈B} ‖a − b‖² + mean_{b∈B} min_{a∈A} ‖a − b‖²

This is the authors' ``ChamferLoss`` (cuttingTask/pointcloud_representation_learning/architecture.py) divided
by the number of points (they sum over points and over the batch), so it does not depend on the cloud size.
numpy only (runtime path).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from models.errors import ModelInputError

__all__ = ["chamfer_distance", "pairwise_squared_distances"]


def pairwise_squared_distances(a: npt.ArrayLike, b: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Squared Euclidean distances [m²] between rows of ``a`` shape (N, 3) and ``b`` shape (M, 3) → (N, M).

    Computed in float64 as ‖a‖² + ‖b‖² − 2 a·b, clipped at 0 against round-off.
    """
    x = np.asarray(a, dtype=np.float64)
    y = np.asarray(b, dtype=np.float64)
    for name, arr in (("a", x), ("b", y)):
        if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] == 0:
            raise ModelInputError(f"{name} must have shape (N>=1, 3), got {arr.shape}")
    d = (x * x).sum(1)[:, None] + (y * y).sum(1)[None, :] - 2.0 * (x @ y.T)
    out: npt.NDArray[np.float64] = np.maximum(d, 0.0)
    return out


def chamfer_distance(a: npt.ArrayLike, b: npt.ArrayLike) -> float:
    """Symmetric mean squared nearest-neighbour distance [m²] between clouds (N, 3) and (M, 3).

    NaN in either cloud gives NaN (which :meth:`models.manifest.OodSpec.is_out_of_distribution` treats as out
    of distribution: fail closed).
    """
    d = pairwise_squared_distances(a, b)
    return float(d.min(axis=1).mean() + d.min(axis=0).mean())
