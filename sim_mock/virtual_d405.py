"""The virtual D405: renders the scene's depth and feeds it through librealsense like a real camera.

Rendering (:func:`render_depth`, :class:`DepthRenderer`): open3d ``RaycastingScene``. The pinhole rays are
built here rather than with ``RaycastingScene.create_rays_pinhole``: that helper's rays are unnormalised
(camera-frame z = 1, so ``t_hit`` is the PLANAR depth z, as a D405 reports — checked) but it puts pixel
centres at u + 0.5, while librealsense (and so the runtime's deprojection) puts them at integer u; half a
pixel puts deprojected table points 0.2 mm off the table in the nominal view. Our rays use librealsense's
convention and also have camera-frame z = 1, so t_hit is planar depth.

Noise model (documented, seeded by the caller's ``numpy.random.Generator``):

1. depth-dependent Gaussian: z_meas = z + N(0, σ(z)²), σ(z) = ``noise_std`` · (z / 0.3 m)² — stereo depth
   error grows with the square of the distance; ``noise_std`` is σ at 0.3 m;
2. range gate: z_meas outside [``D405_MIN_RANGE``, ``D405_MAX_RANGE``] = [0.07, 0.5] m reads 0 (no data),
   as do rays that hit nothing;
3. quantisation to depth units of 1e-4 m (round to nearest), uint16;
4. optional dropout: each valid pixel reads 0 with probability ``dropout``.

:class:`VirtualD405` implements :class:`hardware.camera.Camera`. ``connect()`` builds an
``rs.software_device`` with one depth sensor (``depth_units`` = 1e-4 m and a stereo baseline as read-only
options) and one Z16 video stream with the given intrinsics; each ``read()`` renders the current scene,
injects it with ``on_video_frame``, takes it back from librealsense (a frame queue on the sensor) and runs
the SAME :class:`~hardware.depth_filters.DepthFrameProcessor` as the real driver: filters, intrinsics read
from the stream profile, depth scale read from the frame. With ``record_to`` an ``rs.recorder`` writes every
injected (raw) frame to a rosbag2 ``.db3`` that :class:`~hardware.realsense.RealSenseCamera` can play back.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import open3d as o3d
import pyrealsense2 as rs

from hardware.camera import CameraIntrinsics, DepthFrame
from hardware.depth_filters import DepthFilterSettings, DepthFrameProcessor, intrinsics_from_rs
from hardware.device import DeviceContext
from hardware.errors import DeviceTimeoutError, HardwareError, NotConnectedError
from sim_mock.cell_geometry import (
    D405_BASELINE,
    D405_DEPTH_SCALE,
    D405_FPS,
    D405_MAX_RANGE,
    D405_MIN_RANGE,
    NOMINAL_INTRINSICS,
    NOMINAL_T_TASK_CAMERA,
)
from sim_mock.errors import SimError
from sim_mock.scene import Scene

__all__ = ["NOISE_REFERENCE_DEPTH", "CAST_ROWS", "DepthRenderer", "render_depth", "VirtualD405"]

NOISE_REFERENCE_DEPTH = 0.3
"""Depth [m] at which ``noise_std`` is the noise's standard deviation."""

CAST_ROWS = 32
"""Image rows per ray-casting call (bounds how long the renderer holds the GIL at a time, ≈ 3 ms)."""


