"""What a safety check reports: the kind of violation, the offending value and bound, and the log entry.

A :class:`Violation` is a value, not an exception: the pure checks of :mod:`safety.checks` return one (or
``None``), the supervisor collects them into its verdict and turns each new one into a :class:`SafetyEvent`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from safety.errors import SafetyError
from safety.mode import SupervisorMode
from safety.numeric import as_float, safe_repr

__all__ = ["ViolationKind", "Violation", "SafetyAction", "SafetyEvent"]


class ViolationKind(str, Enum):
    """What was violated. The string value is what goes into logs and wire messages."""

    JOINT_POSITION = "joint_position"
    """A joint setpoint lies outside the (margin-shrunk) position limits [rad]."""
    JOINT_VELOCITY = "joint_velocity"
    """Finite-difference joint velocity above its limit [rad/s]."""
    JOINT_ACCELERATION = "joint_acceleration"
    """Finite-difference joint acceleration above its limit [rad/s²]."""
    STEP = "step"
    """Joint change between two consecutive setpoints above the step limit [rad]."""
    STOP_DISTANCE = "stop_distance"
    """A jerk-limited stop from this state would leave the joint position limits [rad]."""
    STOP_VELOCITY = "stop_velocity"
    """A jerk-limited stop from this state would overshoot the joint velocity limit [rad/s]."""
    STOP_ENVELOPE = "stop_envelope"
    """While stopping, a setpoint left the position range of the stop planned at stop entry [rad]."""
    STOP_TIMEOUT = "stop_timeout"
    """The stop took longer than its planned duration plus the grace period [s], by the clock and by the
    number of setpoints checked (one per period: a late loop's stop is not cut short)."""
    HOLD_MOTION = "hold_motion"
    """In HOLD a setpoint differs from the hold position [rad]."""
    WORKSPACE = "workspace"
    """The tool tip leaves the allowed workspace box (value: coordinate in the box frame [m])."""
    TOOL_SPEED = "tool_speed"
    """Finite-difference tool tip speed above its limit [m/s]."""
    SINGULARITY = "singularity"
    """Manipulability sqrt(det(J Jᵀ)) below its minimum [-]."""
    STALE_STATE = "stale_state"
    """The newest arm state is older than the state timeout, or comes from the future [s]."""
    CLOCK = "clock"
    """The caller's monotonic clock went backwards [s]."""
    TRACKING_ERROR = "tracking_error"
    """Measured joints differ from the last accepted command by more than allowed [rad]."""
    SESSION_STATE = "session_state"
    """The arm's session state is not one in which commanding is allowed."""
    CONNECTION_QUALITY = "connection_quality"
    """The arm's connection quality is below the lowest one in which commanding is allowed [FRI value]."""
    NON_FINITE = "non_finite"
    """NaN or infinity in an input."""
    INVALID_INPUT = "invalid_input"
    """An input has the wrong shape or type."""
    ESTOP = "estop"
    """The e-stop latch is triggered."""
    DEADLINE = "deadline"
    """Control cycle deadlines were missed too often."""
    INTERLOCK = "interlock"
    """The cautery interlock reported a fault."""


@dataclass(frozen=True)
class Violation:
    """One violated limit.

    Attributes:
        kind: what was violated.
        value: the offending value, in the unit of the limit (for NON_FINITE the value itself: NaN or ±inf).
        bound: the bound it broke, same unit (NaN when the limit is not a number, e.g. a set of states).
        index: the joint (0-based) or axis (0=x, 1=y, 2=z) concerned, or None.
        message: a human-readable sentence naming value, bound and unit.
    """

    kind: ViolationKind
    value: float
    bound: float
    index: int | None = None
    message: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.kind, ViolationKind):
            raise SafetyError(
                f"Violation.kind must be one of {[k.value for k in ViolationKind]}, got {safe_repr(self.kind)}"
            )
        for name in ("value", "bound"):
            x = getattr(self, name)
            if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
                raise SafetyError(f"Violation.{name} must be a real number (NaN allowed), got {safe_repr(x)}")
            object.__setattr__(self, name, as_float(x))  # an int too large for a double: NaN
        index = self.index
        if index is not None:
            if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
                raise SafetyError(f"Violation.index must be an int >= 0 or None, got {safe_repr(index)}")
            object.__setattr__(self, "index", int(index))
        if not isinstance(self.message, str):
            raise SafetyError(f"Violation.message must be a str, got {safe_repr(self.message)}")

    def __str__(self) -> str:
        where = "" if self.index is None else f"[{self.index}]"
        text = self.message or f"value {self.value!r} vs bound {self.bound!r}"
        return f"{self.kind.value}{where}: {text}"


class SafetyAction(str, Enum):
    """What the supervisor did about a violation."""

    STOP = "stop"
    """The setpoint was rejected; the supervisor latched into STOPPING (cautery off, stop, then hold)."""
    HOLD = "hold"
    """The setpoint was rejected; the supervisor latched into HOLD (no motion accepted)."""
    REJECT = "reject"
    """The setpoint was rejected; the supervisor was already holding."""
    REPORT = "report"
    """Reported only: the violation does not block the current phase (e.g. workspace during a stop)."""


@dataclass(frozen=True)
class SafetyEvent:
    """One entry of the supervisor's event log.

    Attributes:
        time: the caller's monotonic time of the check [s].
        violation: what was violated, with value and bound.
        mode: the supervisor mode in which the violation was found.
        action: what the supervisor did.
        phase: the caller's label of the trial phase at that time ("" when none was set).
    """

    time: float
    violation: Violation
    mode: SupervisorMode
    action: SafetyAction
    phase: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.violation, Violation):
            raise SafetyError(f"SafetyEvent.violation must be a Violation, got {safe_repr(self.violation)}")
        if not isinstance(self.mode, SupervisorMode):
            raise SafetyError(
                f"SafetyEvent.mode must be one of {[m.value for m in SupervisorMode]}, got {safe_repr(self.mode)}"
            )
        if not isinstance(self.action, SafetyAction):
            raise SafetyError(
                f"SafetyEvent.action must be one of {[a.value for a in SafetyAction]}, got {safe_repr(self.action)}"
            )
        if not isinstance(self.phase, str):
            raise SafetyError(f"SafetyEvent.phase must be a str, got {safe_repr(self.phase)}")
        t = as_float(self.time)  # not a finite number (unknown time): NaN
        object.__setattr__(self, "time", t if math.isfinite(t) else math.nan)
