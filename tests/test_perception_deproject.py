"""Deprojection against librealsense itself (``rs2_deproject_pixel_to_point``, and ``rs.pointcloud`` fed
through a real ``rs.software_device``); raw depth limits; unsupported distortion refused."""

from __future__ import annotations

import numpy as np
import pyrealsense2 as rs
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.camera import CameraIntrinsics, DepthFrame
from runtime.perception import (
    SUPPORTED_DISTORTION_MODELS,
    NonFiniteInput,
    UnsupportedDistortion,
    deproject,
    normalized_rays,
    raw_depth_limits,
)

W, H = 848, 480
COEFFS = (0.08, -0.04, 0.002, -0.0015, 0.01)
RS_MODEL = {
    "none": rs.distortion.none,
    "brown_conrady": rs.distortion.brown_conrady,
    "inverse_brown_conrady": rs.distortion.inverse_brown_conrady,
}


def intrinsics(model: str = "none", coeffs: tuple[float, ...] = (0.0,) * 5) -> CameraIntrinsics:
    return CameraIntrinsics(
        width=W, height=H, fx=426.6, fy=425.9, ppx=434.6, ppy=242.0, model=model, coeffs=tuple(coeffs)
    )


def rs_intrinsics(ci: CameraIntrinsics) -> rs.intrinsics:
    i = rs.intrinsics()
    i.width, i.height, i.fx, i.fy, i.ppx, i.ppy = ci.width, ci.height, ci.fx, ci.fy, ci.ppx, ci.ppy
    i.model = RS_MODEL[ci.model]
    i.coeffs = list(ci.coeffs)
    return i


