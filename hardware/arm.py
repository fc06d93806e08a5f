"""Arm interface: measured state, FRI session state, joint position commands."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from hardware.device import Device
from hardware.errors import HardwareError
from hardware.value_checks import enum_member, real, safe_repr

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
    """One state sample of the arm (validated at construction: ``HardwareError`` names the field).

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
            try:
                v = np.array(getattr(self, name), dtype=np.float64)
            except Exception as e:  # TypeError, ValueError, OverflowError
                raise HardwareError(
                    f"arm state: {name} must be 7 numbers [rad], got {safe_repr(getattr(self, name))}"
                ) from e
            if v.shape != (N_JOINTS,):
                raise HardwareError(f"arm state: {name} must have shape (7,), got {v.shape}")
            if not np.all(np.isfinite(v)):
                raise HardwareError(f"arm state: {name} must be finite, got {v.tolist()}")
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        object.__setattr__(
            self, "session_state", enum_member("arm state: session_state", self.session_state, SessionState)
        )
        object.__setattr__(
            self,
            "connection_quality",
            enum_member("arm state: connection_quality", self.connection_quality, ConnectionQuality),
        )
        st = real("arm state: sample_time", self.sample_time, "s", low=0.0, low_open=True)
        object.__setattr__(self, "sample_time", st)
        object.__setattr__(self, "stamp", real("arm state: stamp", self.stamp, "s"))
        # a non-finite receive time would make every staleness check fail anyway: refuse it here
        object.__setattr__(self, "received", real("arm state: received", self.received, "s"))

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