def _check_pose(T: npt.ArrayLike, name: str) -> npt.NDArray[np.float64]:
    t = np.asarray(T, dtype=np.float64)
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        raise SimError(f"{name} must be a finite (4, 4) transform, got shape {t.shape}")
    r = t[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or not np.allclose(t[3], [0, 0, 0, 1]):
        raise SimError(f"{name} must be a rigid transform (orthonormal rotation, last row 0 0 0 1), got\n{t}")
    return t


def _pinhole_rays(T_task_camera: npt.NDArray[np.float64], intr: CameraIntrinsics) -> npt.NDArray[np.float32]:
    """Rays (origin, direction) in the task frame of every pixel, shape (H, W, 6) float32.

    Pixel (u, v) looks along (x', y', 1) in the camera frame with x' = (u − ppx) / fx, y' = (v − ppy) / fy,
    librealsense's convention (integer pixel coordinates are pixel centres), so the runtime's deprojection of
    the rendered depth lands back on the surface. Directions are NOT normalised: their camera-frame z is 1, so
    the ray parameter t_hit is the planar depth z.
    """
    u = (np.arange(intr.width, dtype=np.float64) - intr.ppx) / intr.fx
    v = (np.arange(intr.height, dtype=np.float64) - intr.ppy) / intr.fy
    cam = np.stack(np.broadcast_arrays(u[None, :], v[:, None], 1.0), axis=-1)  # (H, W, 3)
    dirs = cam @ T_task_camera[:3, :3].T
    origins = np.broadcast_to(T_task_camera[:3, 3], dirs.shape)
    return np.concatenate([origins, dirs], axis=-1).astype(np.float32)


def _check_noise(noise_std: float, dropout: float) -> None:
    if not (math.isfinite(noise_std) and 0.0 <= noise_std <= 0.02):
        raise SimError(f"noise_std must lie in [0, 0.02] m (σ at {NOISE_REFERENCE_DEPTH} m), got {noise_std}")
    if not (math.isfinite(dropout) and 0.0 <= dropout < 1.0):
        raise SimError(f"dropout must lie in [0, 1) (probability), got {dropout}")


class DepthRenderer:
    """Ray-casting depth renderer of one scene from one camera; reusable across frames.

    Args:
        scene: the scene to render (its tissue slab and the table).
        T_task_camera: camera (D405 depth optical frame) pose in the task frame [m], shape (4, 4).
        intrinsics: pinhole intrinsics [px]; only the ``"none"`` distortion model with zero coefficients.
    """

    def __init__(self, scene: Scene, T_task_camera: npt.ArrayLike, intrinsics: CameraIntrinsics) -> None:
        if any(c != 0.0 for c in intrinsics.coeffs):
            raise SimError(
                f"the virtual D405 renders undistorted images only; got coefficients {intrinsics.coeffs}"
            )
        self.scene = scene
        self.T_task_camera = _check_pose(T_task_camera, "T_task_camera")
        self.intrinsics = intrinsics
        vertices, triangles = scene.mesh(include_table=True)
        self._raycast = o3d.t.geometry.RaycastingScene()
        self._mesh_np = (
            np.ascontiguousarray(vertices, dtype=np.float32),
            np.ascontiguousarray(triangles, dtype=np.uint32),
        )
        self._raycast.add_triangles(
            o3d.core.Tensor.from_numpy(self._mesh_np[0]), o3d.core.Tensor.from_numpy(self._mesh_np[1])
        )
        self._rays_np = _pinhole_rays(self.T_task_camera, intrinsics)  # kept: the tensors share its memory
        self._ray_blocks = [
            o3d.core.Tensor.from_numpy(self._rays_np[r : r + CAST_ROWS])
            for r in range(0, intrinsics.height, CAST_ROWS)
        ]

    def planar_depth(self) -> npt.NDArray[np.float32]:
        """Noise-free planar depth z [m] of every pixel, shape (H, W); ``inf`` where no surface is hit.

        Cast in blocks of :data:`CAST_ROWS` rows: open3d holds the GIL for a whole ``cast_rays`` call
        (≈ 50 ms for 848×480), which would starve a control thread of the same process (the calibration
        routines stream setpoints while the camera renders); between blocks other threads run.
        """
        blocks = [self._raycast.cast_rays(b)["t_hit"].numpy() for b in self._ray_blocks]
        return np.concatenate(blocks, axis=0).astype(np.float32, copy=False)  # camera z = 1: t is depth z

    def render(
        self,
        noise_std: float,
        rng: np.random.Generator,
        dropout: float = 0.0,
        depth_scale: float = D405_DEPTH_SCALE,
        min_range: float = D405_MIN_RANGE,
        max_range: float = D405_MAX_RANGE,
    ) -> npt.NDArray[np.uint16]:
        """One D405-like depth image in depth units, shape (H, W) uint16; 0 = no data (see the module doc)."""
        _check_noise(noise_std, dropout)
        if not (0.0 < depth_scale < 1.0 and 0.0 <= min_range < max_range):
            raise SimError(
                f"need 0 < depth_scale < 1 m and 0 <= min_range < max_range [m], got {depth_scale}, "
                f"{min_range}, {max_range}"
            )
        z = self.planar_depth().ravel()
        hit = np.flatnonzero(np.isfinite(z))
        zh = z[hit]
        if noise_std > 0.0:
            sigma = np.float32(noise_std / NOISE_REFERENCE_DEPTH**2) * zh * zh
            zh = (zh + sigma * rng.standard_normal(zh.size, dtype=np.float32)).astype(np.float32, copy=False)
        keep = (zh >= min_range) & (zh <= max_range)
        if dropout > 0.0:
            keep &= rng.random(zh.size, dtype=np.float32) >= dropout
        out = np.zeros(z.size, dtype=np.uint16)
        units = np.rint(zh[keep].astype(np.float64) / depth_scale)
        out[hit[keep]] = np.clip(units, 0, np.iinfo(np.uint16).max).astype(np.uint16)
        return out.reshape(self.intrinsics.height, self.intrinsics.width)


def render_depth(
    scene: Scene,
    T_task_camera: npt.ArrayLike,
    intrinsics: CameraIntrinsics,
    noise_std: float,
    rng: np.random.Generator,
    dropout: float = 0.0,
) -> npt.NDArray[np.uint16]:
    """Render one D405-like depth image of ``scene``: uint16 depth units of 1e-4 m, shape (H, W), 0 = no data.

    Args:
        scene: the scene.
        T_task_camera: camera pose in the task frame [m], shape (4, 4).
        intrinsics: pinhole intrinsics [px] (no distortion).
        noise_std: σ of the depth noise at 0.3 m [m]; grows with (z / 0.3)².
        rng: the noise's generator (the result is deterministic in its state).
        dropout: probability that a valid pixel reads 0.
    """
    return DepthRenderer(scene, T_task_camera, intrinsics).render(noise_std, rng, dropout)


def _rs_intrinsics(intr: CameraIntrinsics) -> Any:
    out = rs.intrinsics()
    out.width, out.height = intr.width, intr.height
    out.fx, out.fy, out.ppx, out.ppy = intr.fx, intr.fy, intr.ppx, intr.ppy
    out.model = rs.distortion.none
    out.coeffs = [0.0, 0.0, 0.0, 0.0, 0.0]
    return out


class VirtualD405(DeviceContext):
    """A D405 filming the mock cell's scene, through ``rs.software_device`` and the real driver's processing.

    Args:
        scene: the scene to film (change it with :meth:`set_scene`).
        T_task_camera: camera pose in the task frame [m], shape (4, 4) (nominal by default).
        intrinsics: stream intrinsics [px] (nominal 848×480 by default).
        noise_std: σ of the depth noise at 0.3 m [m].
        dropout: probability that a valid pixel reads 0.
        seed: seed of the noise generator (re-seeded at every ``connect()``).
        filters: post-processing settings (the real driver's).
        record_to: write every raw injected frame to this rosbag2 ``.db3`` (overwritten) until
            ``disconnect()``.
        serial: the serial number the virtual device reports.
        fps: nominal stream rate [Hz]; frame timestamps advance by 1/fps per ``read()``.
    """

    def __init__(
        self,
        scene: Scene,
        T_task_camera: npt.ArrayLike = NOMINAL_T_TASK_CAMERA,
        intrinsics: CameraIntrinsics = NOMINAL_INTRINSICS,
        noise_std: float = 0.0005,
        dropout: float = 0.0,
        seed: int = 0,
        filters: DepthFilterSettings | None = None,
        record_to: str | Path | None = None,
        serial: str = "sim-d405",
        fps: int = D405_FPS,
    ) -> None:
        _check_noise(noise_std, dropout)
        if fps not in (5, 15, 30, 60, 90):
            raise SimError(f"virtual D405 fps must be one of (5, 15, 30, 60, 90), got {fps}")
        if record_to is not None and Path(record_to).suffix != ".db3":
            raise SimError(f"record_to must be a rosbag2 .db3 path, got {str(record_to)!r}")
        self._scene = scene
        self._T_task_camera = _check_pose(T_task_camera, "T_task_camera")
        self._stream_intrinsics = intrinsics
        self.noise_std = float(noise_std)
        self.dropout = float(dropout)
        self._seed = int(seed)
        self._filters = filters if filters is not None else DepthFilterSettings()
        self._record_to = Path(record_to) if record_to is not None else None
        self._serial = serial
        self._fps = fps
        self._lock = threading.Lock()
        self._renderer: DepthRenderer | None = None
        self._device: Any = None
        self._sensor: Any = None
        self._profile: Any = None
        self._queue: Any = None
        self._recorder: Any = None
        self._processor: DepthFrameProcessor | None = None
        self._rng = np.random.default_rng(self._seed)
        self._frame_index = 0
        self._keep_alive: list[npt.NDArray[np.uint16]] = []
        self._intrinsics: CameraIntrinsics | None = None
        self._depth_scale: float | None = None

    # --- scene ----------------------------------------------------------------------------------------
    @property
    def scene(self) -> Scene:
        return self._scene

    @property
    def T_task_camera(self) -> npt.NDArray[np.float64]:
        """Camera pose in the task frame [m], shape (4, 4) (a copy)."""
        return self._T_task_camera.copy()

    def set_scene(self, scene: Scene) -> None:
        """Film ``scene`` from the next ``read()`` on."""
        with self._lock:
            self._scene = scene
            self._renderer = None

    def set_pose(self, T_task_camera: npt.ArrayLike) -> None:
        """Move the camera to ``T_task_camera`` [m], shape (4, 4), from the next ``read()`` on."""
        t = _check_pose(T_task_camera, "T_task_camera")
        with self._lock:
            self._T_task_camera = t
            self._renderer = None

    # --- Device ---------------------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._sensor is not None

    def connect(self) -> None:
        with self._lock:
            if self._sensor is not None:
                return
            try:
                self._open()
            except RuntimeError as e:
                self._close()
                raise HardwareError(f"virtual D405: librealsense software device failed: {e}") from e

    def _open(self) -> None:
        stream = rs.video_stream()
        stream.type = rs.stream.depth
        stream.index = 0
        stream.uid = 0
        stream.width = self._stream_intrinsics.width
        stream.height = self._stream_intrinsics.height
        stream.fps = self._fps
        stream.bpp = 2
        stream.fmt = rs.format.z16
        stream.intrinsics = _rs_intrinsics(self._stream_intrinsics)
        device = rs.software_device()
        device.register_info(rs.camera_info.name, "Intel RealSense D405 (virtual)")
        device.register_info(rs.camera_info.serial_number, self._serial)
        device.register_info(rs.camera_info.product_line, "D400")
        sensor = device.add_sensor("Stereo Module")
        profile = sensor.add_video_stream(stream).as_video_stream_profile()
        sensor.add_read_only_option(rs.option.depth_units, D405_DEPTH_SCALE)
        sensor.add_read_only_option(rs.option.stereo_baseline, D405_BASELINE * 1000.0)  # librealsense: [mm]
        self._device, self._profile = device, profile
        if self._record_to is not None:
            self._record_to.parent.mkdir(parents=True, exist_ok=True)
            if self._record_to.exists():
                self._record_to.unlink()
            self._recorder = rs.recorder(str(self._record_to), device)
        queue = rs.frame_queue(4, keep_frames=True)
        sensor.open(profile)
        sensor.start(queue)
        self._queue = queue
        self._sensor = sensor
        self._depth_scale = float(sensor.as_depth_sensor().get_depth_scale())
        self._intrinsics = intrinsics_from_rs(profile.get_intrinsics())
        self._processor = DepthFrameProcessor(self._filters, self._serial)
        self._rng = np.random.default_rng(self._seed)
        self._frame_index = 0

    def _close(self) -> None:
        sensor, self._sensor = self._sensor, None
        if sensor is not None:
            for step in (sensor.stop, sensor.close):
                try:
                    step()
                except RuntimeError:
                    pass  # not started / already closed: nothing to release
        if self._recorder is not None:
            try:
                self._recorder.pause()
            except RuntimeError:
                pass
            self._recorder = None  # the .db3 is finalised when librealsense's recorder is destroyed
        self._queue = None
        self._processor = None
        self._device = None
        self._profile = None
        self._keep_alive.clear()

    def disconnect(self) -> None:
        with self._lock:
            self._close()

    # --- Camera ---------------------------------------------------------------------------------------
    @property
    def serial(self) -> str:
        return self._serial

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Intrinsics read back from the software stream's profile (valid once connected)."""
        if self._intrinsics is None:
            raise NotConnectedError("virtual D405: connect() first (intrinsics are read from the stream)")
        return self._intrinsics

    @property
    def depth_scale(self) -> float:
        """Depth units [m] read back from the software sensor (valid once connected)."""
        if self._depth_scale is None:
            raise NotConnectedError("virtual D405: connect() first (the depth scale is read from the sensor)")
        return self._depth_scale

    def read(self, timeout_s: float = 1.0) -> DepthFrame:
        """Render the scene, inject it into librealsense, return it post-processed by the driver's code."""
        if not timeout_s > 0:
            raise HardwareError(f"timeout_s must be > 0 s, got {timeout_s}")
        with self._lock:
            if self._sensor is None or self._processor is None:
                raise NotConnectedError("virtual D405: read() before connect()")
            if self._renderer is None:
                self._renderer = DepthRenderer(self._scene, self._T_task_camera, self._stream_intrinsics)
            depth = self._renderer.render(self.noise_std, self._rng, self.dropout)
            frame = rs.software_video_frame()
            frame.pixels = depth
            frame.bpp = 2
            frame.stride = 2 * depth.shape[1]
            frame.timestamp = self._frame_index * 1000.0 / self._fps  # [ms], virtual clock
            frame.domain = rs.timestamp_domain.hardware_clock
            frame.frame_number = self._frame_index
            frame.depth_units = D405_DEPTH_SCALE
            frame.profile = self._profile
            self._keep_alive = [depth]  # librealsense may reference the buffer until the frame is consumed
            self._frame_index += 1
            try:
                self._sensor.on_video_frame(frame)
                ok, raw = self._queue.try_wait_for_frame(max(1, int(round(timeout_s * 1000))))
            except RuntimeError as e:
                raise HardwareError(f"virtual D405: librealsense rejected the frame: {e}") from e
            if not ok:
                raise DeviceTimeoutError(f"virtual D405: injected frame not delivered within {timeout_s} s")
            return self._processor.process(raw)
