"""Camera intrinsics: read from the device's depth stream (per resolution) with its depth scale and serial.

The D405's factory intrinsics are what librealsense reports on the stream profile; the runtime does not fit
them, it records them (and refuses later a camera with another serial or a resolution it has no entry for).
One call reads the resolution the camera streams at; run it once per resolution the cell uses (the workbook
merges the entries, refusing another serial or depth scale).
"""

from __future__ import annotations

from calibration import CalibrationError, CameraCalibration, DistortionModel, StreamIntrinsics
from hardware.camera import Camera, CameraIntrinsics
from runtime.calibration_routines.session import OperatorSession, Step

__all__ = ["stream_intrinsics", "run_intrinsics"]


def stream_intrinsics(intrinsics: CameraIntrinsics) -> StreamIntrinsics:
    """The calibration record of a stream's intrinsics [px] (distortion model name normalised).

    Raises:
        CalibrationError: an unknown distortion model (the message lists the valid ones) or bad values.
    """
    name = intrinsics.model.strip().lower().removeprefix("distortion.")
    try:
        model = DistortionModel(name)
    except ValueError as e:
        raise CalibrationError(
            f"distortion model {intrinsics.model!r} unknown; valid: {[m.value for m in DistortionModel]}"
        ) from e
    c = tuple(float(x) for x in intrinsics.coeffs)
    return StreamIntrinsics(
        width=int(intrinsics.width),
        height=int(intrinsics.height),
        fx=float(intrinsics.fx),
        fy=float(intrinsics.fy),
        ppx=float(intrinsics.ppx),
        ppy=float(intrinsics.ppy),
        model=model,
        coeffs=(c[0], c[1], c[2], c[3], c[4]),
    )


def run_intrinsics(camera: Camera, session: OperatorSession | None = None) -> CameraCalibration:
    """Read serial, depth scale [m/unit] and the streaming resolution's intrinsics from a connected camera.

    A frame is read first, so the values are those of a stream that actually delivers.
    """
    ses = session if session is not None else OperatorSession.auto()
    ses.guide(Step.INTRINSICS)
    frame = camera.read(timeout_s=2.0)
    intr = stream_intrinsics(frame.intrinsics)
    if frame.depth_scale != camera.depth_scale:
        raise CalibrationError(
            f"depth scale of the frame {frame.depth_scale} m/unit differs from the device's {camera.depth_scale}"
        )
    cam = CameraCalibration(serial=camera.serial, depth_scale=float(camera.depth_scale), intrinsics=(intr,))
    ses.say(
        f"camera {cam.serial}: {intr.width}x{intr.height} fx {intr.fx:.3f} fy {intr.fy:.3f} ppx {intr.ppx:.3f} "
        f"ppy {intr.ppy:.3f} px, {intr.model.value}, depth scale {cam.depth_scale:g} m/unit"
    )
    return cam
