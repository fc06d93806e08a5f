"""The RealSense D405 driver (pyrealsense2): a live device by serial, or playback of a recorded ``.db3``.

Both go through ``rs.pipeline``; every frame is post-processed by the shared
:class:`~hardware.depth_filters.DepthFrameProcessor` (the virtual D405 of ``sim_mock`` runs the same one).
Intrinsics and depth scale are read from the stream and the device, never assumed.

Playback (``recording=...``): ``config.enable_device_from_file(path, repeat_playback=False)`` and
``playback.set_real_time(False)``, so frames come as fast as they are read and none is dropped; once the file
is exhausted :meth:`RealSenseCamera.read` raises :class:`RecordingEndedError`.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import pyrealsense2 as rs

from hardware.camera import CameraIntrinsics, DepthFrame
from hardware.d405_modes import depth_mode_problem
from hardware.depth_filters import DepthFilterSettings, DepthFrameProcessor, intrinsics_from_rs
from hardware.device import DeviceContext
from hardware.errors import DeviceNotFoundError, DeviceTimeoutError, HardwareError, NotConnectedError
from hardware.value_checks import integer, real

__all__ = ["RealSenseCamera", "RecordingEndedError", "attached_serials"]

_VALID_FPS = (5, 15, 30, 60, 90)
_END_OF_FILE_WAIT = 0.1
"""How long [s] to wait for frames still queued once playback has read the whole file."""


class RecordingEndedError(DeviceTimeoutError):
    """A recorded ``.db3`` has no more frames."""


def attached_serials(context: Any | None = None) -> list[str]:
    """Serial numbers of the RealSense devices attached now (empty when none)."""
    ctx = context if context is not None else rs.context()
    out: list[str] = []
    for dev in ctx.query_devices():
        if dev.supports(rs.camera_info.serial_number):
            out.append(str(dev.get_info(rs.camera_info.serial_number)))
    return out


class RealSenseCamera(DeviceContext):
    """A D405 (or a recording of one) behind the :class:`~hardware.camera.Camera` interface.

    Args:
        serial: device serial; empty picks the only device attached. Ignored for playback.
        recording: a rosbag2 ``.db3`` file to play instead of a live device.
        width, height, fps: live stream mode [px], [px], [Hz] (playback uses the recorded mode).
        filters: post-processing settings.
    """

    def __init__(
        self,
        serial: str = "",
        recording: str | Path | None = None,
        width: int = 848,
        height: int = 480,
        fps: int = 30,
        filters: DepthFilterSettings | None = None,
    ) -> None:
        if isinstance(fps, bool) or fps not in _VALID_FPS:
            raise HardwareError(f"RealSense fps must be one of {_VALID_FPS}, got {fps!r}")
        width = integer("RealSense width [px]", width, low=1)
        height = integer("RealSense height [px]", height, low=1)
        self._requested_serial = serial
        self._recording = Path(recording) if recording is not None else None
        if self._recording is not None and self._recording.suffix != ".db3":
            raise HardwareError(f"recording must be a rosbag2 .db3 file, got {str(self._recording)!r}")
        if self._recording is None and (problem := depth_mode_problem(width, height, fps)):
            raise HardwareError(f"RealSense depth mode: {problem}")  # a recording streams the mode it holds
        self._mode = (width, height, fps)
        self._filters = filters if filters is not None else DepthFilterSettings()
        self._pipeline: Any = None
        self._playback: Any = None
        self._processor: DepthFrameProcessor | None = None
        self._serial = serial
        self._intrinsics: CameraIntrinsics | None = None
        self._depth_scale: float | None = None
        self._lock = threading.Lock()

    # --- Device ---------------------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._pipeline is not None

    def connect(self) -> None:
        with self._lock:
            if self._pipeline is not None:
                return
            cfg = rs.config()
            if self._recording is not None:
                if not self._recording.is_file():
                    raise DeviceNotFoundError(f"recording {str(self._recording)!r} does not exist")
                try:
                    cfg.enable_device_from_file(str(self._recording), repeat_playback=False)
                    cfg.enable_stream(rs.stream.depth)
                except RuntimeError as e:
                    raise DeviceNotFoundError(f"cannot open recording {str(self._recording)!r}: {e}") from e
            else:
                serials = attached_serials()
                serial = self._requested_serial
                if serial and serial not in serials:
                    raise DeviceNotFoundError(
                        f"no RealSense with serial {serial!r}; attached: {serials if serials else 'none'}"
                    )
                if not serial:
                    if len(serials) != 1:
                        raise DeviceNotFoundError(
                            f"no serial given and {len(serials)} RealSense devices attached ({serials}); "
                            "give the serial of the D405 to use"
                        )
                    serial = serials[0]
                cfg.enable_device(serial)
                w, h, fps = self._mode
                cfg.enable_stream(rs.stream.depth, w, h, rs.format.z16, fps)
            pipeline = rs.pipeline()
            try:
                profile = pipeline.start(cfg)
            except RuntimeError as e:
                source = (
                    self._recording if self._recording is not None else f"serial {self._requested_serial!r}"
                )
                raise DeviceNotFoundError(f"cannot start the RealSense pipeline on {source}: {e}") from e
            try:
                device = profile.get_device()
                if self._recording is not None:
                    self._playback = device.as_playback()
                    self._playback.set_real_time(False)
                if device.supports(rs.camera_info.serial_number):
                    self._serial = str(device.get_info(rs.camera_info.serial_number))
                self._depth_scale = float(device.first_depth_sensor().get_depth_scale())
                stream = profile.get_stream(rs.stream.depth).as_video_stream_profile()
                self._intrinsics = intrinsics_from_rs(stream.get_intrinsics())
                self._processor = DepthFrameProcessor(self._filters, self._serial)
            except (RuntimeError, HardwareError) as e:
                pipeline.stop()
                self._playback = None
                raise HardwareError(
                    f"RealSense stream on {self._serial or self._recording} is unusable: {e}"
                ) from e
            self._pipeline = pipeline

    def disconnect(self) -> None:
        with self._lock:
            pipeline, self._pipeline = self._pipeline, None
            self._playback = None
            self._processor = None
            if pipeline is not None:
                try:
                    pipeline.stop()
                except RuntimeError:
                    pass  # already stopped (e.g. the device was unplugged): nothing left to release

    # --- Camera ---------------------------------------------------------------------------------------
    @property
    def serial(self) -> str:
        return self._serial

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """Intrinsics of the raw depth stream; a ``DepthFrame`` carries its own (post-decimation) ones."""
        if self._intrinsics is None:
            raise NotConnectedError("RealSense camera: intrinsics are read from the stream; connect() first")
        return self._intrinsics

    @property
    def depth_scale(self) -> float:
        if self._depth_scale is None:
            raise NotConnectedError(
                "RealSense camera: the depth scale is read from the device; connect() first"
            )
        return self._depth_scale

    @property
    def is_playback(self) -> bool:
        """Whether this camera plays a recording."""
        return self._recording is not None

    def read(self, timeout_s: float = 1.0) -> DepthFrame:
        """The next post-processed depth frame.

        Raises:
            NotConnectedError: before ``connect()``.
            RecordingEndedError: playback has no more frames.
            DeviceTimeoutError: no frame within ``timeout_s`` [s].
        """
        timeout_s = real("RealSense read: timeout_s", timeout_s, "s", low=0.0, high=3600.0, low_open=True)
        pipeline, processor, playback = self._pipeline, self._processor, self._playback
        if pipeline is None or processor is None:
            raise NotConnectedError("RealSense camera: read() before connect()")
        wait_s = timeout_s
        if playback is not None and playback.current_status() == rs.playback_status.stopped:
            wait_s = min(timeout_s, _END_OF_FILE_WAIT)  # the file is read out; only queued frames remain
        try:
            ok, frames = pipeline.try_wait_for_frames(max(1, int(round(wait_s * 1000))))
        except RuntimeError as e:
            raise DeviceTimeoutError(f"RealSense {self._serial}: {e}") from e
        if not ok:
            if playback is not None and playback.current_status() == rs.playback_status.stopped:
                raise RecordingEndedError(f"recording {str(self._recording)!r} has no more frames")
            raise DeviceTimeoutError(f"RealSense {self._serial}: no depth frame within {timeout_s} s")
        depth = frames.get_depth_frame()
        if not depth:
            raise DeviceTimeoutError(f"RealSense {self._serial}: frameset without a depth frame")
        return processor.process(depth)
