"""The virtual D405: planar depth, depth units, range gate, noise, and the round trip through librealsense."""

from __future__ import annotations

import numpy as np
import pyrealsense2 as rs
import pytest

from hardware.camera import Camera, CameraIntrinsics
from hardware.depth_filters import DepthFilterSettings
from hardware.errors import NotConnectedError
from sim_mock.cell_geometry import (
    D405_DEPTH_SCALE,
    NOMINAL_INTRINSICS,
    NOMINAL_T_TASK_CAMERA,
    TABLE_Z,
    TISSUE_TOP_Z,
    look_at,
)
from sim_mock.scene import Scene, generate_scene
from sim_mock.scene_params import SceneParams
from sim_mock.virtual_d405 import DepthRenderer, VirtualD405, render_depth

NO_FILTERS = DepthFilterSettings(spatial=False)
SMALL = CameraIntrinsics(width=320, height=240, fx=190.5, fy=191.25, ppx=161.3, ppy=118.7)


@pytest.fixture(scope="module")
def scene() -> Scene:
    return generate_scene(SceneParams(seed=4))


def looking_down(height: float, x: float = 0.0, y: float = -0.25) -> np.ndarray:
    """Camera ``height`` [m] above the table at (x, y), optical axis straight down; the default (x, y) is the
    bare table between the tissue's near edge and the table's edge."""
    return look_at([x, y, TABLE_Z + height], [x, y, TABLE_Z], up=[0.0, 1.0, 0.0])


def test_depth_is_planar_not_ray_length(scene: Scene) -> None:
    # a camera 0.1 m above the bare table: every pixel reads 0.1 m, also in the corners where the ray is
    # 44 % longer than that
    intr = CameraIntrinsics(width=160, height=120, fx=100.0, fy=100.0, ppx=79.5, ppy=59.5)
    z = DepthRenderer(scene, looking_down(0.1), intr).planar_depth()
    assert np.isfinite(z).all()
    assert np.allclose(z, 0.1, atol=1e-6)
    ray_corner = 0.1 * np.sqrt(1 + (79.5 / 100) ** 2 + (59.5 / 100) ** 2)
    assert ray_corner > 0.1 * 1.4


def test_depth_units_and_quantisation(scene: Scene) -> None:
    r = DepthRenderer(scene, NOMINAL_T_TASK_CAMERA, NOMINAL_INTRINSICS)
    z = r.planar_depth()
    d = r.render(0.0, np.random.default_rng(0))
    assert d.dtype == np.uint16 and d.shape == (480, 848)
    ok = d > 0
    assert ok.mean() > 0.5
    assert np.max(np.abs(d[ok] * D405_DEPTH_SCALE - z[ok])) <= 0.5 * D405_DEPTH_SCALE + 1e-7
    with VirtualD405(scene, noise_std=0.0, filters=NO_FILTERS) as cam:
        assert cam.depth_scale == pytest.approx(1e-4, rel=1e-6)
        frame = cam.read()
    assert frame.depth_scale == pytest.approx(1e-4, rel=1e-6)
    assert np.array_equal(frame.depth, d)


def test_pixels_follow_librealsense_convention(scene: Scene) -> None:
    # deproject noise-free table pixels with librealsense itself: they must land on the table plane
    r = DepthRenderer(scene, NOMINAL_T_TASK_CAMERA, NOMINAL_INTRINSICS)
    d = r.render(0.0, np.random.default_rng(0))
    intr = rs.intrinsics()
    n = NOMINAL_INTRINSICS
    intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy = (
        n.width,
        n.height,
        n.fx,
        n.fy,
        n.ppx,
        n.ppy,
    )
    intr.model, intr.coeffs = rs.distortion.none, [0.0] * 5
    pts = []
    for v in range(400, 480, 8):  # bottom rows of the image: the table in front of the tissue
        for u in range(0, 848, 53):
            if d[v, u]:
                p = rs.rs2_deproject_pixel_to_point(
                    intr, [float(u), float(v)], float(d[v, u]) * D405_DEPTH_SCALE
                )
                pts.append(NOMINAL_T_TASK_CAMERA[:3, :3] @ np.array(p) + NOMINAL_T_TASK_CAMERA[:3, 3])
    pts_a = np.array(pts)
    assert len(pts_a) > 50
    assert np.max(np.abs(pts_a[:, 2] - TABLE_Z)) < 1.2e-4  # quantisation only; half a pixel off gives 0.23 mm


def test_min_and_max_range(scene: Scene) -> None:
    rng = np.random.default_rng(0)
    intr = CameraIntrinsics(width=64, height=48, fx=400.0, fy=400.0, ppx=31.5, ppy=23.5)  # narrow view
    assert np.all(render_depth(scene, looking_down(0.06), intr, 0.0, rng) == 0)  # nearer than 0.07 m
    near = render_depth(scene, looking_down(0.08), intr, 0.0, rng)
    assert np.all(near == 800)
    assert np.all(render_depth(scene, looking_down(0.49), intr, 0.0, rng) == 4900)
    assert np.all(render_depth(scene, looking_down(0.51), intr, 0.0, rng) == 0)  # beyond 0.5 m
    # the nominal view: the tissue lies between the gates, nothing outside them is reported
    d = render_depth(scene, NOMINAL_T_TASK_CAMERA, NOMINAL_INTRINSICS, 0.0, rng)
    valid = d[d > 0] * D405_DEPTH_SCALE
    assert valid.min() >= 0.07 and valid.max() <= 0.5


