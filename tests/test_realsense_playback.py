"""The RealSense driver plays back a .db3 recorded from the virtual D405 and yields the renderer's cloud.

Also: the post-processing chain runs librealsense's blocks in the documented order, and the live path reports
missing devices clearly (this machine has no camera attached, so that path is exercised for real).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyrealsense2 as rs
import pytest

from hardware.camera import DepthFrame
from hardware.depth_filters import (
    DepthFilterChain,
    DepthFilterSettings,
    FilterStage,
    frame_to_depth_frame,
)
from hardware.errors import DeviceNotFoundError, HardwareError
from hardware.realsense import RealSenseCamera, RecordingEndedError, attached_serials
from sim_mock.cell_geometry import NOMINAL_INTRINSICS, NOMINAL_T_TASK_CAMERA
from sim_mock.scene import Scene, generate_scene
from sim_mock.scene_params import SceneParams
from sim_mock.virtual_d405 import DepthRenderer, VirtualD405

NOISE = 0.0005
FILTERS = DepthFilterSettings()  # the cell default: spatial filter on


def task_cloud(frame: DepthFrame) -> np.ndarray:
    """Deprojected pixels of ``frame`` [m], task frame, shape (H, W, 3); NaN where there is no depth."""
    intr = frame.intrinsics
    z = np.where(frame.depth > 0, frame.depth_m().astype(np.float64), np.nan)
    v, u = np.mgrid[0 : intr.height, 0 : intr.width]
    cam = np.stack([(u - intr.ppx) / intr.fx * z, (v - intr.ppy) / intr.fy * z, z], axis=-1)
    return cam @ NOMINAL_T_TASK_CAMERA[:3, :3].T + NOMINAL_T_TASK_CAMERA[:3, 3]


@pytest.fixture(scope="module")
def scene() -> Scene:
    return generate_scene(SceneParams(seed=21))


@pytest.fixture(scope="module")
def recorded(scene: Scene, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[DepthFrame]]:
    path = tmp_path_factory.mktemp("rec") / "virtual_d405.db3"
    with VirtualD405(scene, noise_std=NOISE, dropout=0.02, seed=5, filters=FILTERS, record_to=path) as cam:
        frames = [cam.read() for _ in range(3)]
    assert path.is_file() and path.stat().st_size > 0
    return path, frames


def test_playback_yields_the_virtual_cameras_frames(recorded: tuple[Path, list[DepthFrame]]) -> None:
    path, live = recorded
    with RealSenseCamera(recording=path, filters=FILTERS) as cam:
        assert cam.serial == "sim-d405"
        assert cam.depth_scale == pytest.approx(1e-4, rel=1e-6)
        assert cam.intrinsics.width == 848 and cam.intrinsics.height == 480
        assert cam.intrinsics.fx == pytest.approx(NOMINAL_INTRINSICS.fx, abs=1e-4)
        assert cam.intrinsics.ppx == pytest.approx(NOMINAL_INTRINSICS.ppx, abs=1e-4)
        played = [cam.read(timeout_s=2.0) for _ in range(3)]
        with pytest.raises(RecordingEndedError):
            cam.read(timeout_s=2.0)
    for a, b in zip(live, played, strict=True):
        assert b.frame_number == a.frame_number
        assert b.timestamp == pytest.approx(a.timestamp, abs=1e-6)
        assert b.intrinsics == a.intrinsics and b.depth_scale == a.depth_scale
        assert np.array_equal(a.depth, b.depth)  # same raw frames through the same processing code


def test_played_back_cloud_matches_the_renderer_within_noise(
    scene: Scene, recorded: tuple[Path, list[DepthFrame]]
) -> None:
    path, _ = recorded
    truth = DepthRenderer(scene, NOMINAL_T_TASK_CAMERA, NOMINAL_INTRINSICS).planar_depth().astype(np.float64)
    ok_truth = np.isfinite(truth) & (truth >= 0.07) & (truth <= 0.5)
    truth = np.where(ok_truth, truth, np.nan)
    v, u = np.mgrid[0:480, 0:848]
    x = (u - NOMINAL_INTRINSICS.ppx) / NOMINAL_INTRINSICS.fx
    y = (v - NOMINAL_INTRINSICS.ppy) / NOMINAL_INTRINSICS.fy
    ref = np.stack([x * truth, y * truth, truth], axis=-1) @ NOMINAL_T_TASK_CAMERA[:3, :3].T
    ref = ref + NOMINAL_T_TASK_CAMERA[:3, 3]
    # the recording holds the raw frames: play it back without post-processing -> exactly the noise model
    with RealSenseCamera(recording=path, filters=DepthFilterSettings(spatial=False)) as cam:
        raw = cam.read(timeout_s=2.0)
    cloud = task_cloud(raw)
    both = ok_truth & (raw.depth > 0)
    assert both.sum() > 0.95 * ok_truth.sum()  # 2 % dropout (+ range-gate flicker at the far border)
    err = cloud[both] - ref[both]
    dist = np.linalg.norm(err, axis=1)
    sigma = NOISE * (truth[both] / 0.3) ** 2 * np.sqrt(1 + x[both] ** 2 + y[both] ** 2)  # along the ray
    assert 0.9 < np.std(dist / sigma * np.sign(raw.depth_m()[both] - truth[both])) < 1.1
    assert np.percentile(dist / sigma, 99.9) < 4.0
    assert np.max(np.abs(np.mean(err, axis=0))) < 3e-5  # unbiased
    # with the cell's default post-processing (spatial filter): the same cloud within the noise, smoother
    with RealSenseCamera(recording=path, filters=FILTERS) as cam:
        filtered = cam.read(timeout_s=2.0)
    both_f = ok_truth & (filtered.depth > 0)
    err_f = task_cloud(filtered)[both_f] - ref[both_f]
    sigma_f = NOISE * (truth[both_f] / 0.3) ** 2
    dz_raw = raw.depth_m()[both] - truth[both]
    dz_f = filtered.depth_m()[both_f] - truth[both_f]
    assert np.std(dz_f) < 0.8 * np.std(dz_raw)  # the filter removes noise ...
    assert np.max(np.abs(np.mean(err_f, axis=0))) < np.median(sigma_f)  # ... its bias (~0.3 mm) stays < sigma


def test_filter_stages_run_in_the_documented_order() -> None:
    every = DepthFilterSettings(decimation=2, disparity=True, spatial=True, temporal=True, hole_filling=True)
    assert every.stages() == (
        FilterStage.DECIMATION,
        FilterStage.THRESHOLD,
        FilterStage.DEPTH_TO_DISPARITY,
        FilterStage.SPATIAL,
        FilterStage.TEMPORAL,
        FilterStage.DISPARITY_TO_DEPTH,
        FilterStage.HOLE_FILLING,
    )
    assert DepthFilterSettings(spatial=False).stages() == (FilterStage.THRESHOLD,)


def raw_frames(path: Path) -> list[DepthFrame]:
    """Every raw frame of ``path`` through the chain, through the blocks by hand, and in a swapped order."""
    cfg = rs.config()
    cfg.enable_device_from_file(str(path), repeat_playback=False)
    pipe = rs.pipeline()
    profile = pipe.start(cfg)
    profile.get_device().as_playback().set_real_time(False)
    settings = DepthFilterSettings(
        decimation=2,
        disparity=True,
        spatial=True,
        spatial_alpha=0.6,
        spatial_delta=10,
        temporal=True,
        hole_filling=True,
        min_depth=0.07,
        max_depth=0.45,
    )
    chain = DepthFilterChain(settings)
    dec = rs.decimation_filter()
    dec.set_option(rs.option.filter_magnitude, 2)
    spatial = rs.spatial_filter()
    spatial.set_option(rs.option.filter_smooth_alpha, 0.6)
    spatial.set_option(rs.option.filter_smooth_delta, 10)
    by_hand = [
        dec,
        rs.threshold_filter(0.07, 0.45),
        rs.disparity_transform(True),
        spatial,
        rs.temporal_filter(),
        rs.disparity_transform(False),
        rs.hole_filling_filter(),
    ]
    swapped = [
        dec,
        rs.threshold_filter(0.07, 0.45),
        rs.hole_filling_filter(),
        rs.disparity_transform(True),
        rs.spatial_filter(),
        rs.temporal_filter(),
        rs.disparity_transform(False),
    ]
    out: list[DepthFrame] = []
    try:
        while True:
            ok, fs = pipe.try_wait_for_frames(500)
            if not ok:
                break
            raw = fs.get_depth_frame()
            a = frame_to_depth_frame(chain.process(raw))
            f, g = raw, raw
            for block in by_hand:
                f = block.process(f)
            for block in swapped:
                g = block.process(g)
            out.extend([a, frame_to_depth_frame(f), frame_to_depth_frame(g)])
    finally:
        pipe.stop()
    return out


def test_chain_equals_librealsense_blocks_in_that_order(recorded: tuple[Path, list[DepthFrame]]) -> None:
    path, _ = recorded
    out = raw_frames(path)
    assert len(out) == 9
    for i in range(0, 9, 3):
        chain, by_hand, swapped = out[i : i + 3]
        assert chain.depth.shape == (240, 424)  # decimated, with the intrinsics read from the frame
        assert chain.intrinsics.fx == pytest.approx(NOMINAL_INTRINSICS.fx / 2, rel=1e-3)
        assert np.array_equal(chain.depth, by_hand.depth)
        assert not np.array_equal(chain.depth, swapped.depth)  # so the comparison can see an order change
        d = chain.depth[chain.depth > 0] * 1e-4
        assert d.max() <= 0.45 + 1e-4


def test_missing_sources_are_reported_clearly(tmp_path: Path) -> None:
    with pytest.raises(DeviceNotFoundError, match="does not exist"):
        RealSenseCamera(recording=tmp_path / "nope.db3").connect()
    with pytest.raises(HardwareError, match=r"\.db3"):
        RealSenseCamera(recording=tmp_path / "old.bag")
    attached = attached_serials()
    with pytest.raises(DeviceNotFoundError, match="no RealSense with serial 'not-a-serial'; attached: ") as e:
        RealSenseCamera(serial="not-a-serial").connect()
    for s in attached:
        assert s in str(e.value)
    with pytest.raises(HardwareError, match="fps"):
        RealSenseCamera(fps=31)
    with pytest.raises(HardwareError, match="RealSense depth mode: 1280x720 at 90 fps is not a depth mode of the D405"):
        RealSenseCamera(width=1280, height=720, fps=90)  # refused when built, not at pipeline.start()
    RealSenseCamera(width=1280, height=720, fps=30)
    RealSenseCamera(recording=tmp_path / "any.db3", width=1280, height=720, fps=90)  # a recording streams its own
