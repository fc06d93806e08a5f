"""Errors of the executor (Cartesian reference, resolved-rate control, cut motion)."""

from __future__ import annotations

from runtime.errors import CauteryRuntimeError

__all__ = ["ExecutorError"]


class ExecutorError(CauteryRuntimeError):
    """Invalid input to the executor (waypoint, transform, gain, limit) or a failed trajectory computation.

    The message names the offending value (and its index for waypoints) and the allowed range.
    """
