"""Closed-form time-optimal jerk-limited stop of each joint: duration, distance, position range, peak speed.

For one joint in state (velocity v, acceleration a), the stop brings velocity and acceleration to zero in
minimum time with |acceleration| <= a_max and |jerk| <= j_max. This is the profile ruckig's velocity
interface computes per degree of freedom without synchronisation (target velocity 0), so
:func:`safety.stop.plan_joint_stop` follows it; the supervisor uses it to refuse a state from which the stop
would leave the position limits or overshoot the velocity limit. Pure functions, no state.

The profile is a sequence of constant-jerk segments:
1. if |a| > a_max: reduce |a| to a_max at full jerk;
2. with ``v_r = v + a|a|/(2 j_max)`` the velocity left after ramping a to zero directly:
   if ``v_r == 0`` ramp a to zero; otherwise, in coordinates where ``v_r > 0`` (V, A = s·v, s·a with
   s = sign(v_r)), ramp the acceleration down to ``−a_p`` with ``a_p = min(a_max, sqrt(V·j_max + A²/2))``,
   hold ``−a_max`` for ``(V + (A² − 2 a_max²)/(2 j_max))/a_max`` if the peak was clipped, ramp back to zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from safety.errors import SafetyError

__all__ = [
    "JointBrake",
    "BrakeEnvelope",
    "brake_joint",
    "brake_envelope",
    "brake_envelope_unchecked",
    "brake_bound",
    "stopping_distance",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class JointBrake:
    """Stop of one joint (relative to its position at the start of the stop).

    Attributes:
        duration: time to rest [s].
        distance: displacement at rest [rad].
        lo: lowest displacement reached during the stop [rad] (<= 0 and <= distance).
        hi: highest displacement reached during the stop [rad] (>= 0 and >= distance).
        peak_speed: largest |velocity| during the stop, including the start [rad/s].
    """

    duration: float
    distance: float
    lo: float
    hi: float
    peak_speed: float


def _segment(state: list[float], jerk: float, dur: float) -> None:
    """Advance ``state = [p, v, a, t, lo, hi, peak]`` by a constant-jerk segment of ``dur`` [s], tracking the
    position range at velocity zero crossings and the peak speed where the acceleration crosses zero."""
    if not dur > 0.0:
        return
    p, v, a = state[0], state[1], state[2]
    # Velocity v(t) = v + a t + jerk t²/2; its zero crossings are position extrema.
    roots: tuple[float, ...]
    if jerk == 0.0:
        roots = (-v / a,) if a != 0.0 else ()
    else:
        disc = a * a - 2.0 * jerk * v
        if disc >= 0.0:
            s = math.sqrt(disc)
            roots = ((-a + s) / jerk, (-a - s) / jerk)
        else:
            roots = ()
        tv = -a / jerk  # acceleration crosses zero: velocity extremum
        if 0.0 < tv < dur:
            state[6] = max(state[6], abs(v + a * tv + 0.5 * jerk * tv * tv))
    for t in roots:
        if 0.0 < t < dur:
            x = p + t * (v + t * (0.5 * a + t * jerk / 6.0))
            state[4] = min(state[4], x)
            state[5] = max(state[5], x)
    p_end = p + dur * (v + dur * (0.5 * a + dur * jerk / 6.0))
    v_end = v + dur * (a + 0.5 * jerk * dur)
    state[0] = p_end
    state[1] = v_end
    state[2] = a + jerk * dur
    state[3] += dur
    state[4] = min(state[4], p_end)
    state[5] = max(state[5], p_end)
    state[6] = max(state[6], abs(v_end))


def _brake_generic(v: float, a: float, a_max: float, j_max: float) -> tuple[float, float, float, float, float]:
    """Segment-by-segment stop of one joint: (duration, distance, lo, hi, peak_speed)."""
    st = [0.0, v, a, 0.0, 0.0, 0.0, abs(v)]
    if abs(a) > a_max:
        _segment(st, -math.copysign(j_max, a), (abs(a) - a_max) / j_max)
        st[2] = math.copysign(a_max, a)  # remove rounding
    v, a = st[1], st[2]
    v_r = v + a * abs(a) / (2.0 * j_max)
    if v_r == 0.0:
        _segment(st, -math.copysign(j_max, a), abs(a) / j_max)
    else:
        s = 1.0 if v_r > 0.0 else -1.0
        V, A = s * v, s * a  # normalised: the remaining velocity is positive, decelerate negatively
        a_p = math.sqrt(max(V * j_max + 0.5 * A * A, 0.0))
        if a_p <= a_max:
            _segment(st, -s * j_max, (A + a_p) / j_max)
            _segment(st, s * j_max, a_p / j_max)
        else:
            _segment(st, -s * j_max, (A + a_max) / j_max)
            t2 = (V + (A * A - 2.0 * a_max * a_max) / (2.0 * j_max)) / a_max
            _segment(st, 0.0, t2)
            _segment(st, s * j_max, a_max / j_max)
    return st[3], st[0], st[4], st[5], st[6]


def _brake(v: float, a: float, a_max: float, j_max: float) -> tuple[float, float, float, float, float]:
    """(duration, distance, lo, hi, peak_speed) of one joint's stop; inline fast path for the common case.

    Fast path: |a| <= a_max and the velocity does not change sign before rest (so the position is monotone
    and its range is [min(0, d), max(0, d)]). Every other case goes segment by segment.
    """
    if v == 0.0 and a == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    if abs(a) > a_max or v == 0.0:
        return _brake_generic(v, a, a_max, j_max)
    v_r = v + a * abs(a) / (2.0 * j_max)
    if v_r == 0.0 or (v > 0.0) != (v_r > 0.0):
        return _brake_generic(v, a, a_max, j_max)
    s = 1.0 if v_r > 0.0 else -1.0
    V, A = s * v, s * a
    a_p = math.sqrt(V * j_max + 0.5 * A * A)
    if a_p > a_max:
        a_p = a_max
        t2 = (V + (A * A - 2.0 * a_max * a_max) / (2.0 * j_max)) / a_max
    else:
        t2 = 0.0
    # segment 1: jerk -j for t1, from (V, A) to acceleration -a_p
    t1 = (A + a_p) / j_max
    d = t1 * (V + t1 * (0.5 * A - t1 * j_max / 6.0))
    v1 = V + t1 * (A - 0.5 * j_max * t1)
    # segment 2: constant deceleration -a_p for t2
    d += t2 * (v1 - 0.5 * a_p * t2)
    v2 = v1 - a_p * t2
    # segment 3: jerk +j for t3 = a_p / j, from (v2, -a_p) to (0, 0)
    t3 = a_p / j_max
    d += t3 * (v2 + t3 * (-0.5 * a_p + t3 * j_max / 6.0))
    peak = V + A * A / (2.0 * j_max) if A > 0.0 else V
    dist = s * d
    return t1 + t2 + t3, dist, min(0.0, dist), max(0.0, dist), peak


def brake_joint(v: float, a: float, a_max: float, j_max: float) -> JointBrake:
    """Time-optimal jerk-limited stop of one joint.

    Args:
        v: velocity at the start [rad/s].
        a: acceleration at the start [rad/s²] (may exceed a_max; it is first brought back).
        a_max: acceleration limit [rad/s²], > 0.
        j_max: jerk limit [rad/s³], > 0.

    Raises:
        SafetyError: non-finite input or non-positive limits.
    """
    if not (math.isfinite(v) and math.isfinite(a)):
        raise SafetyError(f"brake_joint: velocity {v} rad/s and acceleration {a} rad/s² must be finite")
    if not (a_max > 0.0 and j_max > 0.0 and math.isfinite(a_max) and math.isfinite(j_max)):
        raise SafetyError(f"brake_joint: a_max {a_max} rad/s² and j_max {j_max} rad/s³ must be finite and > 0")
    dur, dist, lo, hi, peak = _brake(float(v), float(a), float(a_max), float(j_max))
    return JointBrake(duration=dur, distance=dist, lo=lo, hi=hi, peak_speed=peak)


@dataclass(frozen=True)
class BrakeEnvelope:
    """Per-joint time-optimal stop, displacements relative to the start position.

    Attributes:
        durations: time to rest per joint [s], shape (n,).
        distance: displacement at rest [rad], shape (n,).
        lo: lowest displacement during the stop [rad], shape (n,).
        hi: highest displacement during the stop [rad], shape (n,).
        peak_speed: largest |velocity| during the stop [rad/s], shape (n,).
    """

    durations: FloatArray
    distance: FloatArray
    lo: FloatArray
    hi: FloatArray
    peak_speed: FloatArray

    @property
    def duration(self) -> float:
        """Time until every joint is at rest [s]."""
        return float(np.max(self.durations))


def brake_envelope(qd: npt.ArrayLike, qdd: npt.ArrayLike, a_max: npt.ArrayLike, j_max: npt.ArrayLike) -> BrakeEnvelope:
    """Time-optimal jerk-limited stop of every joint, independently (no synchronisation).

    Args:
        qd: joint velocities [rad/s], shape (n,).
        qdd: joint accelerations [rad/s²], shape (n,).
        a_max: acceleration limits [rad/s²], shape (n,) or scalar.
        j_max: jerk limits [rad/s³], shape (n,) or scalar.
    """
    try:
        v = np.asarray(qd, dtype=np.float64).ravel()
        a = np.asarray(qdd, dtype=np.float64).ravel()
        n = v.size
        am = np.broadcast_to(np.asarray(a_max, dtype=np.float64), (n,))
        jm = np.broadcast_to(np.asarray(j_max, dtype=np.float64), (n,))
    except Exception as e:  # not numeric, or limits whose shape does not fit (n,)
        raise SafetyError(f"brake_envelope: qd, qdd must be numeric (n,), a_max, j_max scalars or (n,): {e}") from e
    if a.shape != (n,):
        raise SafetyError(f"brake_envelope: qd shape {v.shape} and qdd shape {a.shape} differ")
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(a))):
        raise SafetyError(f"brake_envelope: qd {v.tolist()} and qdd {a.tolist()} must be finite")
    if not (np.all(am > 0.0) and np.all(jm > 0.0) and np.all(np.isfinite(am)) and np.all(np.isfinite(jm))):
        raise SafetyError(f"brake_envelope: a_max {am.tolist()} and j_max {jm.tolist()} must be finite and > 0")
    table = np.array(list(map(_brake, v.tolist(), a.tolist(), am.tolist(), jm.tolist())), dtype=np.float64)
    table = table.reshape(n, 5)
    return BrakeEnvelope(
        durations=table[:, 0],
        distance=table[:, 1],
        lo=table[:, 2],
        hi=table[:, 3],
        peak_speed=table[:, 4],
    )


def brake_envelope_unchecked(
    qd: list[float], qdd: list[float], a_max: list[float], j_max: list[float]
) -> BrakeEnvelope:
    """:func:`brake_envelope` without input validation, for a control loop whose inputs are already checked
    (finite velocities [rad/s] and accelerations [rad/s²], limits [rad/s²], [rad/s³] finite and > 0, all
    lists of the same length n)."""
    n = len(qd)
    table = np.array(list(map(_brake, qd, qdd, a_max, j_max)), dtype=np.float64).reshape(n, 5)
    return BrakeEnvelope(table[:, 0], table[:, 1], table[:, 2], table[:, 3], table[:, 4])


def brake_bound(qd: FloatArray, qdd: FloatArray, a_max: FloatArray, j_max: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Cheap conservative bounds on the stop of each joint (valid when |qdd| <= a_max).

    Args:
        qd: velocities [rad/s], shape (n,).
        qdd: accelerations [rad/s²], shape (n,), |qdd| <= a_max.
        a_max: acceleration limits [rad/s²], shape (n,), > 0.
        j_max: jerk limits [rad/s³], shape (n,), > 0.

    Returns:
        ``(peak_speed_bound [rad/s], excursion_bound [rad])``, each shape (n,): the stop's speed never exceeds
        ``|v| + a²/(2j)`` and it lasts at most ``(|a| + 2 a_max)/j + peak/a_max``, so no position during it
        is farther than ``peak · duration`` from the start.
    """
    peak = np.abs(qd) + (qdd * qdd) / (2.0 * j_max)
    duration = (np.abs(qdd) + 2.0 * a_max) / j_max + peak / a_max
    return peak, peak * duration


def stopping_distance(qd: npt.ArrayLike, qdd: npt.ArrayLike, a_max: npt.ArrayLike, j_max: npt.ArrayLike) -> FloatArray:
    """Signed displacement of each joint until rest under a time-optimal jerk-limited stop [rad], shape (n,).

    Args:
        qd: joint velocities [rad/s], shape (n,).
        qdd: joint accelerations [rad/s²], shape (n,).
        a_max: acceleration limits [rad/s²], shape (n,) or scalar, > 0.
        j_max: jerk limits [rad/s³], shape (n,) or scalar, > 0.
    """
    return brake_envelope(qd, qdd, a_max, j_max).distance
