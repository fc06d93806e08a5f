"""Rigid transforms used by the executor: validation of ``T_a_b`` and mapping points between frames."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from runtime.executor.errors import ExecutorError

__all__ = ["check_transform", "transform_points", "transform_vectors"]

_ORTHO_TOL = 1e-6


def check_transform(T: npt.ArrayLike, name: str = "T") -> npt.NDArray[np.float64]:
    """Validate a homogeneous rigid transform ``T_a_b`` (maps frame-b coordinates to frame a).

    Args:
        T: shape (4, 4); rotation block orthonormal with det +1 (tolerance 1e-6), last row [0, 0, 0, 1],
            translation [m], all finite.
        name: used in the error message.

    Returns:
        A float64 copy, shape (4, 4).

    Raises:
        ExecutorError: naming the transform, the offending value and the rule.
    """
    Ta = np.array(T, dtype=np.float64)
    if Ta.shape != (4, 4):
        raise ExecutorError(f"{name} must have shape (4, 4), got {Ta.shape}")
    if not np.all(np.isfinite(Ta)):
        raise ExecutorError(f"{name} must be finite, got {Ta.tolist()}")
    if not np.allclose(Ta[3], [0.0, 0.0, 0.0, 1.0], atol=1e-12):
        raise ExecutorError(f"{name} last row must be [0, 0, 0, 1], got {Ta[3].tolist()}")
    R = Ta[:3, :3]
    ortho = float(np.max(np.abs(R.T @ R - np.eye(3))))
    det = float(np.linalg.det(R))
    if ortho > _ORTHO_TOL or abs(det - 1.0) > _ORTHO_TOL:
        raise ExecutorError(
            f"{name} rotation must be orthonormal with det +1 (tolerance {_ORTHO_TOL}), "
            f"got max |RᵀR − I| = {ortho:.3g}, det = {det:.6f}"
        )
    return Ta


def transform_points(
    T_a_b: npt.NDArray[np.float64], points_b: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """Map points from frame b to frame a: ``R p + t``.

    Args:
        T_a_b: rigid transform, shape (4, 4) (not re-validated here: see :func:`check_transform`).
        points_b: points in frame b [m], shape (3,) or (N, 3).

    Returns:
        Points in frame a [m], same shape as ``points_b``.
    """
    pb = np.asarray(points_b, dtype=np.float64)
    return pb @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def transform_vectors(
    T_a_b: npt.NDArray[np.float64], vectors_b: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """Rotate free vectors (velocities [m/s], accelerations [m/s²]) from frame b to frame a: ``R v``.

    Args:
        T_a_b: rigid transform, shape (4, 4).
        vectors_b: shape (3,) or (N, 3).

    Returns:
        Same shape as ``vectors_b``.
    """
    vb = np.asarray(vectors_b, dtype=np.float64)
    return vb @ T_a_b[:3, :3].T
