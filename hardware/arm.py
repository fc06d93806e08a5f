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
from hardware.value_checks import enum_member, real, safe_repr

__all__ = ["N_JOINTS", "SessionState", "ConnectionQuality", "ArmState", "Arm"]

N_JOINTS = 7

_F64 = np.dtype(np.float64)


def _frozen(v: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """A copy of the joint vector ``v`` [rad], shape (7,), that nothing can write: a read-only array over
    ``bytes`` of its own (``setflags(write=True)`` is refused on it, and its base is immutable — a read-only copy
    that owns its data could be made writeable again)."""
    return np.frombuffer(v.tobytes(), dtype=v.dtype)


def _joint_vector(name: str, value: object) -> npt.NDArray[np.float64]:
    """``value`` as a copy of 7 finite joint values [rad], shape (7,), that nothing can write
    (:func:`_frozen`); ``HardwareError`` otherwise."""
    if type(value) is np.ndarray and value.dtype is _F64 and value.shape == (N_JOINTS,):
        # the arm's 1 kHz state path: a float64 (7,) array. A NaN or ±inf makes the sum non-finite; a sum that
        # overflows (huge finite values) goes through the full check below, which tells which
        if math.isfinite(sum(value.tolist())):
            return _frozen(value)
    try:
        v = np.asarray(value)
        if v.dtype.kind not in "iuf":  # text ("0.1" parses), bools, objects: not joint values
            raise TypeError("not numbers")
        v = v.astype(np.float64)  # a copy: the state owns its arrays
    except Exception as e:  # TypeError, ValueError, OverflowError
        raise HardwareError(f"arm state: {name} must be 7 numbers [rad], got {safe_repr(value)}") from e
    if v.shape != (N_JOINTS,):
        raise HardwareError(f"arm state: {name} must have shape (7,), got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise HardwareError(f"arm state: {name} must be finite, got {v.tolist()}")
    return _frozen(v)


def _finite_float(value: object) -> bool:
    """A float (not a subclass, not a numpy scalar) that is finite: the common case, checked in ~0.1 µs."""
    return type(value) is float and math.isfinite(value)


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
        q_commanded: the commanded joint position as the arm interpolates it (FRI's ``ipo_joint_position``)
            [rad], shape (7,).
        session_state: FRI session state.
        connection_quality: FRI connection quality.
        sample_time: the arm's command/state period [s].
        stamp: the arm's time of this sample [s].
        received: local monotonic time of this sample's arrival [s] (for staleness checks), or a time before it:
            a link that cannot see the arrival itself gives a lower bound (``ZenohArm``: the previous read of
            its ring), so a state can look older than it is, never younger.
    """

    q: npt.NDArray[np.float64]
    q_commanded: npt.NDArray[np.float64]
    session_state: SessionState
    connection_quality: ConnectionQuality
    sample_time: float
    stamp: float
    received: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "q", _joint_vector("q", self.q))
        object.__setattr__(self, "q_commanded", _joint_vector("q_commanded", self.q_commanded))
        if not isinstance(self.session_state, SessionState):
            object.__setattr__(
                self, "session_state", enum_member("arm state: session_state", self.session_state, SessionState)
            )
        if not isinstance(self.connection_quality, ConnectionQuality):
            object.__setattr__(
                self,
                "connection_quality",
                enum_member("arm state: connection_quality", self.connection_quality, ConnectionQuality),
            )
        if not (_finite_float(self.sample_time) and self.sample_time > 0.0):
            st = real("arm state: sample_time", self.sample_time, "s", low=0.0, low_open=True)
            object.__setattr__(self, "sample_time", st)
        if not _finite_float(self.stamp):
            object.__setattr__(self, "stamp", real("arm state: stamp", self.stamp, "s"))
        # a non-finite receive time would make every staleness check fail anyway: refuse it here
        if not _finite_float(self.received):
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
        """Block until a state that arrived after the call is known; ``DeviceTimeoutError`` past the timeout."""
        ...

    def send_joint_position(self, q: npt.NDArray[np.float64]) -> None:
        """Send one joint position setpoint [rad], shape (7,). The caller has checked it (safety supervisor)."""
        ...
