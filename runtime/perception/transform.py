"""Validation of the camera → task transform ``T_task_camera`` (a 4×4 rigid transform)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from runtime.perception.errors import InvalidTransform, NonFiniteInput

__all__ = ["checked_rigid_transform"]

_ORTHO_TOL = 1e-6
_ROW_TOL = 1e-9


def checked_rigid_transform(T: npt.ArrayLike, name: str = "T_task_camera") -> npt.NDArray[np.float64]:
    """``T`` as a read-only (4, 4) float64 rigid transform, or a refusal.

    Args:
        T: homogeneous transform, shape (4, 4), rotation block orthonormal with det +1 (tolerance 1e-6),
            bottom row (0, 0, 0, 1); translation [m].
        name: how refusals name the array.
    Raises:
        NonFiniteInput: NaN or infinite entries (how many).
        InvalidTransform: wrong shape, bottom row, non-orthonormal or reflecting rotation.
    """
    a = np.array(T, dtype=np.float64)
    if a.shape != (4, 4):
        raise InvalidTransform(name, "shape", a.shape, "(4, 4)")
    bad = int(np.count_nonzero(~np.isfinite(a)))
    if bad:
        raise NonFiniteInput(name, bad, 16)
    row_err = float(np.abs(a[3] - np.array([0.0, 0.0, 0.0, 1.0])).max())
    if row_err > _ROW_TOL:
        raise InvalidTransform(name, "bottom row |row − (0, 0, 0, 1)|max", row_err, f"<= {_ROW_TOL}")
    r = a[:3, :3]
    ortho_err = float(np.abs(r.T @ r - np.eye(3)).max())
    if ortho_err > _ORTHO_TOL:
        raise InvalidTransform(name, "rotation |RᵀR − I|max", ortho_err, f"<= {_ORTHO_TOL}")
    det = float(np.linalg.det(r))
    if abs(det - 1.0) > _ORTHO_TOL:
        raise InvalidTransform(name, "rotation determinant", det, f"1 ± {_ORTHO_TOL} (a proper rotation)")
    a.setflags(write=False)
    return a
