"""Eye-to-hand calibration from depth alone: a sphere on the flange, seen by the fixed camera in K poses.

Pipeline (:func:`fit_hand_eye`): for each pose ``k`` the sphere is found in the camera cloud
(:func:`~calibration.sphere_fit.fit_sphere`, known radius), giving its centre ``c_k`` in the camera frame. The
same centre in the base frame is ``T_base_flange_k @ o`` with ``o`` the sphere centre in the flange frame.

- ``o`` known (from the fixture's drawing): robust rigid registration of ``{c_k}`` onto
  ``{T_base_flange_k o}`` (:func:`~calibration.registration.register_points`) gives ``T_base_camera``.
- ``o`` unknown: a **joint least squares** over ``T_base_camera`` and ``o`` (not an AX = YB solver):
  ``R c_k + t - R_k o = t_k`` is linear in ``(R relaxed to any 3x3, t, o)`` (15 unknowns, 3 equations per
  pose); RANSAC over 6-pose samples solves it linearly, projects ``R`` onto SO(3) and re-solves ``t, o``; the
  best sample's inliers then seed a Gauss–Newton refinement (rotation vector, Huber loss) and a final plain
  least-squares fit on the inliers. This needs the flange orientations to vary about at least two axes
  (:func:`~calibration.pose_set.orientation_spread`).

The residual of pose ``k`` is ``|T_base_camera c_k - T_base_flange_k o|`` [m].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from calibration.errors import CalibrationError, DegenerateData, FiducialNotFound, TooFewPoses
from calibration.pose_set import orientation_spread, validate_poses
from calibration.registration import point_spread, register_points
from calibration.residuals import ResidualBounds, Residuals
from calibration.sphere_fit import SphereFit, fit_sphere
from calibration.transform import make_transform, nearest_rotation, validate_transform

__all__ = [
    "HandEyeMethod",
    "HandEyeResult",
    "DEFAULT_HANDEYE_BOUNDS",
    "solve_eye_to_hand",
    "fit_hand_eye",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

DEFAULT_HANDEYE_BOUNDS = ResidualBounds(rms=1.5e-3, max=4.0e-3)
"""Per-pose residual bounds of a hand–eye fit [m] (sphere centres ~0.1 mm, robot accuracy ~0.5 mm/axis)."""


class HandEyeMethod(str, Enum):
    """How ``T_base_camera`` was solved."""

    SPHERE_REGISTRATION = "sphere_registration"
    """Sphere offset on the flange known; robust rigid registration."""
    SPHERE_JOINT_OFFSET = "sphere_joint_offset"
    """Sphere offset unknown; joint least squares over the transform and the offset."""


@dataclass(frozen=True, eq=False)
class HandEyeResult:
    """Result of an eye-to-hand calibration.

    Attributes:
        T_base_camera: camera (depth optical) pose in the base frame, shape (4, 4) [m].
        fiducial_flange: sphere centre in the flange frame [m], shape (3,) (given, or estimated).
        method: how it was solved.
        centers_camera: sphere centre found in each pose's cloud [m], shape (K, 3).
        centers_base: the same centres from the arm, ``T_base_flange_k @ o`` [m], shape (K, 3).
        T_base_flange: the flange poses used [m], shape (K, 4, 4).
        inliers: poses kept by the robust fit, shape (K,), bool.
        errors: residual norm of every pose (outliers too) [m], shape (K,).
        residuals: the inlier poses' residuals [m].
        sphere_fits: the per-pose sphere fits (empty when solved from centres directly).
    """

    T_base_camera: FloatArray
    fiducial_flange: FloatArray
    method: HandEyeMethod
    centers_camera: FloatArray
    centers_base: FloatArray
    T_base_flange: FloatArray
    inliers: BoolArray
    errors: FloatArray
    residuals: Residuals
    sphere_fits: tuple[SphereFit, ...] = ()

    def __post_init__(self) -> None:
        T = validate_transform(self.T_base_camera, "T_base_camera")
        o = np.array(self.fiducial_flange, dtype=np.float64)
        cc = np.array(self.centers_camera, dtype=np.float64)
        cb = np.array(self.centers_base, dtype=np.float64)
        P = np.array(self.T_base_flange, dtype=np.float64)
        inl = np.array(self.inliers, dtype=bool)
        err = np.array(self.errors, dtype=np.float64)
        K = cc.shape[0] if cc.ndim == 2 else -1
        if (
            o.shape != (3,)
            or cc.shape != (K, 3)
            or cb.shape != (K, 3)
            or P.shape != (K, 4, 4)
            or inl.shape != (K,)
            or err.shape != (K,)
        ):
            raise CalibrationError(
                f"hand-eye result: inconsistent shapes o {o.shape}, centres {cc.shape}/{cb.shape}, "
                f"poses {P.shape}, "
                f"inliers {inl.shape}, errors {err.shape}"
            )
        for name, a in (
            ("T_base_camera", T),
            ("fiducial_flange", o),
            ("centers_camera", cc),
            ("centers_base", cb),
            ("T_base_flange", P),
            ("inliers", inl),
            ("errors", err),
        ):
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    def data_arrays(self, clouds_camera: Sequence[Any] = ()) -> dict[str, FloatArray]:
        """The inputs and the fit as named arrays (for the ``.npz`` beside the calibration file).

        Args:
            clouds_camera: the clouds fitted (K of them, each (N_k, 3) [m]), stored as ``cloud_<k>``, so the
                fit can be re-run from the file's data.
        """
        out: dict[str, Any] = {
            "T_base_camera": np.asarray(self.T_base_camera),
            "T_base_flange": np.asarray(self.T_base_flange),
            "fiducial_flange": np.asarray(self.fiducial_flange),
            "centers_camera": np.asarray(self.centers_camera),
            "centers_base": np.asarray(self.centers_base),
            "inliers": np.asarray(self.inliers),
            "errors": np.asarray(self.errors),
        }
        for k, f in enumerate(self.sphere_fits):
            out[f"sphere_{k}"] = np.append(f.center, [f.radius, f.free_radius, f.n_inliers])
        for k, c in enumerate(clouds_camera):
            out[f"cloud_{k}"] = np.asarray(c, dtype=np.float32)
        return out


def _check_centers(centers_camera: Any, K: int) -> FloatArray:
    c = np.array(centers_camera, dtype=np.float64)
    if c.shape != (K, 3) or not np.all(np.isfinite(c)):
        raise CalibrationError(f"hand-eye: centers_camera must be finite with shape ({K}, 3), got {c.shape}")
    return c


def _pose_errors(T: FloatArray, o: FloatArray, c: FloatArray, P: FloatArray) -> FloatArray:
    pred_cam = c @ T[:3, :3].T + T[:3, 3]
    pred_arm = np.einsum("kij,j->ki", P[:, :3, :3], o) + P[:, :3, 3]
    return np.asarray(np.linalg.norm(pred_cam - pred_arm, axis=1), dtype=np.float64)


def _linear_joint(c: FloatArray, P: FloatArray) -> tuple[FloatArray, FloatArray] | None:
    """Linear solve of ``R c_k + t - R_k o = t_k``; returns ``(T_base_camera, o)`` or None if singular."""
    K = c.shape[0]
    A = np.zeros((3 * K, 15))
    for k in range(K):
        A[3 * k : 3 * k + 3, 0:9] = np.kron(np.eye(3), c[k])  # row-major vec(R): (R c)_i = sum_j R_ij c_j
        A[3 * k : 3 * k + 3, 9:12] = np.eye(3)
        A[3 * k : 3 * k + 3, 12:15] = -P[k, :3, :3]
    b = P[:, :3, 3].reshape(-1)
    sol, _, rank, _ = np.linalg.lstsq(A, b, rcond=None)
    if rank < 15:
        return None
    R = nearest_rotation(sol[:9].reshape(3, 3))
    # with R fixed, re-solve t and o
    B = np.zeros((3 * K, 6))
    for k in range(K):
        B[3 * k : 3 * k + 3, 0:3] = np.eye(3)
        B[3 * k : 3 * k + 3, 3:6] = -P[k, :3, :3]
    rhs = (P[:, :3, 3] - c @ R.T).reshape(-1)
    x, _, rank, _ = np.linalg.lstsq(B, rhs, rcond=None)
    if rank < 6:
        return None
    return make_transform(R, x[:3]), np.asarray(x[3:6], dtype=np.float64).copy()


def _refine_joint(
    T0: FloatArray, o0: FloatArray, c: FloatArray, P: FloatArray, loss: str, scale: float
) -> tuple[FloatArray, FloatArray]:
    R0 = T0[:3, :3]

    def unpack(x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        R = Rotation.from_rotvec(x[:3]).as_matrix() @ R0
        return R, x[3:6], x[6:9]

    def fun(x: FloatArray) -> FloatArray:
        R, t, o = unpack(x)
        pred_cam = c @ R.T + t
        pred_arm = np.einsum("kij,j->ki", P[:, :3, :3], o) + P[:, :3, 3]
        return np.asarray((pred_cam - pred_arm).reshape(-1), dtype=np.float64)

    x0 = np.concatenate([np.zeros(3), T0[:3, 3], o0])
    res = least_squares(fun, x0, loss=loss, f_scale=scale, method="trf" if loss != "linear" else "lm")
    R, t, o = unpack(np.asarray(res.x, dtype=np.float64))
    return make_transform(nearest_rotation(R), t), np.asarray(o, dtype=np.float64).copy()


def solve_eye_to_hand(
    centers_camera: Any,
    T_base_flange: Any,
    fiducial_flange: Any = None,
    *,
    inlier_threshold: float = 3e-3,
    min_poses: int | None = None,
    min_position_spread: float = 0.02,
    min_orientation_spread: float = 0.1,
    ransac_samples: int = 300,
    seed: int | np.random.Generator = 0,
) -> HandEyeResult:
    """``T_base_camera`` from fiducial centres seen by the camera and the flange poses that put them there.

    Args:
        centers_camera: sphere centre per pose in the camera frame [m], shape (K, 3).
        T_base_flange: flange pose per pose [m], shape (K, 4, 4).
        fiducial_flange: sphere centre in the flange frame [m], shape (3,); None solves it jointly.
        inlier_threshold: largest per-pose residual of an inlier [m].
        min_poses: fewest poses (and inlier poses) accepted; default 6 (known offset) or 8 (joint).
        min_position_spread: second principal RMS extent of the centres must reach this [m].
        min_orientation_spread: joint solve only: :func:`orientation_spread` of the flange rotations [-].
        ransac_samples: joint solve only: number of random 6-pose samples.
        seed: seed or generator of the robust sampling.

    Raises:
        TooFewPoses: fewer poses or inlier poses than ``min_poses``.
        DegenerateData: centres (nearly) collinear, or (joint) too little orientation spread.
    """
    P = validate_poses(T_base_flange)
    K = P.shape[0]
    c = _check_centers(centers_camera, K)
    joint = fiducial_flange is None
    need = min_poses if min_poses is not None else (8 if joint else 6)
    if need < (6 if joint else 3):
        raise CalibrationError(f"hand-eye: min_poses must be >= {6 if joint else 3}, got {need}")
    if K < need:
        raise TooFewPoses("hand-eye poses", K, need)
    spread = float(point_spread(c)[1])
    if spread < min_position_spread:
        raise DegenerateData(
            "second principal extent of the fiducial positions [m]",
            spread,
            min_position_spread,
            "move the fiducial over a volume, not along a line",
        )

    if not joint:
        o = np.array(fiducial_flange, dtype=np.float64)
        if o.shape != (3,) or not np.all(np.isfinite(o)):
            raise CalibrationError(f"hand-eye: fiducial_flange must be finite with shape (3,), got {o.shape}")
        base = np.einsum("kij,j->ki", P[:, :3, :3], o) + P[:, :3, 3]
        reg = register_points(
            c,
            base,
            inlier_threshold=inlier_threshold,
            min_inliers=need,
            min_spread=min_position_spread,
            seed=seed,
        )
        return HandEyeResult(
            T_base_camera=reg.T_target_source,
            fiducial_flange=o,
            method=HandEyeMethod.SPHERE_REGISTRATION,
            centers_camera=c,
            centers_base=base,
            T_base_flange=P,
            inliers=reg.inliers,
            errors=reg.errors,
            residuals=reg.residuals,
        )

    ospread = orientation_spread(P)
    if ospread < min_orientation_spread:
        raise DegenerateData(
            "orientation spread of the flange poses",
            ospread,
            min_orientation_spread,
            "tilt the flange about two different axes (or give the fiducial offset)",
        )
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    best_count, best_cost = -1, math.inf
    best: tuple[FloatArray, FloatArray] | None = None
    for _ in range(ransac_samples):
        idx = rng.choice(K, size=6, replace=False)
        if orientation_spread(P[idx]) < 0.25 * min_orientation_spread:
            continue
        sol = _linear_joint(c[idx], P[idx])
        if sol is None:
            continue
        e = _pose_errors(sol[0], sol[1], c, P)
        count = int(np.count_nonzero(e < inlier_threshold))
        cost = float(np.sum(np.minimum(e, inlier_threshold) ** 2))
        if count > best_count or (count == best_count and cost < best_cost):
            best_count, best_cost, best = count, cost, sol
    if best is None or best_count < 6:
        raise TooFewPoses(
            f"hand-eye inlier poses (within {inlier_threshold * 1e3:.2f} mm)", max(best_count, 0), need
        )
    inl = _pose_errors(best[0], best[1], c, P) < inlier_threshold
    T, o = _refine_joint(best[0], best[1], c[inl], P[inl], "huber", inlier_threshold / 2.0)
    inl = _pose_errors(T, o, c, P) < inlier_threshold
    if int(np.count_nonzero(inl)) < need:
        raise TooFewPoses(
            f"hand-eye inlier poses (within {inlier_threshold * 1e3:.2f} mm)",
            int(np.count_nonzero(inl)),
            need,
        )
    if orientation_spread(P[inl]) < min_orientation_spread:
        raise DegenerateData(
            "orientation spread of the inlier flange poses",
            orientation_spread(P[inl]),
            min_orientation_spread,
            "add poses tilted about other axes",
        )
    T, o = _refine_joint(T, o, c[inl], P[inl], "linear", 1.0)
    e = _pose_errors(T, o, c, P)
    inl = e < inlier_threshold
    if int(np.count_nonzero(inl)) < need:
        raise TooFewPoses("hand-eye inlier poses after the final fit", int(np.count_nonzero(inl)), need)
    base = np.einsum("kij,j->ki", P[:, :3, :3], o) + P[:, :3, 3]
    return HandEyeResult(
        T_base_camera=T,
        fiducial_flange=o,
        method=HandEyeMethod.SPHERE_JOINT_OFFSET,
        centers_camera=c,
        centers_base=base,
        T_base_flange=P,
        inliers=inl,
        errors=e,
        residuals=Residuals.from_per_point(e[inl]),
    )


def fit_hand_eye(
    clouds_camera: Sequence[Any],
    T_base_flange: Any,
    sphere_radius: float,
    *,
    fiducial_flange: Any = None,
    sphere_inlier_threshold: float = 1.5e-3,
    sphere_min_inliers: int = 50,
    sphere_radius_tolerance: float | None = None,
    pose_inlier_threshold: float = 3e-3,
    min_poses: int | None = None,
    bounds: ResidualBounds = DEFAULT_HANDEYE_BOUNDS,
    seed: int = 0,
) -> HandEyeResult:
    """Eye-to-hand calibration from depth clouds of a sphere carried by the flange.

    Args:
        clouds_camera: one cloud per pose in the camera frame [m], each shape (N_k, 3) (crop it around the
            expected sphere position when the scene is cluttered).
        T_base_flange: flange pose of each cloud [m], shape (K, 4, 4).
        sphere_radius: the sphere's radius [m].
        fiducial_flange: sphere centre in the flange frame [m], shape (3,); None solves it jointly.
        sphere_inlier_threshold, sphere_min_inliers, sphere_radius_tolerance: see
            :func:`~calibration.sphere_fit.fit_sphere`.
        pose_inlier_threshold: largest per-pose residual of an inlier pose [m].
        min_poses: see :func:`solve_eye_to_hand`.
        bounds: the inlier poses' residual RMS and max must stay within these [m].
        seed: seed of every robust sampling (deterministic).

    Raises:
        FiducialNotFound: the sphere is not found in a cloud; ``pose_index`` names which.
        TooFewPoses, DegenerateData: see :func:`solve_eye_to_hand`.
        ResidualTooLarge: the residual RMS or max exceeds ``bounds``.
    """
    P = validate_poses(T_base_flange)
    K = P.shape[0]
    if len(clouds_camera) != K:
        raise CalibrationError(
            f"hand-eye: {len(clouds_camera)} clouds for {K} flange poses; need one per pose"
        )
    need = min_poses if min_poses is not None else (8 if fiducial_flange is None else 6)
    if K < need:
        raise TooFewPoses("hand-eye poses", K, need)
    fits: list[SphereFit] = []
    for k, cloud in enumerate(clouds_camera):
        try:
            fits.append(
                fit_sphere(
                    cloud,
                    radius=sphere_radius,
                    radius_tolerance=sphere_radius_tolerance,
                    inlier_threshold=sphere_inlier_threshold,
                    min_inliers=sphere_min_inliers,
                    seed=seed + k,
                )
            )
        except FiducialNotFound as e:
            raise FiducialNotFound(e.reason, pose_index=k) from e
    centers = np.stack([f.center for f in fits])
    res = solve_eye_to_hand(
        centers, P, fiducial_flange, inlier_threshold=pose_inlier_threshold, min_poses=need, seed=seed
    )
    res.residuals.check(bounds, f"hand-eye T_base_camera ({res.method.value})")
    return HandEyeResult(
        T_base_camera=res.T_base_camera,
        fiducial_flange=res.fiducial_flange,
        method=res.method,
        centers_camera=res.centers_camera,
        centers_base=res.centers_base,
        T_base_flange=res.T_base_flange,
        inliers=res.inliers,
        errors=res.errors,
        residuals=res.residuals,
        sphere_fits=tuple(fits),
    )
