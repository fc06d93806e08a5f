"""Rigid point-set registration on correspondences, robust to outliers.

``register_points(source, target)`` finds ``T_target_source`` minimising ``sum |T p_source - p_target|^2``:

1. RANSAC over minimal 3-point samples (all triples when there are few points), scored by the number of
   correspondences within ``inlier_threshold``; the best set's Kabsch fit is the start.
2. IRLS with Huber weights on all correspondences (scale: ``inlier_threshold / 2``), a few rounds.
3. Inliers: residual below ``inlier_threshold``; a final (unweighted) Kabsch fit on the inliers.

Kabsch/Umeyama without scale: the weighted cross-covariance's SVD, with the reflection fix
``diag(1, 1, det)``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from calibration.errors import CalibrationError, DegenerateData, TooFewPoses
from calibration.residuals import Residuals
from calibration.transform import validate_transform

__all__ = ["RegistrationResult", "kabsch", "point_spread", "register_points"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class RegistrationResult:
    """A robust rigid registration.

    Attributes:
        T_target_source: maps source points to target points, shape (4, 4) [m].
        inliers: correspondences kept, shape (N,), bool.
        errors: residual norm ``|T p_source - p_target|`` of every correspondence (outliers too) [m], (N,).
        residuals: the inliers' residuals [m].
    """

    T_target_source: FloatArray
    inliers: BoolArray
    errors: FloatArray
    residuals: Residuals

    def __post_init__(self) -> None:
        T = validate_transform(self.T_target_source, "T_target_source")
        inl = np.array(self.inliers, dtype=bool)
        err = np.array(self.errors, dtype=np.float64)
        if inl.shape != err.shape or inl.ndim != 1:
            raise CalibrationError(
                f"registration: inliers {inl.shape} and errors {err.shape} must match (N,)"
            )
        for a in (T, inl, err):
            a.setflags(write=False)
        object.__setattr__(self, "T_target_source", T)
        object.__setattr__(self, "inliers", inl)
        object.__setattr__(self, "errors", err)


def _pair(source: Any, target: Any) -> tuple[FloatArray, FloatArray]:
    s = np.asarray(source, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    if s.ndim != 2 or s.shape[1] != 3 or s.shape != t.shape:
        raise CalibrationError(f"registration: source {s.shape} and target {t.shape} must both be (N, 3)")
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(t))):
        raise CalibrationError("registration: points must be finite")
    return s, t


def kabsch(source: Any, target: Any, weights: Any = None) -> FloatArray:
    """Least-squares rigid transform ``T_target_source`` (4, 4) from correspondences.

    Args:
        source: points in the source frame [m], shape (N, 3), N >= 3, not collinear.
        target: the same points in the target frame [m], shape (N, 3).
        weights: non-negative weights (N,) [-]; uniform when None.
    """
    s, t = _pair(source, target)
    w = np.ones(s.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape != (s.shape[0],) or not np.all(np.isfinite(w)) or np.any(w < 0) or float(w.sum()) <= 0:
        raise CalibrationError(f"kabsch: weights must be finite, >= 0, not all 0, shape ({s.shape[0]},)")
    w = w / w.sum()
    mu_s = w @ s
    mu_t = w @ t
    H = (s - mu_s).T @ ((t - mu_t) * w[:, None])
    U, _, Vt = np.linalg.svd(H)
    d = float(np.sign(np.linalg.det(Vt.T @ U.T))) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = mu_t - R @ mu_s
    return T


def point_spread(points: Any) -> FloatArray:
    """Singular values of the centred points divided by sqrt(N) (RMS extent per principal axis) [m], (3,).

    The second value near 0 means collinear points (rotation about the line unobservable).
    """
    p = np.asarray(points, dtype=np.float64)
    q = p - p.mean(axis=0)
    sv = np.linalg.svd(q, compute_uv=False) / math.sqrt(max(1, p.shape[0]))
    out = np.zeros(3)
    out[: sv.size] = sv
    return out


def _errors(T: FloatArray, s: FloatArray, t: FloatArray) -> FloatArray:
    return np.asarray(np.linalg.norm(s @ T[:3, :3].T + T[:3, 3] - t, axis=1), dtype=np.float64)


def register_points(
    source: Any,
    target: Any,
    *,
    inlier_threshold: float = 3e-3,
    min_inliers: int = 4,
    min_spread: float = 0.01,
    max_samples: int = 2000,
    irls_rounds: int = 10,
    seed: int | np.random.Generator = 0,
) -> RegistrationResult:
    """Robust rigid registration ``T_target_source`` from correspondences with outliers.

    Args:
        source: points in the source frame [m], shape (N, 3) (e.g. fiducial centres in the camera frame).
        target: the same points in the target frame [m], shape (N, 3) (e.g. in the base frame).
        inlier_threshold: largest residual of an inlier [m].
        min_inliers: fewest inliers accepted (>= 3).
        min_spread: the second principal RMS extent of the inlier points must reach this [m].
        max_samples: RANSAC samples cap (all triples are tried when there are fewer).
        irls_rounds: Huber IRLS rounds.
        seed: seed or generator for RANSAC sampling.

    Raises:
        TooFewPoses: fewer correspondences or inliers than ``min_inliers``.
        DegenerateData: the inliers are (nearly) collinear.
    """
    s, t = _pair(source, target)
    n = s.shape[0]
    if min_inliers < 3:
        raise CalibrationError(f"registration: min_inliers must be >= 3, got {min_inliers}")
    if not (math.isfinite(inlier_threshold) and inlier_threshold > 0):
        raise CalibrationError(
            f"registration: inlier_threshold must be finite and > 0 m, got {inlier_threshold}"
        )
    if n < min_inliers:
        raise TooFewPoses("registration correspondences", n, min_inliers)
    spread = float(point_spread(s)[1])
    if spread < min_spread:
        raise DegenerateData(
            "second principal extent of the source points [m]",
            spread,
            min_spread,
            "spread the poses over a volume, not along a line",
        )
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)

    if math.comb(n, 3) <= max_samples:
        samples: Any = itertools.combinations(range(n), 3)
    else:
        samples = (tuple(rng.choice(n, size=3, replace=False)) for _ in range(max_samples))
    best_count, best_cost, best_T = -1, math.inf, np.eye(4)
    for idx in samples:
        sub = list(idx)
        if point_spread(s[sub])[1] < 1e-6:
            continue
        T = kabsch(s[sub], t[sub])
        e = _errors(T, s, t)
        count = int(np.count_nonzero(e < inlier_threshold))
        cost = float(np.sum(np.minimum(e, inlier_threshold) ** 2))
        if count > best_count or (count == best_count and cost < best_cost):
            best_count, best_cost, best_T = count, cost, T
    if best_count < 3:
        raise TooFewPoses(
            f"registration inliers (within {inlier_threshold * 1e3:.2f} mm)", max(best_count, 0), 3
        )

    T = kabsch(s[_errors(best_T, s, t) < inlier_threshold], t[_errors(best_T, s, t) < inlier_threshold])
    k = inlier_threshold / 2.0
    for _ in range(irls_rounds):
        e = _errors(T, s, t)
        w = np.where(e <= k, 1.0, k / np.maximum(e, 1e-15))
        w[e > 2.0 * inlier_threshold] = 0.0  # gross outliers do not pull at all
        if float(w.sum()) <= 0:
            break
        T_new = kabsch(s, t, w)
        step = float(np.max(np.abs(T_new - T)))
        T = T_new
        if step < 1e-12:
            break
    inl = _errors(T, s, t) < inlier_threshold
    count = int(np.count_nonzero(inl))
    if count < min_inliers:
        raise TooFewPoses(
            f"registration inliers (within {inlier_threshold * 1e3:.2f} mm)", count, min_inliers
        )
    spread = float(point_spread(s[inl])[1])
    if spread < min_spread:
        raise DegenerateData(
            "second principal extent of the registered points [m]",
            spread,
            min_spread,
            "spread the poses over a volume, not along a line",
        )
    T = kabsch(s[inl], t[inl])
    e = _errors(T, s, t)
    inl = e < inlier_threshold
    if int(np.count_nonzero(inl)) < min_inliers:
        raise TooFewPoses("registration inliers after the final fit", int(np.count_nonzero(inl)), min_inliers)
    return RegistrationResult(
        T_target_source=T, inliers=inl, errors=e, residuals=Residuals.from_per_point(e[inl])
    )