def depth_image(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.integers(700, 5000, size=(H, W)).astype(np.uint16)
    d[rng.random((H, W)) < 0.1] = 0  # holes
    return d


@pytest.mark.parametrize("model", list(SUPPORTED_DISTORTION_MODELS))
def test_matches_rs2_deproject_pixel_to_point(model: str) -> None:
    ci = intrinsics(model, COEFFS if model != "none" else (0.0,) * 5)
    ri = rs_intrinsics(ci)
    rays = normalized_rays(ci)
    rng = np.random.default_rng(1)
    for u, v in zip(rng.integers(0, W, 400), rng.integers(0, H, 400), strict=True):
        ref = rs.rs2_deproject_pixel_to_point(ri, [float(u), float(v)], 1.0)
        assert rays[v * W + u] == pytest.approx(ref[:2], abs=2e-6), (model, u, v)


def run_rs_pointcloud(ci: CameraIntrinsics, depth: np.ndarray) -> np.ndarray:
    """Feed ``depth`` through a software_device depth sensor and librealsense's pointcloud block."""
    dev = rs.software_device()
    sensor = dev.add_sensor("Depth")
    vs = rs.video_stream()
    vs.type, vs.index, vs.uid = rs.stream.depth, 0, 0
    vs.width, vs.height, vs.fps, vs.bpp, vs.fmt = W, H, 30, 2, rs.format.z16
    vs.intrinsics = rs_intrinsics(ci)
    profile = sensor.add_video_stream(vs)
    sensor.add_read_only_option(rs.option.depth_units, 1e-4)
    queue = rs.frame_queue(2, keep_frames=True)
    sensor.open(profile)
    sensor.start(queue)
    try:
        f = rs.software_video_frame()
        f.pixels, f.stride, f.bpp = depth, W * 2, 2
        f.timestamp, f.domain, f.frame_number = 0.0, rs.timestamp_domain.hardware_clock, 1
        f.profile, f.depth_units = profile.as_video_stream_profile(), 1e-4
        sensor.on_video_frame(f)
        frame = queue.wait_for_frame(5000).as_depth_frame()
        pts = rs.pointcloud().calculate(frame)
        return np.asanyarray(pts.get_vertices()).view(np.float32).reshape(-1, 3).copy()
    finally:
        sensor.stop()
        sensor.close()


@pytest.mark.parametrize("model", ["none", "inverse_brown_conrady"])
def test_matches_librealsense_pointcloud_through_software_device(model: str) -> None:
    """What a D405 depth stream reports: no distortion (or inverse Brown–Conrady with zero coefficients).

    With non-zero coefficients librealsense 2.59 disagrees with itself (its pointcloud block ignores
    brown_conrady and applies inverse_brown_conrady in closed form, while ``rs2_deproject_pixel_to_point``
    iterates), so the non-zero cases are checked against ``rs2_deproject_pixel_to_point`` only (above).
    """
    ci = intrinsics(model)
    depth = depth_image(2)
    ref = run_rs_pointcloud(ci, depth)  # (H*W, 3), zeros where depth is 0
    frame = DepthFrame(depth=depth, depth_scale=1e-4, intrinsics=ci, timestamp=0.0)
    got = deproject(frame)
    valid = depth.reshape(-1) > 0
    assert got.shape == (int(valid.sum()), 3) and got.dtype == np.float32
    np.testing.assert_allclose(got, ref[valid], atol=3e-6, rtol=0)


def test_zero_coefficients_are_pinhole_and_principal_point_is_on_axis() -> None:
    pin = normalized_rays(intrinsics())
    for model in ("brown_conrady", "inverse_brown_conrady"):
        assert np.array_equal(normalized_rays(intrinsics(model)), pin)
    ci = CameraIntrinsics(width=9, height=5, fx=100.0, fy=100.0, ppx=4.0, ppy=2.0)
    assert normalized_rays(ci)[2 * 9 + 4].tolist() == [0.0, 0.0]  # pixel (4, 2) = centre of that pixel
    assert normalized_rays(ci)[0].tolist() == [-0.04, -0.02]


def test_coefficients_given_as_a_list_are_accepted() -> None:
    listed = CameraIntrinsics(width=W, height=H, fx=426.6, fy=425.9, ppx=434.6, ppy=242.0, coeffs=[0.0] * 5)  # type: ignore[arg-type]
    assert np.array_equal(normalized_rays(listed), normalized_rays(intrinsics()))


def test_depth_range_and_points() -> None:
    depth = depth_image(3)
    frame = DepthFrame(depth=depth, depth_scale=1e-4, intrinsics=intrinsics(), timestamp=0.0)
    pts = deproject(frame, depth_range=(0.1, 0.3))
    raw = depth.reshape(-1)
    keep = (raw >= 1000) & (raw <= 3000)
    assert pts.shape[0] == int(keep.sum())
    np.testing.assert_array_equal(pts[:, 2], raw[keep].astype(np.float32) * np.float32(1e-4))


@pytest.mark.parametrize("model", ["kannala_brandt4", "ftheta", "modified_brown_conrady", "fisheye"])
def test_unsupported_models_are_refused_with_the_valid_options(model: str) -> None:
    with pytest.raises(UnsupportedDistortion) as e:
        normalized_rays(intrinsics(model, COEFFS))
    assert e.value.model == model
    for name in SUPPORTED_DISTORTION_MODELS:
        assert name in str(e.value)


def test_non_finite_coefficients_are_refused() -> None:
    with pytest.raises(NonFiniteInput) as e:
        normalized_rays(intrinsics("inverse_brown_conrady", (0.1, float("nan"), 0.0, 0.0, float("inf"))))
    assert (e.value.array, e.value.count) == ("intrinsics.coeffs", 2)


@settings(max_examples=200, deadline=None)
@given(
    st.sampled_from([1e-4, 9.999999747378752e-05, 1e-3, 2.5e-4]),
    st.floats(1e-3, 3.0),
    st.floats(0.0, 3.0),
)
def test_raw_depth_limits_are_the_exact_integer_interval(scale: float, d_min: float, span: float) -> None:
    d_max = d_min + span
    lo, hi = raw_depth_limits(scale, d_min, d_max)
    assert lo >= 1 and lo * scale >= d_min and (lo == 1 or (lo - 1) * scale < d_min)
    if hi < 65535:
        assert (hi + 1) * scale > d_max
    if hi >= lo:
        assert hi * scale <= d_max