def test_intrinsics_read_back_from_the_stream(scene: Scene) -> None:
    with VirtualD405(scene, intrinsics=SMALL, filters=NO_FILTERS, serial="virt-42") as cam:
        assert isinstance(cam, Camera)
        got = cam.intrinsics
        frame = cam.read()
    for name in ("width", "height"):
        assert getattr(got, name) == getattr(SMALL, name)
    for name in ("fx", "fy", "ppx", "ppy"):
        assert getattr(got, name) == pytest.approx(getattr(SMALL, name), abs=1e-4)
    assert got.model == "none"
    assert frame.intrinsics == got and frame.serial == "virt-42" and frame.depth.shape == (240, 320)


def test_decimation_runs_inside_librealsense(scene: Scene) -> None:
    with VirtualD405(
        scene, intrinsics=SMALL, filters=DepthFilterSettings(decimation=2, spatial=False)
    ) as cam:
        frame = cam.read()
    assert frame.depth.shape == (120, 160)
    assert frame.intrinsics.width == 160 and frame.intrinsics.fx == pytest.approx(SMALL.fx / 2, rel=1e-3)


def test_noise_is_seeded_and_has_the_documented_size(scene: Scene) -> None:
    def frames(seed: int, noise: float, n: int = 2) -> list[np.ndarray]:
        with VirtualD405(scene, noise_std=noise, seed=seed, filters=NO_FILTERS) as cam:
            return [cam.read().depth for _ in range(n)]

    a, b, c = frames(7, 0.001), frames(7, 0.001), frames(8, 0.001)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], c[0])
    assert not np.array_equal(a[0], a[1])  # fresh noise every frame
    clean = DepthRenderer(scene, NOMINAL_T_TASK_CAMERA, NOMINAL_INTRINSICS).planar_depth()
    ok = (a[0] > 0) & np.isfinite(clean)
    err = a[0][ok] * D405_DEPTH_SCALE - clean[ok]
    expected_sigma = 0.001 * (clean[ok] / 0.3) ** 2
    ratio = np.std(err / expected_sigma)
    assert 0.95 < ratio < 1.05
    assert abs(np.mean(err)) < 2e-5


def test_dropout_and_set_scene(scene: Scene) -> None:
    other = generate_scene(SceneParams(attachment=(0.02, -0.39)))
    with VirtualD405(scene, noise_std=0.0, dropout=0.3, seed=1, filters=NO_FILTERS) as cam:
        holes = cam.read().depth
        cam.dropout = 0.0
        full = cam.read().depth
        cam.set_scene(other)
        moved = cam.read().depth
    frac = 1.0 - (holes > 0).sum() / (full > 0).sum()
    assert 0.27 < frac < 0.33
    assert np.count_nonzero(moved != full) > 1000


def test_read_before_connect_and_after_disconnect(scene: Scene) -> None:
    cam = VirtualD405(scene)
    with pytest.raises(NotConnectedError):
        cam.read()
    with pytest.raises(NotConnectedError):
        _ = cam.intrinsics
    cam.connect()
    cam.connect()  # idempotent
    assert cam.is_connected
    cam.read()
    cam.disconnect()
    cam.disconnect()
    assert not cam.is_connected
    with pytest.raises(NotConnectedError):
        cam.read()


def test_nominal_view_sees_the_attachment_area_and_the_flap(scene: Scene) -> None:
    # every point of the attachment rectangle and the flap's top is visible (not hidden by the flap)
    r = DepthRenderer(scene, NOMINAL_T_TASK_CAMERA, NOMINAL_INTRINSICS)
    z = r.planar_depth()
    T_cam_task = np.linalg.inv(NOMINAL_T_TASK_CAMERA)
    top = scene.top_surface()
    nodes = top.reshape(-1, 3)
    area = nodes[(np.abs(nodes[:, 0]) <= 0.03) & (nodes[:, 1] >= -0.42) & (nodes[:, 1] <= -0.38)]
    flap = top[1:6, 1:-1].reshape(-1, 3)  # near the grasped edge, lifted
    assert len(area) >= 9 and np.all(flap[:, 2] > TISSUE_TOP_Z + 0.02)
    for p in np.concatenate([area, flap]):
        pc = T_cam_task[:3, :3] @ p + T_cam_task[:3, 3]
        u = NOMINAL_INTRINSICS.fx * pc[0] / pc[2] + NOMINAL_INTRINSICS.ppx
        v = NOMINAL_INTRINSICS.fy * pc[1] / pc[2] + NOMINAL_INTRINSICS.ppy
        assert 0 <= u < 848 and 0 <= v < 480
        # the surface seen at that pixel is the probe itself (within 3 mm), not something in front of it
        assert z[int(round(v)), int(round(u))] == pytest.approx(pc[2], abs=3e-3)
