"""Sets of flange poses: validation and how well their orientations constrain a fixed-point fit."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from calibration.errors import CalibrationError
from calibration.transform import validate_transform

__all__ = ["validate_poses", "orientation_spread"]

FloatArray = npt.NDArray[np.float64]


def validate_poses(poses: Any, name: str = "T_base_flange") -> FloatArray:
    """Check a stack of rigid transforms and return it as a new float64 array, shape (K, 4, 4) [m].

    Raises:
        CalibrationError: not shaped (K, 4, 4).
        InvalidTransform: a pose is not rigid; the message names its index.
    """
    try:
        P = np.array(poses, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise CalibrationError(f"{name}: not a numeric (K, 4, 4) array ({e})") from e
    if P.ndim != 3 or P.shape[1:] != (4, 4):
        raise CalibrationError(f"{name}: expected shape (K, 4, 4), got {P.shape}")
    for k in range(P.shape[0]):
        P[k] = validate_transform(P[k], f"{name}[{k}]")
    return P


def orientation_spread(rotations: Any) -> float:
    """How well the rotations constrain a point fixed in the moving frame and one fixed in the world [-].

    The smallest singular value of the stacked ``[R_k, -I]`` (3K × 6) divided by ``sqrt(K)``. It is 0 when
    the rotations are all equal or all about one axis (the offset along that axis is then unobservable) and
    grows roughly like the RMS tilt angle [rad] about the least-excited axis for small spreads.

    Args:
        rotations: shape (K, 3, 3), or poses (K, 4, 4) (rotation blocks used).
    """
    R = np.asarray(rotations, dtype=np.float64)
    if R.ndim != 3 or R.shape[1:] not in ((3, 3), (4, 4)):
        raise CalibrationError(f"orientation spread: expected (K, 3, 3) or (K, 4, 4), got {R.shape}")
    R = R[:, :3, :3]
    K = R.shape[0]
    if K == 0:
        return 0.0
    A = np.concatenate([R, np.broadcast_to(-np.eye(3), R.shape)], axis=2).reshape(3 * K, 6)
    sv = np.linalg.svd(A, compute_uv=False)
    return float(sv[-1] / math.sqrt(K))
