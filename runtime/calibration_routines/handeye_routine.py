"""Camera→base (eye-to-hand) in the cell: move the flange fiducial through poses, capture, fit, save.

Per pose ``k`` of :func:`handeye_targets` (≥ 12, around a centre pose where the sphere is in view):

1. move there (checked joint move, :class:`~runtime.calibration_routines.joint_mover.JointMover`), settle, read
   the flange pose from the measured joints (mean of a few states);
2. capture one depth frame; deproject it (``runtime.perception.deproject``, the runtime's own code);
3. crop: keep the points within ``crop_radius`` of where the sphere is EXPECTED — the prior
   ``T_base_camera`` (the last calibration, or the nominal layout) and the drawing offset of the sphere; the
   crop only has to contain the sphere (the prior may be centimetres off);
4. fit the sphere at once (``calibration.fit_sphere``, known radius): a pose where it is not found is
   refused there and then, ``FiducialNotFound`` naming the pose index.

Then ``calibration.fit_hand_eye`` on all crops (the sphere offset on the flange solved jointly with
``T_base_camera`` by default, so a sphere mounted off its drawing costs nothing; ``known_offset`` uses the
drawing value and a robust registration), residuals against their bounds, and the inputs saved beside the file.

Depth must be unsmoothed: librealsense's spatial filter pulls a 15 mm sphere ≈ 0.6 mm away from the camera
(measured in the sim), so the CLI opens the cell with the spatial filter off for calibration.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from calibration import (
    CalibratedTransform,
    CalibrationMethod,
    FiducialNotFound,
    HandEyeMethod,
    HandEyeResult,
    ResidualBounds,
    TooFewPoses,
    TransformName,
    fit_hand_eye,
    fit_sphere,
    save_fit_data,
)
from calibration.handeye import DEFAULT_HANDEYE_BOUNDS
from hardware.camera import Camera
from runtime.calibration_routines.errors import CalibrationRoutineError, IKFailed, MotionRefused
from runtime.calibration_routines.joint_mover import JointMover
from runtime.calibration_routines.session import OperatorSession, Step
from runtime.perception.deproject import deproject

__all__ = [
    "FiducialSpec",
    "DEFAULT_FIDUCIAL",
    "PoseOffset",
    "DEFAULT_HANDEYE_OFFSETS",
    "HandEyeSettings",
    "HandEyeOutcome",
    "handeye_targets",
    "run_handeye",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FiducialSpec:
    """The fiducial sphere on the flange.

    Attributes:
        radius: sphere radius [m].
        offset_flange: drawing position of its centre in ``link_ee`` [m], shape (3,).
        known_offset: True → trust the drawing offset (robust registration); False → solve it jointly.
    """

    radius: float = 0.015
    offset_flange: tuple[float, float, float] = (-0.04, 0.0, 0.04)
    known_offset: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.radius) and 0.003 <= self.radius <= 0.05):
            raise CalibrationRoutineError(f"fiducial radius must lie in [0.003, 0.05] m, got {self.radius}")
        o = np.asarray(self.offset_flange, dtype=np.float64)
        if o.shape != (3,) or not np.all(np.isfinite(o)) or float(np.linalg.norm(o)) > 0.3:
            raise CalibrationRoutineError(f"fiducial offset must be 3 finite values within 0.3 m, got {o}")


DEFAULT_FIDUCIAL = FiducialSpec()
"""The project's fixture: 15 mm sphere at (−40, 0, +40) mm in ``link_ee`` (= ``sim_mock.fiducial``'s)."""


@dataclass(frozen=True)
class PoseOffset:
    """One hand–eye pose relative to the centre pose.

    Attributes:
        translation: added to the centre's position, base frame [m], shape (3,).
        rotation: rotation vector applied in the flange frame, about the flange origin [rad], shape (3,).
    """

    translation: tuple[float, float, float]
    rotation: tuple[float, float, float]


def _ring(z: float, radius: float, start_deg: float, tilt_deg: float, roll_deg: float) -> list[PoseOffset]:
    """Four poses around a ring at height ``z`` [m] (base frame, about the centre), each tilted ``tilt_deg``
    about a horizontal flange axis turning 90° from pose to pose, the roll alternating ±``roll_deg``."""
    out = []
    for j in range(4):
        a = math.radians(start_deg - 90.0 * j)
        t = math.radians(tilt_deg)
        b = math.radians(90.0 * j)
        roll = math.radians(roll_deg if j % 2 == 0 else -roll_deg)
        out.append(
            PoseOffset(
                (radius * math.cos(a), radius * math.sin(a), z),
                (t * math.cos(b), t * math.sin(b), roll),
            )
        )
    return out


DEFAULT_HANDEYE_OFFSETS: tuple[PoseOffset, ...] = (
    PoseOffset((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    *_ring(-0.01, 0.035, 45.0, 12.0, 0.0),
    *_ring(0.015, 0.03, 0.0, 12.0, 20.0),
    *_ring(0.04, 0.035, 135.0, 10.0, 10.0),
    PoseOffset((0.0, 0.0, 0.02), (0.0, 0.0, math.radians(30.0))),
)
"""14 poses: the centre, three rings of four (a 5 × 5 × 5 cm volume) tilted 10–12° about axes turning around
the ring, rolled up to ±20°, and the centre rolled 30° — consecutive poses close together (short moves)."""


@dataclass(frozen=True)
class HandEyeSettings:
    """Parameters of the hand–eye routine.

    Attributes:
        fiducial: the sphere.
        offsets: the pose set around the centre pose (at least ``min_poses``).
        min_poses: fewest poses accepted (the issue's ≥ 12).
        crop_radius: points kept around the expected sphere centre [m].
        depth_range: planar depths deprojected [m].
        sphere_inlier_threshold: see ``calibration.fit_sphere`` [m].
        sphere_min_inliers: fewest sphere points per pose.
        pose_inlier_threshold: largest per-pose residual of an inlier pose [m].
        bounds: residual bounds of the fit [m].
        seed: seed of the robust fits.
    """

    fiducial: FiducialSpec = DEFAULT_FIDUCIAL
    offsets: tuple[PoseOffset, ...] = DEFAULT_HANDEYE_OFFSETS
    min_poses: int = 12
    crop_radius: float = 0.05
    depth_range: tuple[float, float] = (0.07, 0.5)
    sphere_inlier_threshold: float = 1.5e-3
    sphere_min_inliers: int = 200
    pose_inlier_threshold: float = 3e-3
    bounds: ResidualBounds = DEFAULT_HANDEYE_BOUNDS
    seed: int = 0

    def __post_init__(self) -> None:
        if self.min_poses < 8:
            raise CalibrationRoutineError(f"min_poses must be >= 8 (joint solve), got {self.min_poses}")
        if not (0.01 <= self.crop_radius <= 0.2):
            raise CalibrationRoutineError(f"crop_radius must lie in [0.01, 0.2] m, got {self.crop_radius}")


@dataclass(frozen=True, eq=False)
class HandEyeOutcome:
    """What the hand–eye routine produced.

    Attributes:
        transform: ``T_base_camera`` with its provenance (saved data path and sha256).
        result: the fit (per-pose centres, residuals, inliers, fitted sphere offset).
        joints: measured joints at each capture [rad], shape (K, 7).
        points_per_pose: number of cropped points per pose.
        captured: the pose indices captured (a pose not reachable within the limits is left out).
    """

    transform: CalibratedTransform
    result: HandEyeResult
    joints: FloatArray
    points_per_pose: tuple[int, ...] = field(default=())
    captured: tuple[int, ...] = field(default=())


def handeye_targets(T_center: npt.ArrayLike, offsets: Sequence[PoseOffset]) -> FloatArray:
    """Flange poses [m], shape (K, 4, 4): the centre pose moved by each offset (see :class:`PoseOffset`)."""
    C = np.asarray(T_center, dtype=np.float64)
    if C.shape != (4, 4):
        raise CalibrationRoutineError(f"T_center must be (4, 4), got {C.shape}")
    out = np.zeros((len(offsets), 4, 4))
    for k, off in enumerate(offsets):
        out[k] = np.eye(4)
        out[k, :3, :3] = C[:3, :3] @ Rotation.from_rotvec(off.rotation).as_matrix()
        out[k, :3, 3] = C[:3, 3] + np.asarray(off.translation, dtype=np.float64)
    return out


def run_handeye(
    mover: JointMover,
    camera: Camera,
    prior_T_base_camera: npt.ArrayLike,
    T_center: npt.ArrayLike,
    data_path: str | Path,
    *,
    settings: HandEyeSettings | None = None,
    session: OperatorSession | None = None,
    before_capture: Callable[[int, FloatArray], None] | None = None,
    now: datetime | None = None,
) -> HandEyeOutcome:
    """Run the hand–eye calibration in the cell; saves the fit data to ``data_path`` (``.npz``).

    Args:
        mover: moves the arm (checked).
        camera: the cell's depth camera (connected).
        prior_T_base_camera: best prior camera pose, for the crop only [m], shape (4, 4).
        T_center: flange pose the pose set is built around (the sphere in view) [m], shape (4, 4).
        data_path: where the inputs and the fit are saved (beside the calibration file).
        settings: routine parameters.
        session: operator prompts (automatic when None).
        before_capture: called with (pose index, measured joints) before each capture (the sim cell shows
            the fiducial at its true pose there).
        now: the calibration's date (UTC now when None).

    Raises:
        TooFewPoses: fewer poses than ``settings.min_poses`` (before anything moves).
        FiducialNotFound: the sphere is not in the crop of pose k (``pose_index`` = k), or the fit refuses.
        ResidualTooLarge, DegenerateData: from the fit.
        MotionRefused, MotionFault, IKFailed, OperatorAborted: from the cell.
    """
    s = settings if settings is not None else HandEyeSettings()
    ses = session if session is not None else OperatorSession.auto()
    targets = handeye_targets(T_center, s.offsets)
    K = targets.shape[0]
    if K < s.min_poses:
        raise TooFewPoses("hand-eye poses", K, s.min_poses)
    prior = np.asarray(prior_T_base_camera, dtype=np.float64)
    T_camera_base = np.linalg.inv(prior)
    o_nominal = np.asarray(s.fiducial.offset_flange, dtype=np.float64)
    ses.guide(Step.HANDEYE)
    ses.confirm_motion(Step.HANDEYE, f"the arm will now move through {K} poses around the current one")
    clouds: list[FloatArray] = []
    poses: list[FloatArray] = []
    joints: list[FloatArray] = []
    captured: list[int] = []
    for k in range(K):
        try:
            mover.move_to_flange(targets[k], "handeye")
        except (IKFailed, MotionRefused) as e:  # refused before anything was sent: the pose is left out
            ses.say(f"pose {k} ({k + 1}/{K}) skipped (not reachable within the limits): {e}")
            continue
        T_meas, q = mover.measured_flange_pose()
        if before_capture is not None:
            before_capture(k, q)
        frame = camera.read(timeout_s=2.0)
        pts = deproject(frame, s.depth_range).astype(np.float64)
        expected = T_camera_base[:3, :3] @ (T_meas[:3, :3] @ o_nominal + T_meas[:3, 3]) + T_camera_base[:3, 3]
        crop = pts[np.linalg.norm(pts - expected, axis=1) < s.crop_radius]
        try:
            fit_sphere(
                crop,
                radius=s.fiducial.radius,
                inlier_threshold=s.sphere_inlier_threshold,
                min_inliers=s.sphere_min_inliers,
                seed=s.seed + k,
            )
        except FiducialNotFound as e:
            raise FiducialNotFound(
                f"{e.reason} ({crop.shape[0]} points within {s.crop_radius * 1e3:.0f} mm of the expected "
                f"centre {np.round(expected, 4).tolist()} m, camera frame)",
                pose_index=k,
            ) from e
        ses.say(f"pose {k} ({k + 1}/{K}): sphere found ({crop.shape[0]} points)")
        clouds.append(crop)
        poses.append(T_meas)
        joints.append(q)
        captured.append(k)
    if len(captured) < s.min_poses:
        raise TooFewPoses("reachable hand-eye poses", len(captured), s.min_poses)
    res = fit_hand_eye(
        clouds,
        np.stack(poses),
        s.fiducial.radius,
        fiducial_flange=o_nominal if s.fiducial.known_offset else None,
        sphere_inlier_threshold=s.sphere_inlier_threshold,
        sphere_min_inliers=s.sphere_min_inliers,
        pose_inlier_threshold=s.pose_inlier_threshold,
        min_poses=s.min_poses,
        bounds=s.bounds,
        seed=s.seed,
    )
    data = dict(res.data_arrays(clouds))
    data.update(
        joints=np.stack(joints),
        targets=targets,
        captured=np.asarray(captured),
        prior_T_base_camera=prior,
        fiducial_radius=np.asarray(s.fiducial.radius),
        fiducial_offset_drawing=o_nominal,
    )
    path = Path(data_path)
    sha = save_fit_data(path, data)
    method = (
        CalibrationMethod.SPHERE_REGISTRATION
        if res.method is HandEyeMethod.SPHERE_REGISTRATION
        else CalibrationMethod.SPHERE_JOINT_OFFSET
    )
    transform = CalibratedTransform(
        name=TransformName.T_BASE_CAMERA,
        matrix=res.T_base_camera,
        method=method,
        date=now if now is not None else datetime.now(timezone.utc),
        residuals=res.residuals,
        bounds=s.bounds,
        data_path=path,
        data_sha256=sha,
    )
    ses.say(
        f"T_base_camera: residual RMS {res.residuals.rms * 1e3:.3f} mm, max {res.residuals.max * 1e3:.3f} mm "
        f"over {int(np.count_nonzero(res.inliers))}/{len(captured)} poses"
    )
    return HandEyeOutcome(
        transform=transform,
        result=res,
        joints=np.stack(joints),
        points_per_pose=tuple(len(c) for c in clouds),
        captured=tuple(captured),
    )
