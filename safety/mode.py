"""The supervisor's mode: RUNNING, then (latched by any violation) STOPPING, then HOLD."""

from __future__ import annotations

from enum import Enum

__all__ = ["SupervisorMode"]


class SupervisorMode(str, Enum):
    """Mode of :class:`~safety.supervisor.SetpointSupervisor`.

    Transitions: RUNNING → STOPPING on any violation or trip; STOPPING → HOLD when the stop has come to
    rest (a setpoint equal to the previous one), when a stop setpoint is rejected, or on
    :meth:`~safety.supervisor.SetpointSupervisor.enter_hold`; back to RUNNING only through an explicit
    operator :meth:`~safety.supervisor.SetpointSupervisor.reset`.
    """

    RUNNING = "running"
    """All checks block; only fully valid setpoints pass."""
    STOPPING = "stopping"
    """Only setpoints of a jerk-limited stop inside the stop envelope pass; cautery must be off."""
    HOLD = "hold"
    """Only the hold position passes; cautery must be off."""
