"""The jerk-limited joint stop: ruckig's velocity interface, target velocity 0, sampled at the setpoint rate.

Each joint stops time-optimally on its own (``Synchronization.No``): this gives every joint its shortest
stopping distance, the profile of :mod:`safety.braking` that the supervisor predicts and enforces while
STOPPING. A synchronised stop would stretch the quicker joints and carry them further.

The stop uses ``a_max · (1 − STOP_LIMIT_SHRINK)`` so that its sampled finite differences stay within the
supervisor's exact acceleration check despite floating-point rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import ruckig

from safety.braking import brake_envelope
from safety.errors import StopPlanningError
from safety.limits import JointLimits
from safety.numeric import real_array, require_number, safe_repr

__all__ = [
    "STOP_LIMIT_SHRINK",
    "MotionState",
    "StopTrajectory",
    "plan_joint_stop",
    "predicted_stop_distance",
    "stop_acceleration",
]

FloatArray = npt.NDArray[np.float64]

STOP_LIMIT_SHRINK = 1e-6
"""Relative reduction of the acceleration limit used by the stop [-] (rounding headroom)."""

_MAX_STOP_STEPS = 1_000_000


def stop_acceleration(limits: JointLimits) -> FloatArray:
    """Acceleration limit the stop uses [rad/s²], shape (n,): ``a_max · (1 − STOP_LIMIT_SHRINK)``."""
    return np.asarray(limits.a_max * (1.0 - STOP_LIMIT_SHRINK), dtype=np.float64)


@dataclass(frozen=True)
class MotionState:
    """Joint state a stop starts from.

    Attributes:
        q: positions [rad], shape (n,).
        qd: velocities [rad/s], shape (n,).
        qdd: accelerations [rad/s²], shape (n,).
    """

    q: FloatArray
    qd: FloatArray
    qdd: FloatArray

    def __post_init__(self) -> None:
        arrays = []
        for name in ("q", "qd", "qdd"):
            arr = real_array(getattr(self, name))  # text and bools are not joint values
            if arr is None:
                raise StopPlanningError(f"MotionState.{name} must be numeric, got {safe_repr(getattr(self, name))}")
            arrays.append(arr)
        n = arrays[0].shape
        for name, arr in zip(("q", "qd", "qdd"), arrays, strict=True):
            if arr.ndim != 1 or arr.shape != n or arr.size == 0:
                raise StopPlanningError(f"MotionState.{name} must be a non-empty vector of shape {n}, got {arr.shape}")
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise StopPlanningError(f"MotionState.{name}[{bad[0]}] must be finite, got {arr[bad[0]]}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)


@dataclass(frozen=True)
class StopTrajectory:
    """A sampled jerk-limited stop.

    Attributes:
        positions: setpoints [rad], shape (K, n), one per ``dt`` after the start (the start itself excluded);
            the last row is the rest position.
        velocities: ruckig's velocities at those samples [rad/s], shape (K, n); the last row is 0.
        accelerations: ruckig's accelerations [rad/s²], shape (K, n).
        dt: sample period [s].
        duration: time until every joint is at rest [s].
        stopping_distance: rest position minus start position per joint [rad], shape (n,).
    """

    positions: FloatArray
    velocities: FloatArray
    accelerations: FloatArray
    dt: float
    duration: float
    stopping_distance: FloatArray


def _vec(name: str, x: npt.ArrayLike, n: int | None) -> FloatArray:
    arr = real_array(x)
    if arr is None:
        raise StopPlanningError(f"{name} must be numeric, got {safe_repr(x)}")
    if arr.ndim != 1 or (n is not None and arr.shape != (n,)):
        raise StopPlanningError(f"{name} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise StopPlanningError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def plan_joint_stop(
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    qdd: npt.ArrayLike,
    limits: JointLimits,
    dt: float,
) -> StopTrajectory:
    """Plan a time-optimal jerk-limited stop from (q, qd, qdd), each joint independently.

    Args:
        q: positions at the start [rad], shape (n,).
        qd: velocities at the start [rad/s], shape (n,).
        qdd: accelerations at the start [rad/s²], shape (n,) (above ``a_max`` is brought back first).
        limits: ``a_max`` [rad/s²] and ``j_max`` [rad/s³] are used (position limits are not: the supervisor
            only accepts states whose stop stays inside them).
        dt: sample period [s], > 0.

    Raises:
        StopPlanningError: non-finite or mis-shaped input, or ruckig reported an error.
    """
    n = limits.n
    q0 = _vec("q", q, n)
    v0 = _vec("qd", qd, n)
    a0 = _vec("qdd", qdd, n)
    dt = require_number("dt", dt, "s", low=0.0, low_open=True, error=StopPlanningError)
    a_stop = stop_acceleration(limits)
    inp = ruckig.InputParameter(n)
    out = ruckig.OutputParameter(n)
    otg = ruckig.Ruckig(n, dt)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.synchronization = ruckig.Synchronization.No
    inp.current_position = q0.tolist()
    inp.current_velocity = v0.tolist()
    inp.current_acceleration = a0.tolist()
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    # The velocity interface ignores max_velocity; ruckig still wants it set (and positive).
    inp.max_velocity = [max(1.0, float(abs(x)) * 2.0) for x in v0]
    inp.max_acceleration = a_stop.tolist()
    inp.max_jerk = limits.j_max.tolist()
    positions: list[list[float]] = []
    velocities: list[list[float]] = []
    accelerations: list[list[float]] = []
    duration = 0.0
    try:
        for _ in range(_MAX_STOP_STEPS):
            res = otg.update(inp, out)
            if res not in (ruckig.Result.Working, ruckig.Result.Finished):
                raise StopPlanningError(f"ruckig failed to plan the stop: {res} (valid: Working, Finished)")
            positions.append(list(out.new_position))
            velocities.append(list(out.new_velocity))
            accelerations.append(list(out.new_acceleration))
            duration = float(out.trajectory.duration)
            out.pass_to_input(inp)
            if res == ruckig.Result.Finished:
                break
        else:
            raise StopPlanningError(f"the stop did not finish within {_MAX_STOP_STEPS} steps of {dt} s")
    except (ruckig.RuckigError, RuntimeError) as e:  # raised by ruckig on invalid input
        raise StopPlanningError(f"ruckig refused the stop input: {e}") from e
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, n)
    vel = np.asarray(velocities, dtype=np.float64).reshape(-1, n)
    acc = np.asarray(accelerations, dtype=np.float64).reshape(-1, n)
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(vel)) and np.all(np.isfinite(acc))):
        raise StopPlanningError("ruckig returned a non-finite stop trajectory")
    # ruckig samples exactly on the continuous profile; pin the rest row to exact rest.
    vel[-1] = 0.0
    acc[-1] = 0.0
    return StopTrajectory(
        positions=pos,
        velocities=vel,
        accelerations=acc,
        dt=float(dt),
        duration=duration,
        stopping_distance=pos[-1] - q0,
    )


def predicted_stop_distance(state: MotionState, limits: JointLimits) -> FloatArray:
    """Closed-form displacement of the stop :func:`plan_joint_stop` plans from ``state`` [rad], shape (n,)."""
    return brake_envelope(state.qd, state.qdd, stop_acceleration(limits), limits.j_max).distance
