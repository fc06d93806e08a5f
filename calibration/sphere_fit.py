"""Robust sphere fit in a point cloud: the fiducial sphere of the hand–eye calibration.

Method: RANSAC (MSAC scoring) over minimal samples, then geometric least-squares refinement on the inliers,
re-selecting inliers until they settle.

- Known radius: a sample is 3 points; the centre lies on the normal of their circumcircle at
  ``h = sqrt(r^2 - rho^2)`` on either side (both candidates are scored).
- Unknown radius: a sample is 4 points; algebraic fit ``|p|^2 = 2 c.p + (r^2 - |c|^2)`` (linear in ``c`` and
  ``r^2 - |c|^2``).
- Samples are drawn locally (the other points within ``2 r`` of a random first point) so that a small sphere
  in a large cluttered cloud is still sampled whole often.
- Refinement minimises ``sum (|p - c| - r)^2`` over the inliers (radius fixed when known). With a known radius
  a free-radius fit is also run on the final inliers and compared with the expected radius: a blob of clutter
  or a plane patch gives a wrong radius and is refused.

The fit refuses (:class:`~calibration.errors.FiducialNotFound`) when there are too few inliers, too small an
inlier fraction, or the fitted radius is off the expected one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

from calibration.errors import CalibrationError, FiducialNotFound
from calibration.residuals import Residuals

__all__ = ["SphereFit", "fit_sphere_algebraic", "fit_sphere"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class SphereFit:
    """A sphere found in a cloud.

    Attributes:
        center: sphere centre in the cloud's frame [m], shape (3,).
        radius: radius the centre was fitted with [m] (the known radius when one was given).
        free_radius: radius of the free-radius fit on the same inliers [m].
        inliers: which input points lie on the sphere, shape (N,), bool.
        residuals: ``| |p - c| - r |`` of the inliers [m].
    """

    center: FloatArray
    radius: float
    free_radius: float
    inliers: BoolArray
    residuals: Residuals

    def __post_init__(self) -> None:
        c = np.array(self.center, dtype=np.float64)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise CalibrationError(f"sphere fit: centre must be finite with shape (3,), got {c}")
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise CalibrationError(f"sphere fit: radius must be finite and > 0 m, got {self.radius}")
        inl = np.array(self.inliers, dtype=bool)
        c.setflags(write=False)
        inl.setflags(write=False)
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "inliers", inl)

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))


def _check_points(points: Any) -> FloatArray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise CalibrationError(f"sphere fit: points must have shape (N, 3), got {p.shape}")
    return p


def fit_sphere_algebraic(points: Any) -> tuple[FloatArray, float]:
    """Linear least-squares sphere through points (not robust; the RANSAC hypothesis and initial guess).

    Args:
        points: shape (N, 3), N >= 4, not coplanar [m].

    Returns:
        ``(center (3,) [m], radius [m])``.

    Raises:
        CalibrationError: the points are coplanar, coincident or fewer than 4.
    """
    p = _check_points(points)
    if p.shape[0] < 4:
        raise CalibrationError(f"sphere fit: need at least 4 points, got {p.shape[0]}")
    mu = p.mean(axis=0)
    q = p - mu  # centring improves conditioning
    A = np.hstack([2.0 * q, np.ones((q.shape[0], 1))])
    b = np.sum(q**2, axis=1)
    sol, _, rank, _ = np.linalg.lstsq(A, b, rcond=None)
    if rank < 4:
        raise CalibrationError("sphere fit: points are coplanar or coincident (rank-deficient algebraic fit)")
    c = sol[:3]
    r2 = float(sol[3] + c @ c)
    if not (math.isfinite(r2) and r2 > 0):
        raise CalibrationError(f"sphere fit: algebraic fit gave r^2 = {r2}")
    return c + mu, math.sqrt(r2)


def _centers_known_radius(s: FloatArray, r: float) -> list[FloatArray]:
    """Both centres of radius-``r`` spheres through the 3 points ``s`` (3, 3) [m]; empty if none exists."""
    a, b, c = s
    ab, ac = b - a, c - a
    n = np.cross(ab, ac)
    nn = float(n @ n)
    if nn < 1e-18:
        return []
    # circumcentre of the triangle
    cc = a + (np.cross(n, ab) * float(ac @ ac) + np.cross(ac, n) * float(ab @ ab)) / (2.0 * nn)
    rho2 = float((cc - a) @ (cc - a))
    h2 = r * r - rho2
    if h2 < 0:
        return []
    off = n / math.sqrt(nn) * math.sqrt(h2)
    return [cc + off, cc - off]


def _refine(
    p: FloatArray, c0: FloatArray, r0: float, fixed_radius: bool, scale: float
) -> tuple[FloatArray, float]:
    """Geometric fit: minimise ``sum rho((|p - c| - r)^2)`` (soft-L1, ``scale`` [m]) from ``(c0, r0)``."""

    def fun(x: FloatArray) -> FloatArray:
        r = r0 if fixed_radius else x[3]
        return np.asarray(np.linalg.norm(p - x[:3], axis=1) - r, dtype=np.float64)

    def jac(x: FloatArray) -> FloatArray:
        d = x[:3] - p
        n = np.linalg.norm(d, axis=1, keepdims=True)
        J = d / np.maximum(n, 1e-12)
        if fixed_radius:
            return np.asarray(J, dtype=np.float64)
        return np.hstack([J, -np.ones((p.shape[0], 1))])

    x0 = c0.copy() if fixed_radius else np.append(c0, r0)
    res = least_squares(fun, x0, jac=jac, loss="soft_l1", f_scale=scale, method="trf", x_scale="jac")
    x = np.asarray(res.x, dtype=np.float64)
    return x[:3].copy(), (r0 if fixed_radius else float(x[3]))


def fit_sphere(
    points: Any,
    *,
    radius: float | None = None,
    radius_tolerance: float | None = None,
    radius_bounds: tuple[float, float] = (1e-3, 0.2),
    inlier_threshold: float = 1.5e-3,
    min_inliers: int = 50,
    min_inlier_fraction: float = 0.0,
    max_iterations: int = 400,
    confidence: float = 0.999,
    seed: int | np.random.Generator = 0,
) -> SphereFit:
    """Find one sphere in a cloud, robust to outliers and clutter.

    Args:
        points: the cloud [m], shape (N, 3); non-finite points are ignored.
        radius: known sphere radius [m]; ``None`` fits it.
        radius_tolerance: with a known radius, the largest accepted ``|free radius - radius|`` [m]; default
            ``max(1 mm, 10 % of radius)``.
        radius_bounds: accepted radius range [m] when the radius is unknown.
        inlier_threshold: a point is an inlier when ``| |p - c| - r |`` is below this [m] (use about 3x the
            depth noise).
        min_inliers: fewest inliers accepted.
        min_inlier_fraction: fewest inliers accepted as a fraction of the finite points [-].
        max_iterations: RANSAC iterations cap (the count adapts to the inlier ratio found).
        confidence: RANSAC probability of drawing at least one all-inlier sample [-].
        seed: seed or generator for the sampling (deterministic by default).

    Returns:
        The :class:`SphereFit`.

    Raises:
        FiducialNotFound: too few (finite) points or inliers, inlier fraction too small, or radius off.
        CalibrationError: invalid arguments.
    """
    p_all = _check_points(points)
    if radius is not None and not (math.isfinite(radius) and radius > 0):
        raise CalibrationError(f"sphere fit: radius must be finite and > 0 m, got {radius}")
    if not (math.isfinite(inlier_threshold) and inlier_threshold > 0):
        raise CalibrationError(
            f"sphere fit: inlier_threshold must be finite and > 0 m, got {inlier_threshold}"
        )
    if min_inliers < 4:
        raise CalibrationError(f"sphere fit: min_inliers must be >= 4, got {min_inliers}")
    if not 0.0 <= min_inlier_fraction <= 1.0:
        raise CalibrationError(
            f"sphere fit: min_inlier_fraction must be in [0, 1], got {min_inlier_fraction}"
        )
    if not 0.0 < confidence < 1.0:
        raise CalibrationError(f"sphere fit: confidence must be in (0, 1), got {confidence}")
    lo, hi = radius_bounds
    if not (0 < lo < hi):
        raise CalibrationError(f"sphere fit: radius_bounds must satisfy 0 < min < max, got {radius_bounds}")
    tol = 0.0
    if radius is not None:
        tol = radius_tolerance if radius_tolerance is not None else max(1e-3, 0.1 * radius)
        if not (math.isfinite(tol) and tol > 0):
            raise CalibrationError(f"sphere fit: radius_tolerance must be finite and > 0 m, got {tol}")

    finite = np.all(np.isfinite(p_all), axis=1)
    p = p_all[finite]
    n = p.shape[0]
    if n < min_inliers:
        raise FiducialNotFound(f"only {n} finite points in the cloud, need at least {min_inliers}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    tree = cKDTree(p)
    thr2 = inlier_threshold**2
    sample_size = 3 if radius is not None else 4

    def score(c: FloatArray, r: float) -> tuple[float, int]:
        d = np.linalg.norm(p - c, axis=1) - r
        d2 = d * d
        inl = d2 < thr2
        return float(np.sum(np.minimum(d2, thr2))), int(np.count_nonzero(inl))

    best_cost = math.inf
    best: tuple[FloatArray, float] | None = None
    best_count = 0
    iterations = max_iterations
    it = 0
    while it < iterations:
        it += 1
        i0 = int(rng.integers(n))
        if radius is not None:
            neigh = tree.query_ball_point(p[i0], 2.0 * radius)
        else:
            neigh = tree.query_ball_point(p[i0], 2.0 * hi) if n > 2000 else list(range(n))
        neigh = [j for j in neigh if j != i0]
        if len(neigh) < sample_size - 1:
            continue
        others = rng.choice(len(neigh), size=sample_size - 1, replace=False)
        s = p[[i0, *[neigh[k] for k in others]]]
        hyps: list[tuple[FloatArray, float]] = []
        if radius is not None:
            hyps = [(c, radius) for c in _centers_known_radius(s, radius)]
        else:
            try:
                c, r = fit_sphere_algebraic(s)
            except CalibrationError:
                continue
            if lo <= r <= hi:
                hyps = [(c, r)]
        for c, r in hyps:
            cost, count = score(c, r)
            if cost < best_cost:
                best_cost, best, best_count = cost, (c, r), count
                w = best_count / n
                if w > 0:
                    denom = math.log(max(1e-12, 1.0 - w**sample_size))
                    need = math.ceil(math.log(1.0 - confidence) / denom) if denom < 0 else 0
                    iterations = min(max_iterations, max(20, need))
    if best is None:
        raise FiducialNotFound(
            f"no sphere hypothesis fits the {n} points (radius {radius}, bounds {radius_bounds})"
        )

    c, r = best
    fixed = radius is not None
    inl = np.zeros(n, dtype=bool)
    for _ in range(5):
        d = np.abs(np.linalg.norm(p - c, axis=1) - r)
        new = d < inlier_threshold
        if int(np.count_nonzero(new)) < 4:
            break
        if np.array_equal(new, inl):
            break
        inl = new
        c, r = _refine(p[inl], c, r, fixed, scale=inlier_threshold / 3.0)
    d = np.abs(np.linalg.norm(p - c, axis=1) - r)
    inl = d < inlier_threshold
    count = int(np.count_nonzero(inl))
    if count < min_inliers:
        raise FiducialNotFound(
            f"{count} inlier points (within {inlier_threshold * 1e3:.2f} mm), need {min_inliers}"
        )
    frac = count / n
    if frac < min_inlier_fraction:
        raise FiducialNotFound(f"inlier fraction {frac:.3f} below the required {min_inlier_fraction:.3f}")
    if fixed:
        _, free_r = _refine(p[inl], c, r, fixed_radius=False, scale=inlier_threshold / 3.0)
        if abs(free_r - r) > tol:
            raise FiducialNotFound(
                f"fitted radius {free_r * 1e3:.2f} mm, expected {r * 1e3:.2f} ± {tol * 1e3:.2f} mm"
            )
    else:
        free_r = r
        if not lo <= r <= hi:
            raise FiducialNotFound(
                f"fitted radius {r * 1e3:.2f} mm outside [{lo * 1e3:.1f}, {hi * 1e3:.1f}] mm"
            )
    full = np.zeros(p_all.shape[0], dtype=bool)
    full[np.flatnonzero(finite)[inl]] = True
    return SphereFit(
        center=c,
        radius=float(r),
        free_radius=float(free_r),
        inliers=full,
        residuals=Residuals.from_per_point(d[inl]),
    )
