"""Sphere fit, robust registration and eye-to-hand calibration on synthetic D405-like depth data.

The clouds are ray-cast analytically from a pinhole camera with the D405's 848×480 intrinsics (FACTS §4),
with depth noise along the ray (0.5 mm std, the sim cell's ``camera_noise``), 0.1 mm depth quantisation,
random outliers and a background plane; all seeded.
"""

from __future__ import annotations

import math
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibration import (
    CalibratedTransform,
    Calibration,
    CalibrationMethod,
    CameraCalibration,
    DegenerateData,
    FiducialNotFound,
    HandEyeMethod,
    ResidualBounds,
    ResidualTooLarge,
    StreamIntrinsics,
    TooFewPoses,
    TransformName,
    data_dir,
    fit_hand_eye,
    fit_pivot,
    fit_sphere,
    fit_task_frame,
    kabsch,
    load_calibration,
    register_points,
    save_calibration,
    save_fit_data,
    solve_eye_to_hand,
)
from calibration.sphere_fit import fit_sphere_algebraic
from calibration.transform import invert, make_transform, rotation_angle, transform_points

FX = FY = 426.6
PPX, PPY, W, H = 434.6, 240.0, 848, 480
NOISE = 5e-4
RADIUS = 0.015
OFFSET = np.array([0.0, 0.03, 0.09])  # sphere centre on its rod, flange frame [m]
CENTER = np.array([0.55, 0.0, 0.35])  # middle of the calibration volume, base frame [m]


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``T_base_camera`` of an optical frame (x right, y down, z forward) at ``eye`` looking at ``target``."""
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def render_sphere(
    c_cam: np.ndarray,
    r: float,
    rng: np.random.Generator,
    *,
    noise: float = NOISE,
    outlier_frac: float = 0.05,
    plane: bool = True,
) -> np.ndarray:
    """Depth points of a sphere (centre ``c_cam`` [m], camera frame) plus outliers and a plane behind it."""
    u0 = FX * c_cam[0] / c_cam[2] + PPX
    v0 = FY * c_cam[1] / c_cam[2] + PPY
    rp = FX * r / (c_cam[2] - r) * 1.3 + 3
    uu, vv = np.meshgrid(
        np.arange(max(0, int(u0 - rp)), min(W, int(u0 + rp) + 1)),
        np.arange(max(0, int(v0 - rp)), min(H, int(v0 + rp) + 1)),
    )
    d = np.stack([(uu.ravel() - PPX) / FX, (vv.ravel() - PPY) / FY, np.ones(uu.size)], 1)
    dn = d / np.linalg.norm(d, axis=1, keepdims=True)
    b = dn @ c_cam
    disc = b * b - (c_cam @ c_cam - r * r)
    hit = disc > 0
    z = (b[hit] - np.sqrt(disc[hit])) * dn[hit, 2]
    z = np.round((z + rng.normal(0, noise, z.shape)) / 1e-4) * 1e-4  # D405 depth unit 0.1 mm
    pts = [d[hit] * z[:, None]]
    pts.append(c_cam + rng.uniform(-3 * r, 3 * r, (int(outlier_frac * hit.sum()), 3)))
    if plane:
        g = rng.uniform(-4 * r, 4 * r, (int(hit.sum()), 2))
        pts.append(c_cam + np.c_[g, np.full(len(g), 2.5 * r)])
    P = np.vstack(pts)
    return P[rng.permutation(len(P))]


def sphere_cap(rng: np.random.Generator, c: np.ndarray, r: float, n: int = 800) -> np.ndarray:
    """Points on the camera-facing cap of a sphere (camera at the origin), noise along the ray."""
    v = rng.normal(size=(4 * n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    p = c + r * v
    facing = np.einsum("ij,ij->i", v, -p / np.linalg.norm(p, axis=1, keepdims=True)) > 0.2
    p = p[facing][:n]
    return p * (1 + rng.normal(0, NOISE, (len(p), 1)) / p[:, 2:3])


def flange_poses(rng: np.random.Generator, K: int, tilt_deg: float = 25.0, box: float = 0.06) -> np.ndarray:
    """K flange poses around ``CENTER``: tool pointing down, tilted about random axes, shape (K, 4, 4)."""
    down = Rotation.from_euler("x", 180, degrees=True)
    out = []
    for _ in range(K):
        tilt = Rotation.from_rotvec(rng.normal(size=3) * math.radians(tilt_deg) / math.sqrt(3))
        out.append(make_transform((tilt * down).as_matrix(), CENTER + rng.uniform(-box, box, 3)))
    return np.array(out)


def perturb_poses(rng: np.random.Generator, P: np.ndarray, trans: float, rot_deg: float) -> np.ndarray:
    """Robot pose error: each pose moved by ``trans`` [m] and ``rot_deg`` [deg] std (what the arm reports)."""
    out = P.copy()
    for k in range(len(P)):
        dR = Rotation.from_rotvec(rng.normal(0, math.radians(rot_deg), 3)).as_matrix()
        out[k, :3, :3] = dR @ P[k, :3, :3]
        out[k, :3, 3] += rng.normal(0, trans, 3)
    return out


def scene(seed: int, K: int = 15) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], np.ndarray]:
    """(true T_base_camera, true flange poses, clouds, reported flange poses) for one seed."""
    rng = np.random.default_rng(seed)
    eye = CENTER + np.array([0.05, -0.25, 0.15]) + rng.normal(0, 0.01, 3)
    T_bc = look_at(eye, CENTER - np.array([0.0, 0.0, 0.08]))
    P = flange_poses(rng, K)
    T_cb = invert(T_bc)
    clouds = [render_sphere(transform_points(T_cb, T[:3, :3] @ OFFSET + T[:3, 3]), RADIUS, rng) for T in P]
    reported = perturb_poses(rng, P, trans=1e-4, rot_deg=0.01)
    return T_bc, P, clouds, reported


# ---------------------------------------------------------------- sphere fit


def test_algebraic_fit_is_exact_on_clean_points() -> None:
    rng = np.random.default_rng(1)
    v = rng.normal(size=(50, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    c, r = fit_sphere_algebraic(np.array([0.1, -0.2, 0.3]) + 0.02 * v)
    np.testing.assert_allclose(c, [0.1, -0.2, 0.3], atol=1e-12)
    assert r == pytest.approx(0.02, abs=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_sphere_fit_in_a_cluttered_noisy_cloud(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    c = np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.03, 0.03), rng.uniform(0.2, 0.4)])
    cloud = render_sphere(c, RADIUS, rng, outlier_frac=0.1)
    fit = fit_sphere(cloud, radius=RADIUS, seed=seed)
    assert np.linalg.norm(fit.center - c) < 0.3e-3
    assert fit.radius == RADIUS and abs(fit.free_radius - RADIUS) < 1e-3
    # inliers are the sphere's points: every inlier is within the threshold of the true sphere
    d_true = np.abs(np.linalg.norm(cloud[fit.inliers] - c, axis=1) - RADIUS)
    assert np.all(d_true < 2.5e-3)
    assert fit.n_inliers > 100 and fit.residuals.rms < 1e-3
    # the plane behind the sphere is rejected
    assert not np.any(fit.inliers & (np.abs(cloud[:, 2] - (c[2] + 2.5 * RADIUS)) < 1e-9))


def test_sphere_fit_with_unknown_radius() -> None:
    rng = np.random.default_rng(7)
    c = np.array([0.02, 0.01, 0.3])
    cloud = np.vstack([sphere_cap(rng, c, 0.02), c + rng.uniform(-0.05, 0.05, (80, 3))])
    fit = fit_sphere(cloud, radius=None)
    assert abs(fit.radius - 0.02) < 0.5e-3
    assert np.linalg.norm(fit.center - c) < 0.5e-3


def test_sphere_fit_refusals() -> None:
    rng = np.random.default_rng(3)
    plane = np.c_[rng.uniform(-0.05, 0.05, (2000, 2)), 0.3 + rng.normal(0, NOISE, 2000)]
    with pytest.raises(FiducialNotFound, match="in the cloud: ") as e:
        fit_sphere(plane, radius=RADIUS)
    assert e.value.pose_index is None
    big = sphere_cap(rng, np.array([0.0, 0.0, 0.3]), 0.025)
    with pytest.raises(FiducialNotFound, match=r"fitted radius 2\d\.\d+ mm, expected 15.00"):
        fit_sphere(big, radius=RADIUS)
    with pytest.raises(FiducialNotFound, match="only 10 finite points"):
        fit_sphere(sphere_cap(rng, np.array([0.0, 0.0, 0.3]), RADIUS, n=10), radius=RADIUS)
    nan_cloud = np.full((500, 3), np.nan)
    with pytest.raises(FiducialNotFound, match="only 0 finite points"):
        fit_sphere(nan_cloud, radius=RADIUS)


# ---------------------------------------------------------------- registration


def test_kabsch_exact_and_registration_rejects_outliers() -> None:
    rng = np.random.default_rng(5)
    T = make_transform(Rotation.from_rotvec([0.3, -1.2, 0.5]).as_matrix(), [0.4, -0.1, 0.7])
    src = rng.uniform(-0.1, 0.1, (20, 3))
    dst = transform_points(T, src)
    np.testing.assert_allclose(kabsch(src, dst), T, atol=1e-12)
    noisy = dst + rng.normal(0, 2e-4, dst.shape)
    bad = [2, 9, 15, 17]
    noisy[bad] += rng.normal(0, 0.02, (len(bad), 3))
    reg = register_points(src, noisy, inlier_threshold=2e-3)
    assert sorted(np.flatnonzero(~reg.inliers).tolist()) == bad
    assert np.linalg.norm(reg.T_target_source[:3, 3] - T[:3, 3]) < 0.5e-3
    assert rotation_angle(reg.T_target_source, T) < math.radians(0.1)
    assert reg.residuals.per_point.shape == (16,) and reg.errors.shape == (20,)
    assert reg.residuals.rms < 1e-3


def test_registration_refusals() -> None:
    line = np.c_[np.linspace(0, 0.2, 10), np.zeros(10), np.zeros(10)]
    with pytest.raises(DegenerateData, match="second principal extent"):
        register_points(line, line + [0.1, 0, 0])
    with pytest.raises(TooFewPoses, match="got 3, need at least 4"):
        register_points(np.eye(3), np.eye(3))


# ---------------------------------------------------------------- hand-eye


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("known_offset", [True, False])
def test_hand_eye_within_1mm_and_0p2deg(seed: int, known_offset: bool) -> None:
    T_bc, _, clouds, reported = scene(seed)
    res = fit_hand_eye(clouds, reported, RADIUS, fiducial_flange=OFFSET if known_offset else None, seed=seed)
    dt = np.linalg.norm(res.T_base_camera[:3, 3] - T_bc[:3, 3])
    da = rotation_angle(res.T_base_camera, T_bc)
    assert dt < 1e-3, f"translation error {dt * 1e3:.3f} mm"
    assert da < math.radians(0.2), f"rotation error {math.degrees(da):.3f} deg"
    assert res.method == (
        HandEyeMethod.SPHERE_REGISTRATION if known_offset else HandEyeMethod.SPHERE_JOINT_OFFSET
    )
    assert np.linalg.norm(res.fiducial_flange - OFFSET) < 1e-3
    assert res.inliers.all() and res.errors.shape == (15,) and len(res.sphere_fits) == 15
    assert res.residuals.rms < 0.5e-3
    assert set(res.data_arrays()) >= {"T_base_camera", "centers_camera", "centers_base", "sphere_0"}


@pytest.mark.parametrize("known_offset", [True, False])
def test_hand_eye_flags_bad_poses(known_offset: bool) -> None:
    T_bc, _, clouds, reported = scene(11, K=16)
    bad = [3, 12]
    reported = reported.copy()
    reported[bad, :3, 3] += [[0.008, -0.004, 0.0], [0.0, 0.0, -0.01]]  # the arm reported the wrong pose
    res = fit_hand_eye(clouds, reported, RADIUS, fiducial_flange=OFFSET if known_offset else None)
    assert sorted(np.flatnonzero(~res.inliers).tolist()) == bad
    assert np.linalg.norm(res.T_base_camera[:3, 3] - T_bc[:3, 3]) < 1e-3
    assert rotation_angle(res.T_base_camera, T_bc) < math.radians(0.2)
    assert res.errors[bad].min() > 5e-3


def test_fiducial_not_found_names_the_pose() -> None:
    _, _, clouds, reported = scene(2)
    rng = np.random.default_rng(0)
    clouds = list(clouds)
    clouds[7] = np.c_[
        rng.uniform(-0.05, 0.05, (3000, 2)), 0.3 + rng.normal(0, NOISE, 3000)
    ]  # sphere occluded
    with pytest.raises(FiducialNotFound, match="in the cloud of pose 7") as e:
        fit_hand_eye(clouds, reported, RADIUS, fiducial_flange=OFFSET)
    assert e.value.pose_index == 7


def test_hand_eye_refusals() -> None:
    T_bc, P, clouds, reported = scene(4)
    with pytest.raises(TooFewPoses, match="hand-eye poses: got 5, need at least 8"):
        fit_hand_eye(clouds[:5], reported[:5], RADIUS)
    with pytest.raises(TooFewPoses, match="got 5, need at least 6"):
        fit_hand_eye(clouds[:5], reported[:5], RADIUS, fiducial_flange=OFFSET)
    # 2 mm robot pose error: the fit is refused on its residual, not accepted silently
    sloppy = perturb_poses(np.random.default_rng(9), P, trans=2e-3, rot_deg=0.0)
    with pytest.raises(ResidualTooLarge, match="hand-eye T_base_camera .* residual rms"):
        fit_hand_eye(clouds, sloppy, RADIUS, fiducial_flange=OFFSET, pose_inlier_threshold=0.02)
    # translation-only poses cannot separate the offset from the camera position
    rng = np.random.default_rng(4)
    P_t = P.copy()
    P_t[:, :3, :3] = P[0, :3, :3]
    centers = transform_points(invert(T_bc), np.einsum("kij,j->ki", P_t[:, :3, :3], OFFSET) + P_t[:, :3, 3])
    centers += rng.normal(0, 1e-4, centers.shape)
    with pytest.raises(DegenerateData, match="orientation spread of the flange poses"):
        solve_eye_to_hand(centers, P_t, None)
    # ... which is fine when the offset is known
    res = solve_eye_to_hand(centers, P_t, OFFSET)
    assert np.linalg.norm(res.T_base_camera[:3, 3] - T_bc[:3, 3]) < 1e-3


def test_fits_to_file_and_back(tmp_path: Path) -> None:
    """Hand-eye, pivot and task fits → fit data + calibration file → load_calibration: same transforms."""
    T_bc, _, clouds, reported = scene(5)
    he = fit_hand_eye(clouds, reported, RADIUS, fiducial_flange=OFFSET)
    rng = np.random.default_rng(5)
    tip, pivot = np.array([0.0, 0.001, 0.15]), np.array([0.5, 0.0, 0.1])
    piv_poses = []
    for _ in range(10):
        R = (
            Rotation.from_rotvec(rng.normal(0, 0.3, 3)) * Rotation.from_euler("x", 180, degrees=True)
        ).as_matrix()
        piv_poses.append(make_transform(R, pivot - R @ tip))
    pv = fit_pivot(np.array(piv_poses))
    T_bt = make_transform(Rotation.from_euler("z", 0.3).as_matrix(), [0.5, 0.1, 0.05])
    grid = np.c_[rng.uniform(-0.1, 0.1, (10, 2)), np.zeros(10)]
    tf = fit_task_frame(T_bt[:3, 3], transform_points(T_bt, [0.1, 0, 0]), transform_points(T_bt, grid))

    path = tmp_path / "bench.json"
    now = datetime(2025, 6, 1, 8, 0, tzinfo=timezone.utc)
    records = {}
    for name, method, fname, matrix, residuals, arrays in (
        (
            TransformName.T_BASE_CAMERA,
            CalibrationMethod(he.method.value),
            "handeye.npz",
            he.T_base_camera,
            he.residuals,
            he.data_arrays(clouds),
        ),
        (
            TransformName.T_FLANGE_TCP,
            CalibrationMethod.PIVOT,
            "pivot.npz",
            pv.T_flange_tcp(),
            pv.residuals,
            pv.data_arrays(),
        ),
        (
            TransformName.T_BASE_TASK,
            CalibrationMethod.TOUCHED_POINTS,
            "task.npz",
            tf.T_base_task,
            tf.residuals,
            tf.data_arrays(),
        ),
    ):
        data = data_dir(path) / fname
        sha = save_fit_data(data, arrays)
        records[name.value] = CalibratedTransform(
            name=name,
            matrix=matrix,
            method=method,
            date=now,
            residuals=residuals,
            bounds=ResidualBounds(rms=1.5e-3, max=4e-3),
            data_path=data,
            data_sha256=sha,
        )
    cam = CameraCalibration(
        serial="sim-d405", depth_scale=1e-4, intrinsics=(StreamIntrinsics(W, H, FX, FY, PPX, PPY),)
    )
    save_calibration(path, Calibration(cell="sim", robot_model="med7", camera=cam, **records))
    cal = load_calibration(
        path,
        expected_serial="sim-d405",
        expected_robot="med7",
        now=now + timedelta(days=1),
        max_age=timedelta(days=30),
        resolution=(W, H),
    )
    assert np.linalg.norm(cal.T_base_camera.matrix[:3, 3] - T_bc[:3, 3]) < 1e-3
    np.testing.assert_allclose(cal.T_flange_tcp.matrix[:3, 3], tip, atol=1e-9)
    np.testing.assert_allclose(cal.T_base_task.matrix, T_bt, atol=1e-9)
    # the stored data re-run the fit to the same answer
    d = np.load(data_dir(path) / "handeye.npz")
    again = fit_hand_eye(
        [d[f"cloud_{k}"] for k in range(15)], d["T_base_flange"], RADIUS, fiducial_flange=OFFSET
    )
    assert np.linalg.norm(again.T_base_camera[:3, 3] - he.T_base_camera[:3, 3]) < 1e-4
