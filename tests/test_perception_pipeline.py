"""The perception pipeline end to end on analytically rendered depth frames (table, tissue with a lifted far
half, a bump): exactly 256 task-frame points on the tissue, bit-identical reruns, typed refusals with counts."""

from __future__ import annotations

import dataclasses
import hashlib
import subprocess
import sys

import numpy as np
import numpy.typing as npt
import pytest
from scipy.spatial import cKDTree

from hardware.camera import CameraIntrinsics, DepthFrame
from runtime.perception import (
    CropBox,
    EmptyCrop,
    GridOutlierFilter,
    InvalidTransform,
    NonFiniteInput,
    Perception,
    PerceptionSettings,
    PerceptionStage,
    TooFewPoints,
    UnsupportedDistortion,
    deproject,
    perceive,
)

INTR = CameraIntrinsics(width=848, height=480, fx=426.6, fy=426.6, ppx=434.6, ppy=242.0)
SCALE = 1e-4
SLOPE = 0.6  # far half of the tissue: z = 0.030 + SLOPE * (-0.45 - y), up to 0.09 at the far edge
BUMP_C, BUMP_R = np.array([0.03, -0.40, 0.010]), 0.03  # sphere; its cap rises 1 cm above the tissue


def look_at(eye: npt.ArrayLike, target: npt.ArrayLike) -> np.ndarray:
    """T_task_camera of an optical frame (z forward, x right, y down) at ``eye`` facing ``target``."""
    eye = np.asarray(eye, dtype=np.float64)
    f = np.asarray(target, dtype=np.float64) - eye
    f /= np.linalg.norm(f)
    x = np.cross(f, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(f, x), f, eye
    return T


T_NOMINAL = look_at([0.0, -0.20, 0.25], [0.0, -0.45, 0.03])  # ~0.33 m from the tissue centre


def tissue_height(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Analytic top surface over the tissue [m] (task frame)."""
    h = np.where(y >= -0.45, 0.030, 0.030 + SLOPE * (-0.45 - y))
    r2 = (x - BUMP_C[0]) ** 2 + (y - BUMP_C[1]) ** 2
    cap = BUMP_C[2] + np.sqrt(np.maximum(BUMP_R**2 - r2, 0.0))
    return np.maximum(h, np.where(r2 < BUMP_R**2, cap, -np.inf))


def render(T: np.ndarray = T_NOMINAL, noise: float = 0.0005, seed: int = 0) -> DepthFrame:
    """Planar depth of the scene (ray–plane and ray–sphere intersections), uint16 units of 1e-4 m."""
    u, v = np.meshgrid(np.arange(INTR.width, dtype=np.float64), np.arange(INTR.height, dtype=np.float64))
    rc = np.stack([(u - INTR.ppx) / INTR.fx, (v - INTR.ppy) / INTR.fy, np.ones_like(u)])
    d = np.einsum("ij,jhw->ihw", T[:3, :3], rc)
    c = T[:3, 3]
    best = np.full(u.shape, np.inf)

    def plane(n: np.ndarray, off: float, inside) -> None:
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (off - n @ c) / np.einsum("i,ihw->hw", n, d)
        p = c[:, None, None] + s * d
        ok = (s > 0) & inside(p) & (s < best)
        best[ok] = s[ok]

    plane(np.array([0.0, 0.0, 1.0]), 0.025, lambda p: (abs(p[0]) < 0.3) & (abs(p[1] + 0.45) < 0.3))
    plane(np.array([0.0, 0.0, 1.0]), 0.030, lambda p: (abs(p[0]) <= 0.1) & (p[1] >= -0.45) & (p[1] <= -0.35))
    n = np.array([0.0, SLOPE, 1.0])
    plane(n, 0.030 - SLOPE * 0.45, lambda p: (abs(p[0]) <= 0.1) & (p[1] < -0.45) & (p[1] >= -0.55))
    oc = c - BUMP_C
    b = np.einsum("ihw,i->hw", d, oc)
    a = np.einsum("ihw,ihw->hw", d, d)
    disc = b * b - a * (oc @ oc - BUMP_R**2)
    with np.errstate(invalid="ignore"):
        s = (-b - np.sqrt(disc)) / a
    ok = (disc > 0) & (s > 0) & (s < best) & ((c[2] + s * d[2]) > 0.030)
    best[ok] = s[ok]
    rng = np.random.default_rng(seed)
    finite = np.isfinite(best)
    z = np.where(finite, best, 0.0) + noise * (np.where(finite, best, 0.0) / 0.3) ** 2 * rng.standard_normal(u.shape)
    z[~finite | (z < 0.07) | (z > 0.5)] = 0.0
    raw = np.round(z / SCALE).astype(np.uint16)
    return DepthFrame(depth=raw, depth_scale=SCALE, intrinsics=INTR, timestamp=12.5, frame_number=7)


FRAME = render()


def _surface_tree() -> cKDTree:
    """The analytic tissue surface sampled every 0.25 mm (plus the bump's flanks), as a k-d tree."""
    g = np.arange(-0.1, 0.1 + 1e-9, 2.5e-4)
    x, y = np.meshgrid(g, g - 0.45)
    top = np.stack([x.ravel(), y.ravel(), tissue_height(x.ravel(), y.ravel())], axis=1)
    th, ph = np.meshgrid(np.linspace(0, np.pi / 2, 400), np.linspace(0, 2 * np.pi, 1600))
    sphere = BUMP_C + BUMP_R * np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    sphere = sphere.reshape(-1, 3)
    return cKDTree(np.vstack([top, sphere[sphere[:, 2] > 0.030]]))


SURFACE = _surface_tree()


def residual(points: np.ndarray) -> np.ndarray:
    """Distance of task-frame points to the analytic tissue surface [m] (±0.2 mm sampling)."""
    return SURFACE.query(points.astype(np.float64))[0]


def test_exactly_256_points_on_the_tissue_in_the_task_frame() -> None:
    perc = Perception(PerceptionSettings(), T_NOMINAL)
    cloud = perc.perceive(FRAME)
    pts = cloud.points
    assert pts.shape == (256, 3) and pts.dtype == np.float32 and not pts.flags.writeable
    assert len(np.unique(pts, axis=0)) == 256
    assert PerceptionSettings().crop.contains_points(pts).all()
    r = residual(pts)
    assert np.median(r) < 5e-4 and r.max() < 3.5e-3  # depth noise 0.5–0.6 mm std per pixel
    c = cloud.counts
    assert c.valid_pixels > c.in_crop > c.after_voxel >= c.after_outliers >= c.sampled == 256
    assert c.in_crop > 30000  # the tissue fills a good part of the view
    assert (cloud.timestamp, cloud.frame_number) == (12.5, 7)
    assert cloud.timings.total >= cloud.timings.sampling > 0.0


def test_the_sample_covers_the_tissue() -> None:
    """Every tissue pixel (dense reference: deproject → T → crop) lies within 15 mm of a sample."""
    cam = deproject(FRAME, (0.07, 0.5)).astype(np.float64)
    task = cam @ T_NOMINAL[:3, :3].T + T_NOMINAL[:3, 3]
    dense = task[PerceptionSettings().crop.contains_points(task)]
    pts = Perception(PerceptionSettings(), T_NOMINAL).perceive(FRAME).points
    d, _ = cKDTree(pts.astype(np.float64)).query(dense)
    assert d.max() < 0.015
    # both the lifted far half and the bump are represented
    assert (pts[:, 1] < -0.50).sum() > 20
    assert (np.hypot(pts[:, 0] - BUMP_C[0], pts[:, 1] - BUMP_C[1]) < 0.02).sum() >= 3


def test_bit_identical_reruns_paths_and_processes() -> None:
    s = PerceptionSettings()
    a = Perception(s, T_NOMINAL).perceive(FRAME)
    perc = Perception(s, T_NOMINAL)
    b, c = perc.perceive(FRAME), perc.perceive(render())  # cached footprint, re-rendered identical frame
    d = perceive(FRAME, T_NOMINAL, s)  # no footprint: every valid pixel
    for other in (b, c, d):
        assert np.array_equal(a.points, other.points) and a.counts == other.counts
    code = (
        "import hashlib, sys; sys.path.insert(0, '.');"
        "from tests.test_perception_pipeline import FRAME, T_NOMINAL;"
        "from runtime.perception import Perception, PerceptionSettings;"
        "p = Perception(PerceptionSettings(), T_NOMINAL).perceive(FRAME).points;"
        "print(hashlib.sha256(p.tobytes()).hexdigest())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.strip() == hashlib.sha256(a.points.tobytes()).hexdigest()


def test_footprint_is_conservative_on_random_depths() -> None:
    """Random depths everywhere: the footprint path keeps exactly the in-crop points of the full path."""
    rng = np.random.default_rng(3)
    raw = rng.integers(0, 5000, size=(INTR.height, INTR.width)).astype(np.uint16)
    frame = DepthFrame(depth=raw, depth_scale=SCALE, intrinsics=INTR, timestamp=0.0)
    s = PerceptionSettings(voxel_size=None, outliers=None, n_points=64, min_points=64)
    a = Perception(s, T_NOMINAL).perceive(frame)
    b = Perception(s, T_NOMINAL, cache_footprint=False).perceive(frame)
    assert a.counts == b.counts and a.counts.in_crop > 1000
    assert np.array_equal(a.points, b.points)


def test_camera_frame_points_give_the_same_cloud_up_to_rounding() -> None:
    perc = Perception(PerceptionSettings(), T_NOMINAL)
    a = perc.perceive(FRAME)
    b = perc.perceive_points(deproject(FRAME), timestamp=1.0, frame_number=3)
    assert abs(a.counts.in_crop - b.counts.in_crop) <= 5
    assert a.counts.valid_pixels == b.counts.valid_pixels
    d, _ = cKDTree(a.points.astype(np.float64)).query(b.points.astype(np.float64))
    assert np.median(d) < 1e-3 and residual(b.points).max() < 3.5e-3
    assert (b.timestamp, b.frame_number) == (1.0, 3)


def with_flying_pixels(frame: DepthFrame, count: int, seed: int) -> DepthFrame:
    """Replace ``count`` tissue pixels by depths 2–6 cm in front of the surface (isolated flying pixels)."""
    rng = np.random.default_rng(seed)
    task = deproject(frame).astype(np.float64) @ T_NOMINAL[:3, :3].T + T_NOMINAL[:3, 3]
    on_tissue = np.flatnonzero(frame.depth.reshape(-1) > 0)[PerceptionSettings().crop.contains_points(task)]
    pick = rng.choice(on_tissue, count, replace=False)
    raw = frame.depth.copy().reshape(-1)
    raw[pick] -= rng.integers(200, 600, count).astype(np.uint16)
    return dataclasses.replace(frame, depth=raw.reshape(frame.depth.shape))


def test_outlier_filter_keeps_flying_pixels_out_of_the_sample() -> None:
    frame = with_flying_pixels(FRAME, 300, seed=1)
    clean = Perception(PerceptionSettings(), T_NOMINAL).perceive(frame)
    assert residual(clean.points).max() < 3.5e-3
    removed = clean.counts.after_voxel - clean.counts.after_outliers
    assert 250 <= removed <= 320  # about the 300 flying pixels, and hardly any tissue
    # without the filter, farthest-point sampling goes straight for the flying pixels
    raw = Perception(PerceptionSettings(outliers=None), T_NOMINAL).perceive(frame)
    assert (residual(raw.points) > 0.01).sum() >= 50


def test_refuses_a_frame_without_depth() -> None:
    frame = dataclasses.replace(FRAME, depth=np.zeros_like(FRAME.depth))
    with pytest.raises(TooFewPoints) as e:
        Perception(PerceptionSettings(), T_NOMINAL).perceive(frame)
    assert (e.value.stage, e.value.count, e.value.minimum) == (PerceptionStage.DEPTH, 0, 512)


def test_refuses_an_empty_crop_with_the_count_and_the_box() -> None:
    away = T_NOMINAL.copy()
    away[0, 3] += 1.0  # calibration off by a metre: every point of the scene lands beside the box
    frame = FRAME
    with pytest.raises(EmptyCrop) as e:
        Perception(PerceptionSettings(), away).perceive(frame)
    n_valid = int(((frame.depth >= 700) & (frame.depth <= 5000)).sum())
    assert e.value.valid_points == n_valid > 100000
    assert (e.value.box_min, e.value.box_max) == ((-0.12, -0.57, 0.027), (0.12, -0.33, 0.15))
    assert f"0 of {n_valid}" in str(e.value)


@pytest.mark.parametrize(
    ("settings", "stage"),
    [
        (PerceptionSettings(crop=CropBox(min=(-0.005, -0.405, 0.0), max=(0.005, -0.395, 0.1))), "crop"),
        (PerceptionSettings(voxel_size=0.02, sampling_grid=None), "voxel"),
        (PerceptionSettings(outliers=GridOutlierFilter(cell_size=0.001, min_neighbours=200)), "outliers"),
    ],
)
def test_refuses_too_few_points_naming_the_stage(settings: PerceptionSettings, stage: str) -> None:
    with pytest.raises(TooFewPoints) as e:
        Perception(settings, T_NOMINAL).perceive(FRAME)
    assert e.value.stage is PerceptionStage(stage)
    assert 0 <= e.value.count < e.value.minimum == 512
    assert f"'{stage}': {e.value.count} < minimum 512" in str(e.value)


def test_refuses_bad_calibration_and_bad_inputs() -> None:
    s = PerceptionSettings()
    bad = T_NOMINAL.copy()
    bad[1, 3] = np.nan
    with pytest.raises(NonFiniteInput) as e:
        Perception(s, bad)
    assert (e.value.array, e.value.count) == ("T_task_camera", 1)
    scaled = T_NOMINAL.copy()
    scaled[:3, :3] *= 1.01
    with pytest.raises(InvalidTransform, match="rotation"):
        Perception(s, scaled)
    mirrored = T_NOMINAL.copy()
    mirrored[:3, 0] *= -1.0
    with pytest.raises(InvalidTransform, match="determinant"):
        Perception(s, mirrored)
    with pytest.raises(InvalidTransform, match="shape"):
        Perception(s, np.eye(3))
    pts = deproject(FRAME)
    pts[::1000, 0] = np.nan
    with pytest.raises(NonFiniteInput) as e:
        Perception(s, T_NOMINAL).perceive_points(pts)
    assert (e.value.array, e.value.count) == ("points_camera", len(pts[::1000]))
    fisheye = dataclasses.replace(
        FRAME, intrinsics=dataclasses.replace(INTR, model="kannala_brandt4", coeffs=(0.1, 0.0, 0.0, 0.0, 0.0))
    )
    with pytest.raises(UnsupportedDistortion, match="inverse_brown_conrady"):
        Perception(s, T_NOMINAL).perceive(fisheye)


def test_the_sampling_grid_gives_cell_centroids_of_the_filtered_points() -> None:
    """With a sampling grid, every output point is the mean of the filtered points in one grid cell (so
    farthest-point sampling chooses among ≈ cell-spaced, denoised surface points), and the count is reported."""
    s = PerceptionSettings()
    g = s.sampling_grid
    assert g is not None
    cloud = Perception(s, T_NOMINAL).perceive(FRAME)
    c = cloud.counts
    assert c.after_outliers > c.after_grid > c.sampled == 256
    # reference: the filtered points (no grid, every point kept), averaged per cell by hand
    everything = dataclasses.replace(s, sampling_grid=None, n_points=c.after_outliers, min_points=c.after_outliers)
    pts = Perception(everything, T_NOMINAL).perceive(FRAME).points.astype(np.float64)
    cell = np.floor((pts - np.asarray(s.crop.min)) / g).astype(np.int64)
    keys, inverse = np.unique(cell, axis=0, return_inverse=True)
    sums = np.zeros((len(keys), 3))
    np.add.at(sums, inverse.ravel(), pts)
    centroids = sums / np.bincount(inverse.ravel())[:, None]
    assert len(keys) == c.after_grid
    d, _ = cKDTree(centroids).query(cloud.points.astype(np.float64))
    assert d.max() < 1e-5  # float32 rounding
    assert residual(cloud.points).max() < 3.5e-3


def test_too_few_grid_cells_is_a_refusal_at_the_grid_stage() -> None:
    with pytest.raises(TooFewPoints) as e:
        Perception(PerceptionSettings(sampling_grid=0.05), T_NOMINAL).perceive(FRAME)
    assert e.value.stage is PerceptionStage.GRID and e.value.minimum == 256 and 0 < e.value.count < 256
    assert f"'grid': {e.value.count} < minimum 256" in str(e.value)
