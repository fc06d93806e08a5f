"""Root exception of the ``hardware`` package.

Every error raised by a driver, a decoder or a robot description derives from :class:`HardwareError`,
so a caller can fail closed on any of them with a single ``except``.
"""

from __future__ import annotations

__all__ = [
    "HardwareError",
    "NotConnectedError",
    "DeviceNotFoundError",
    "DeviceTimeoutError",
    "MessageError",
    "RobotDescriptionError",
]


class HardwareError(Exception):
    """Root of every error of the ``hardware`` package."""


class NotConnectedError(HardwareError):
    """A device was used before :meth:`connect` or after :meth:`disconnect`."""


class DeviceNotFoundError(HardwareError):
    """The requested device (serial, file, endpoint) does not exist or cannot be opened."""


class DeviceTimeoutError(HardwareError):
    """A device did not deliver data (frame, state) within the allowed time."""


class MessageError(HardwareError):
    """A wire message could not be encoded or decoded, or holds values outside its contract."""


class RobotDescriptionError(HardwareError):
    """An unknown robot model or an invalid tool description was requested."""
