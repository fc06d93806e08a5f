"""Validated 4×4 rigid transforms: checks, compose/invert, rotation angles, (xyz, quaternion) conversion.

Convention: ``T_a_b`` maps frame-b coordinates to frame a, ``p_a = T_a_b @ [p_b, 1]``. Translations are in
metres [m], angles in radians [rad]. Quaternions are ``(x, y, z, w)`` (scipy's and ROS's order).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from calibration.errors import InvalidTransform

__all__ = [
    "ORTHONORMAL_TOL",
    "QUATERNION_NORM_TOL",
    "validate_rotation",
    "validate_transform",
    "make_transform",
    "compose",
    "invert",
    "transform_points",
    "rotation_angle",
    "nearest_rotation",
    "to_xyz_quat",
    "from_xyz_quat",
]

FloatArray = npt.NDArray[np.float64]

ORTHONORMAL_TOL = 1e-6
"""Largest accepted entry of ``|R^T R - I|`` and ``|det R - 1|`` [-]."""

QUATERNION_NORM_TOL = 1e-5
"""Largest accepted ``| |q| - 1 |`` of a stored quaternion [-] (the quaternion is then normalised)."""


def _as_float(a: Any, name: str) -> FloatArray:
    try:
        arr = np.array(a, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise InvalidTransform(name, f"not numeric ({e})", a) from e
    return arr


def validate_rotation(R: Any, name: str = "R", *, tol: float = ORTHONORMAL_TOL) -> FloatArray:
    """Check a rotation matrix and return it as a new float64 array.

    Args:
        R: rotation, shape (3, 3) [-].
        name: the matrix's name in error messages.
        tol: tolerance on ``R^T R - I`` and ``det R - 1`` [-].

    Raises:
        InvalidTransform: wrong shape, non-finite entries, not orthonormal, or a reflection (det -1).
    """
    Ra = _as_float(R, name)
    if Ra.shape != (3, 3):
        raise InvalidTransform(name, f"expected shape (3, 3), got {Ra.shape}", R)
    if not np.all(np.isfinite(Ra)):
        raise InvalidTransform(name, "has non-finite entries", R)
    err = float(np.max(np.abs(Ra.T @ Ra - np.eye(3))))
    if err > tol:
        raise InvalidTransform(name, f"rotation not orthonormal: max |R^T R - I| = {err:.3g} > {tol:.3g}", R)
    det = float(np.linalg.det(Ra))
    if abs(det - 1.0) > tol:
        raise InvalidTransform(name, f"rotation determinant {det:.9g}, must be +1 (within {tol:.3g})", R)
    return Ra


def validate_transform(T: Any, name: str = "T", *, tol: float = ORTHONORMAL_TOL) -> FloatArray:
    """Check a rigid transform and return it as a new float64 array.

    Args:
        T: homogeneous transform, shape (4, 4); translation [m].
        name: the matrix's name in error messages (e.g. ``"T_base_camera"``).
        tol: tolerance on the rotation block and the bottom row [-].

    Raises:
        InvalidTransform: wrong shape, non-finite entries, bottom row not ``[0, 0, 0, 1]``, rotation block not
            orthonormal or a reflection.
    """
    Ta = _as_float(T, name)
    if Ta.shape != (4, 4):
        raise InvalidTransform(name, f"expected shape (4, 4), got {Ta.shape}", T)
    if not np.all(np.isfinite(Ta)):
        raise InvalidTransform(name, "has non-finite entries", T)
    bottom = Ta[3]
    if float(np.max(np.abs(bottom - np.array([0.0, 0.0, 0.0, 1.0])))) > tol:
        raise InvalidTransform(name, f"bottom row must be [0, 0, 0, 1], got {bottom.tolist()}", T)
    validate_rotation(Ta[:3, :3], f"{name} rotation block", tol=tol)
    Ta[3] = (0.0, 0.0, 0.0, 1.0)
    return Ta


def make_transform(R: Any, t: Any) -> FloatArray:
    """Build ``T`` from a rotation (3, 3) and a translation (3,) [m]; shape (4, 4). Validates ``R``."""
    Ra = validate_rotation(R)
    ta = _as_float(t, "t")
    if ta.shape != (3,) or not np.all(np.isfinite(ta)):
        raise InvalidTransform("t", f"translation must be finite with shape (3,), got {ta.shape}", t)
    T = np.eye(4)
    T[:3, :3] = Ra
    T[:3, 3] = ta
    return T


def compose(*Ts: Any) -> FloatArray:
    """Product ``T_0 @ T_1 @ ...`` of validated transforms, shape (4, 4); identity for no argument."""
    out = np.eye(4)
    for i, T in enumerate(Ts):
        out = out @ validate_transform(T, f"transform {i}")
    return out


def invert(T: Any) -> FloatArray:
    """Inverse of a rigid transform (``T_b_a`` from ``T_a_b``), shape (4, 4), exact (no general inverse)."""
    Ta = validate_transform(T)
    R = Ta[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ Ta[:3, 3]
    return out


def transform_points(T: Any, points: Any) -> FloatArray:
    """Map points through ``T``: ``p_a = R p_b + t``.

    Args:
        T: ``T_a_b``, shape (4, 4).
        points: points in frame b [m], shape (N, 3) or (3,).

    Returns:
        Points in frame a [m], same shape as ``points``.
    """
    Ta = validate_transform(T)
    p = _as_float(points, "points")
    if p.shape[-1:] != (3,) or p.ndim > 2:
        raise InvalidTransform("points", f"expected shape (N, 3) or (3,), got {p.shape}", None)
    return np.asarray(p @ Ta[:3, :3].T + Ta[:3, 3], dtype=np.float64)


def _rot_block(M: Any, name: str) -> FloatArray:
    a = _as_float(M, name)
    if a.shape == (4, 4):
        return validate_transform(a, name)[:3, :3]
    return validate_rotation(a, name)


def rotation_angle(R_a: Any, R_b: Any) -> float:
    """Angle of the relative rotation ``R_a^T R_b`` [rad], in [0, pi].

    Args:
        R_a, R_b: rotations, shape (3, 3), or transforms, shape (4, 4) (their rotation blocks are used).
    """
    Ra = _rot_block(R_a, "R_a")
    Rb = _rot_block(R_b, "R_b")
    return float(Rotation.from_matrix(Ra.T @ Rb).magnitude())


def nearest_rotation(M: Any) -> FloatArray:
    """The rotation closest to ``M`` in the Frobenius norm (SVD projection onto SO(3)), shape (3, 3).

    Args:
        M: any finite matrix, shape (3, 3).
    """
    Ma = _as_float(M, "M")
    if Ma.shape != (3, 3) or not np.all(np.isfinite(Ma)):
        raise InvalidTransform("M", f"expected a finite (3, 3) matrix, got shape {Ma.shape}", M)
    U, _, Vt = np.linalg.svd(Ma)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt))) or 1.0])
    return np.asarray(U @ D @ Vt, dtype=np.float64)


def to_xyz_quat(T: Any) -> tuple[FloatArray, FloatArray]:
    """Split ``T`` (4, 4) into ``xyz`` (3,) [m] and a unit quaternion ``(x, y, z, w)`` (4,) with w >= 0."""
    Ta = validate_transform(T)
    q = Rotation.from_matrix(Ta[:3, :3]).as_quat()
    if q[3] < 0:
        q = -q
    return Ta[:3, 3].copy(), np.asarray(q, dtype=np.float64)


def from_xyz_quat(xyz: Any, quat_xyzw: Any, *, tol: float = QUATERNION_NORM_TOL) -> FloatArray:
    """Build ``T`` (4, 4) from a translation (3,) [m] and a quaternion ``(x, y, z, w)`` (4,).

    The quaternion must have unit norm within ``tol``; it is then normalised exactly.

    Raises:
        InvalidTransform: wrong shapes, non-finite entries, or a quaternion norm off by more than ``tol``.
    """
    t = _as_float(xyz, "xyz")
    q = _as_float(quat_xyzw, "quat_xyzw")
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise InvalidTransform("xyz", f"must be finite with shape (3,), got {t.tolist()}", xyz)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise InvalidTransform("quat_xyzw", f"must be finite with shape (4,), got {q.tolist()}", quat_xyzw)
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > tol:
        raise InvalidTransform("quat_xyzw", f"quaternion norm {n:.9g} is not 1 (within {tol:.1g})", quat_xyzw)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q / n).as_matrix()
    T[:3, 3] = t
    return T
