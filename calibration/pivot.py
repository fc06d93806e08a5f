"""Tool tip pivot calibration: the tip held on a fixed point while the flange pivots about it.

For every pose ``k``: ``R_k p_tip + t_k = p_pivot`` with ``p_tip`` the tip in the flange frame and
``p_pivot`` the fixed point in the base frame. Stacking ``[R_k, -I] [p_tip; p_pivot] = -t_k`` gives a linear
least-squares problem in 6 unknowns, solved by SVD. It is well posed only when the orientations vary about at
least two axes (:func:`~calibration.pose_set.orientation_spread`). The residual of pose ``k`` is
``|R_k p_tip + t_k - p_pivot|`` [m].
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from calibration.errors import CalibrationError, DegenerateData, TooFewPoses
from calibration.pose_set import orientation_spread, validate_poses
from calibration.residuals import ResidualBounds, Residuals
from calibration.transform import make_transform, validate_rotation

__all__ = ["PivotResult", "DEFAULT_PIVOT_BOUNDS", "fit_pivot"]

FloatArray = npt.NDArray[np.float64]

DEFAULT_PIVOT_BOUNDS = ResidualBounds(rms=0.5e-3, max=1.5e-3)
"""Per-pose residual bounds of a pivot fit [m] (robot repeatability ~0.1 mm plus tip slip)."""


@dataclass(frozen=True, eq=False)
class PivotResult:
    """Result of a pivot calibration.

    Attributes:
        tip_flange: tool tip in the flange frame [m], shape (3,) (the translation of ``T_flange_tcp``).
        pivot_base: the fixed point in the base frame [m], shape (3,).
        orientation_spread: :func:`~calibration.pose_set.orientation_spread` of the poses [-].
        residuals: per-pose residual norms [m].
        T_base_flange: the flange poses used [m], shape (K, 4, 4).
    """

    tip_flange: FloatArray
    pivot_base: FloatArray
    orientation_spread: float
    residuals: Residuals
    T_base_flange: FloatArray

    def __post_init__(self) -> None:
        P = np.array(self.T_base_flange, dtype=np.float64)
        if P.ndim != 3 or P.shape[1:] != (4, 4) or P.shape[0] != self.residuals.per_point.size:
            raise CalibrationError(
                f"pivot result: T_base_flange {P.shape} must be (K, 4, 4), one pose per residual "
                f"({self.residuals.per_point.size})"
            )
        P.setflags(write=False)
        object.__setattr__(self, "T_base_flange", P)
        for name in ("tip_flange", "pivot_base"):
            a = np.array(getattr(self, name), dtype=np.float64)
            if a.shape != (3,) or not np.all(np.isfinite(a)):
                raise CalibrationError(f"pivot result: {name} must be finite with shape (3,), got {a}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    def T_flange_tcp(self, R_flange_tcp: Any = None) -> FloatArray:
        """``T_flange_tcp`` (4, 4) [m] with the fitted tip and the given tool orientation (3, 3) (identity if
        None: a pivot only observes the tip's position)."""
        R = np.eye(3) if R_flange_tcp is None else validate_rotation(R_flange_tcp, "R_flange_tcp")
        return make_transform(R, self.tip_flange)

    def data_arrays(self) -> dict[str, FloatArray]:
        """The poses and the fit as named arrays (for the ``.npz`` beside the calibration file)."""
        return {
            "tip_flange": np.asarray(self.tip_flange),
            "pivot_base": np.asarray(self.pivot_base),
            "errors": np.asarray(self.residuals.per_point),
            "T_base_flange": np.asarray(self.T_base_flange),
        }


def fit_pivot(
    T_base_flange: Any,
    *,
    min_poses: int = 8,
    min_orientation_spread: float = 0.1,
    bounds: ResidualBounds = DEFAULT_PIVOT_BOUNDS,
) -> PivotResult:
    """Pivot calibration from flange poses with the tip on one fixed point.

    Args:
        T_base_flange: flange poses [m], shape (K, 4, 4).
        min_poses: fewest poses accepted (>= 4).
        min_orientation_spread: fewest accepted :func:`~calibration.pose_set.orientation_spread` [-]
            (0.1 is about ±10° of tilt about two axes;
            the tip error grows like pose noise / (spread · sqrt(K))).
        bounds: the residual RMS and max must stay within these [m].

    Raises:
        TooFewPoses: fewer than ``min_poses`` poses.
        DegenerateData: orientations too alike, or all about one axis.
        ResidualTooLarge: residual RMS or max over ``bounds`` (the tip slipped, or the poses are wrong).
    """
    if min_poses < 4:
        raise CalibrationError(f"pivot: min_poses must be >= 4, got {min_poses}")
    P = validate_poses(T_base_flange)
    K = P.shape[0]
    if K < min_poses:
        raise TooFewPoses("pivot poses", K, min_poses)
    spread = orientation_spread(P)
    if spread < min_orientation_spread:
        raise DegenerateData(
            "orientation spread of the pivot poses",
            spread,
            min_orientation_spread,
            "pivot the tool about two different axes, further",
        )
    R = P[:, :3, :3]
    t = P[:, :3, 3]
    A = np.concatenate([R, np.broadcast_to(-np.eye(3), R.shape)], axis=2).reshape(3 * K, 6)
    x, *_ = np.linalg.lstsq(A, -t.reshape(-1), rcond=None)
    tip, pivot = x[:3].copy(), x[3:].copy()
    err = np.einsum("kij,j->ki", R, tip) + t - pivot
    residuals = Residuals.from_per_point(err)
    residuals.check(bounds, "pivot T_flange_tcp")
    return PivotResult(
        tip_flange=tip, pivot_base=pivot, orientation_spread=spread, residuals=residuals, T_base_flange=P
    )
