"""Hardware interfaces (Protocols) and the real drivers: RealSense D405, the arm link over zenoh, the cautery.

This package imports nothing else of the project.
"""

from hardware.arm import N_JOINTS, Arm, ArmState, ConnectionQuality, SessionState
from hardware.camera import Camera, CameraIntrinsics, DepthFrame
from hardware.cautery import CauteryMode, CauteryState, CauteryUnit
from hardware.depth_filters import DepthFilterSettings, DepthFrameProcessor
from hardware.device import Device, DeviceContext
from hardware.errors import (
    DeviceNotFoundError,
    DeviceTimeoutError,
    HardwareError,
    MessageError,
    NotConnectedError,
    RobotDescriptionError,
)

__all__ = [
    "N_JOINTS",
    "Arm",
    "ArmState",
    "ConnectionQuality",
    "SessionState",
    "Camera",
    "CameraIntrinsics",
    "DepthFrame",
    "CauteryMode",
    "CauteryState",
    "CauteryUnit",
    "DepthFilterSettings",
    "DepthFrameProcessor",
    "Device",
    "DeviceContext",
    "DeviceNotFoundError",
    "DeviceTimeoutError",
    "HardwareError",
    "MessageError",
    "NotConnectedError",
    "RobotDescriptionError",
]
