"""Arm interface: measured state, FRI session state, joint position commands."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from hardware.device import Device
from hardware.errors import HardwareError

__all__ = ["N_JOINTS", "SessionState", "ConnectionQuality", "ArmState", "Arm"]

N_JOINTS = 7


class SessionState(IntEnum):
    """FRI session states (KUKA::FRI::ESessionState, values as on the wire in ``LBRState.session_state``)."""

    IDLE = 0
    MONITORING_WAIT = 1
    MONITORING_READY = 2
    COMMANDING_WAIT = 3
    COMMANDING_ACTIVE = 4


class ConnectionQuality(IntEnum):
    """FRI connection quality (KUKA::FRI::EConnectionQuality); commanding needs GOOD or better."""

    POOR = 0
    FAIR = 1
    GOOD = 2
    EXCELLENT = 3


@dataclass(frozen=True)
class ArmState:
    """One state sample of the arm.

    Attributes:
        q: measured joint positions [rad], shape (7,).
        q_commanded: the last joint position command the arm accepted [rad], shape (7,).
        session_state: FRI session state.
        connection_quality: FRI connection quality.
        sample_time: the arm's command/state period [s].
        stamp: the arm's time of this sample [s].
        received: local monotonic time at which this sample arrived [s] (for staleness checks).
    """

    q: npt.NDArray[np.float64]
    q_commanded: npt.NDArray[np.float64]
    session_state: SessionState
    connection_quality: ConnectionQuality
    sample_time: float
    stamp: float
    received: float

    def __post_init__(self) -> None:
        for name in ("q", "q_commanded"):
            v = np.asarray(getattr(self, name), dtype=np.float64)
            if v.shape != (N_JOINTS,):
                raise HardwareError(f"arm state: {name} must have shape (7,), got {v.shape}")
            if not np.all(np.isfinite(v)):
                raise HardwareError(f"arm state: {name} must be finite, got {v.tolist()}")
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        if not (math.isfinite(self.sample_time) and self.sample_time > 0):
            raise HardwareError(f"arm state: sample_time must be > 0 s, got {self.sample_time}")

    @property
    def commandable(self) -> bool:
        """True when the arm accepts position commands (COMMANDING_ACTIVE with GOOD or better link)."""
        return (
            self.session_state == SessionState.COMMANDING_ACTIVE
            and self.connection_quality >= ConnectionQuality.GOOD
        )


@runtime_checkable
class Arm(Device, Protocol):
    """A 7-joint arm commanded by joint positions (lbr_fri_ros2_stack over zenoh, or the mock KUKA)."""

    def latest_state(self) -> ArmState | None:
        """The newest state received, or None before the first one. Never blocks."""
        ...

    def wait_for_state(self, timeout_s: float = 1.0) -> ArmState:
        """Block until a state newer than the current one arrives; ``DeviceTimeoutError`` past the timeout."""
        ...

    def send_joint_position(self, q: npt.NDArray[np.float64]) -> None:
        """Send one joint position setpoint [rad], shape (7,). The caller has checked it (safety supervisor)."""
        ...
