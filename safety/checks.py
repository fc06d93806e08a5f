"""Pure limit checks: each takes values and limits and returns a :class:`~safety.violation.Violation` or None.

Every check fails closed: NaN or infinity anywhere in its input gives a ``NON_FINITE`` violation (NaN
compares false, so each check is written as "ok only if every comparison holds"), and a wrong shape gives
``INVALID_INPUT``. A check that finds several offending joints or axes reports the worst one; the message
says how many there were. Finite differences use the nominal setpoint period ``dt`` [s]:
velocity ``(q − q_prev)/dt``, acceleration ``(q − 2 q_prev + q_prev2)/dt²``.
"""

from __future__ import annotations

import math
from collections.abc import Collection

import numpy as np
import numpy.typing as npt

from safety.braking import BrakeEnvelope
from safety.limits import CONNECTION_EXCELLENT, JointLimits, WorkspaceBox
from safety.numeric import safe_repr
from safety.violation import Violation, ViolationKind

__all__ = [
    "check_shape",
    "check_finite",
    "check_joint_positions",
    "check_joint_velocity",
    "check_joint_acceleration",
    "check_step",
    "check_stoppable",
    "check_stop_envelope",
    "check_hold",
    "check_workspace",
    "check_tool_speed",
    "check_manipulability",
    "check_staleness",
    "check_clock",
    "check_tracking",
    "check_session",
    "check_connection",
]

FloatArray = npt.NDArray[np.float64]
_AXES = "xyz"


def _non_finite(name: str, x: FloatArray) -> Violation | None:
    bad = np.flatnonzero(~np.isfinite(x))
    if bad.size == 0:
        return None
    i = int(bad[0])
    return Violation(
        ViolationKind.NON_FINITE,
        float(x[i]),
        math.nan,
        i,
        f"{name}[{i}] is {x[i]} ({bad.size} non-finite entries)",
    )


def _shape_mismatch(name: str, x: FloatArray, shape: tuple[int, ...]) -> Violation | None:
    if x.shape == shape:
        return None
    return Violation(
        ViolationKind.INVALID_INPUT,
        float(x.size),
        float(math.prod(shape)),
        None,
        f"{name} must have shape {shape}, got {x.shape}",
    )


def check_shape(name: str, x: npt.ArrayLike, shape: tuple[int, ...]) -> Violation | None:
    """``INVALID_INPUT`` when ``x`` is not numeric or does not have ``shape``."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except Exception:  # TypeError, ValueError, OverflowError, or a hostile __array__
        return Violation(
            ViolationKind.INVALID_INPUT, math.nan, math.nan, None, f"{name} is not numeric: {safe_repr(x)}"
        )
    return _shape_mismatch(name, arr, shape)


def check_finite(name: str, x: FloatArray) -> Violation | None:
    """``NON_FINITE`` naming the first NaN/inf entry of ``x`` (any shape), else None."""
    arr = np.asarray(x, dtype=np.float64).ravel()
    return _non_finite(name, arr)


def _bounded_abs(
    kind: ViolationKind,
    name: str,
    unit: str,
    values: FloatArray,
    bound: FloatArray,
    inputs: tuple[FloatArray, ...],
) -> Violation | None:
    """Violation when any |values[i]| > bound[i] (worst excess reported), NON_FINITE for NaN in ``inputs``."""
    if (np.abs(values) <= bound).all():
        return None
    for k, arr in enumerate(inputs):
        nf = _non_finite(f"{name} input {k}", arr)
        if nf is not None:
            return nf
    excess = np.abs(values) - bound
    i = int(np.argmax(excess))
    count = int(np.count_nonzero(excess > 0.0))
    return Violation(
        kind,
        float(values[i]),
        float(bound[i]),
        i,
        f"{name}[{i}] = {values[i]:.6g} {unit}, limit ±{bound[i]:.6g} {unit} ({count} over)",
    )


def check_joint_positions(q: FloatArray, limits: JointLimits) -> Violation | None:
    """``JOINT_POSITION`` when a joint of q [rad], shape (n,), is outside [lower, upper] (margin applied)."""
    shape = _shape_mismatch("q", q, (limits.n,))
    if shape is not None:
        return shape
    if ((q >= limits.lower) & (q <= limits.upper)).all():
        return None
    nf = _non_finite("q", q)
    if nf is not None:
        return nf
    below = limits.lower - q
    above = q - limits.upper
    excess = np.maximum(below, above)
    i = int(np.argmax(excess))
    count = int(np.count_nonzero(excess > 0.0))
    bound = limits.lower[i] if below[i] > above[i] else limits.upper[i]
    return Violation(
        ViolationKind.JOINT_POSITION,
        float(q[i]),
        float(bound),
        i,
        f"joint {i} at {q[i]:.6g} rad, allowed [{limits.lower[i]:.6g}, {limits.upper[i]:.6g}] rad "
        f"(margin {limits.margin:.4g} rad; {count} joints out)",
    )


def check_joint_velocity(q: FloatArray, q_prev: FloatArray, dt: float, limits: JointLimits) -> Violation | None:
    """``JOINT_VELOCITY`` when |(q − q_prev)/dt| > v_max for a joint. q, q_prev [rad] shape (n,); dt [s]."""
    for name, x in (("q", q), ("q_prev", q_prev)):
        shape = _shape_mismatch(name, x, (limits.n,))
        if shape is not None:
            return shape
    if not (math.isfinite(dt) and dt > 0.0):
        return Violation(ViolationKind.INVALID_INPUT, dt, 0.0, None, f"dt must be finite and > 0 s, got {dt}")
    v = (q - q_prev) / dt
    return _bounded_abs(ViolationKind.JOINT_VELOCITY, "joint velocity", "rad/s", v, limits.v_max, (q, q_prev))


def check_joint_acceleration(
    q: FloatArray, q_prev: FloatArray, q_prev2: FloatArray, dt: float, limits: JointLimits
) -> Violation | None:
    """``JOINT_ACCELERATION`` when |(q − 2 q_prev + q_prev2)/dt²| > a_max. Positions [rad] (n,); dt [s]."""
    for name, x in (("q", q), ("q_prev", q_prev), ("q_prev2", q_prev2)):
        shape = _shape_mismatch(name, x, (limits.n,))
        if shape is not None:
            return shape
    if not (math.isfinite(dt) and dt > 0.0):
        return Violation(ViolationKind.INVALID_INPUT, dt, 0.0, None, f"dt must be finite and > 0 s, got {dt}")
    a = (q - 2.0 * q_prev + q_prev2) / (dt * dt)
    return _bounded_abs(
        ViolationKind.JOINT_ACCELERATION,
        "joint acceleration",
        "rad/s²",
        a,
        limits.a_max,
        (q, q_prev, q_prev2),
    )


def check_step(q: FloatArray, q_prev: FloatArray, limits: JointLimits) -> Violation | None:
    """``STEP`` when |q − q_prev| > max_step for a joint. q, q_prev [rad], shape (n,)."""
    for name, x in (("q", q), ("q_prev", q_prev)):
        shape = _shape_mismatch(name, x, (limits.n,))
        if shape is not None:
            return shape
    return _bounded_abs(ViolationKind.STEP, "joint step", "rad", q - q_prev, limits.max_step, (q, q_prev))


def check_stoppable(
    q: FloatArray,
    envelope: BrakeEnvelope,
    limits: JointLimits,
    v_limit: FloatArray,
    slack: float = 1e-9,
) -> tuple[Violation, ...]:
    """Can the arm stop from here within its limits?

    Args:
        q: joint positions at the start of the stop [rad], shape (n,).
        envelope: the time-optimal stop from the state at ``q`` (displacements relative to ``q``).
        limits: position limits (lower/upper with margin).
        v_limit: speed the stop must not exceed [rad/s], shape (n,).
        slack: the stop must stay this far inside the bounds [rad] and below ``v_limit·(1 − slack)``, so
            that the sampled stop (rounding included) passes the exact checks.

    Returns:
        ``STOP_DISTANCE`` (the stop's position range leaves [lower, upper]) and/or ``STOP_VELOCITY`` (its
        peak speed exceeds ``v_limit``); empty when stoppable. NON_FINITE for NaN input.
    """
    shape = _shape_mismatch("q", q, (limits.n,))
    if shape is not None:
        return (shape,)
    lo = q + envelope.lo
    hi = q + envelope.hi
    out: list[Violation] = []
    if not ((lo >= limits.lower + slack) & (hi <= limits.upper - slack)).all():
        for name, arr in (("q", q), ("stop lo", lo), ("stop hi", hi)):
            nf = _non_finite(name, arr)
            if nf is not None:
                return (nf,)
        below = limits.lower + slack - lo
        above = hi - (limits.upper - slack)
        excess = np.maximum(below, above)
        i = int(np.argmax(excess))
        value, bound = (lo[i], limits.lower[i]) if below[i] > above[i] else (hi[i], limits.upper[i])
        out.append(
            Violation(
                ViolationKind.STOP_DISTANCE,
                float(value),
                float(bound),
                i,
                f"joint {i} would stop at {value:.6g} rad (stop range [{lo[i]:.6g}, {hi[i]:.6g}] rad), "
                f"limit {bound:.6g} rad",
            )
        )
    vb = v_limit * (1.0 - slack)
    if not (envelope.peak_speed <= vb).all():
        nf = _non_finite("stop peak speed", envelope.peak_speed)
        if nf is not None:
            return (nf,)
        i = int(np.argmax(envelope.peak_speed - vb))
        out.append(
            Violation(
                ViolationKind.STOP_VELOCITY,
                float(envelope.peak_speed[i]),
                float(v_limit[i]),
                i,
                f"joint {i}: a jerk-limited stop from here peaks at {envelope.peak_speed[i]:.6g} rad/s, "
                f"limit {v_limit[i]:.6g} rad/s",
            )
        )
    return tuple(out)


def check_stop_envelope(q: FloatArray, lo: FloatArray, hi: FloatArray, tolerance: float) -> Violation | None:
    """``STOP_ENVELOPE`` when q [rad] (n,) leaves [lo − tol, hi + tol], the stop range fixed at stop entry."""
    shape = _shape_mismatch("q", q, lo.shape)
    if shape is not None:
        return shape
    if ((q >= lo - tolerance) & (q <= hi + tolerance)).all():
        return None
    nf = _non_finite("q", q)
    if nf is not None:
        return nf
    below = lo - q
    above = q - hi
    excess = np.maximum(below, above)
    i = int(np.argmax(excess))
    bound = lo[i] if below[i] > above[i] else hi[i]
    return Violation(
        ViolationKind.STOP_ENVELOPE,
        float(q[i]),
        float(bound),
        i,
        f"stopping: joint {i} at {q[i]:.9g} rad left the stop range [{lo[i]:.9g}, {hi[i]:.9g}] rad "
        f"(tolerance {tolerance:.3g} rad)",
    )


def check_hold(q: FloatArray, q_hold: FloatArray, tolerance: float) -> Violation | None:
    """``HOLD_MOTION`` when a joint of q [rad] (n,) differs from the hold position by more than tolerance."""
    shape = _shape_mismatch("q", q, q_hold.shape)
    if shape is not None:
        return shape
    d = q - q_hold
    if (np.abs(d) <= tolerance).all():
        return None
    nf = _non_finite("q", q)
    if nf is not None:
        return nf
    i = int(np.argmax(np.abs(d)))
    return Violation(
        ViolationKind.HOLD_MOTION,
        float(d[i]),
        float(tolerance),
        i,
        f"holding: joint {i} setpoint differs from the hold position {q_hold[i]:.9g} rad by {d[i]:.3g} rad "
        f"(tolerance {tolerance:.3g} rad)",
    )


def check_workspace(p_base: FloatArray, box: WorkspaceBox) -> Violation | None:
    """``WORKSPACE`` when the tip p_base [m], shape (3,), is outside the box.

    The value is the tip coordinate in the box centre frame [m] on the worst axis, the bound that axis's
    half extent [m] (with the sign of the side crossed).
    """
    shape = _shape_mismatch("tip position", p_base, (3,))
    if shape is not None:
        return shape
    p_box = box.R_box_base @ (p_base - box.t_base_box)
    if (np.abs(p_box) <= box.half_extents).all():
        return None
    nf = _non_finite("tip position", p_base)
    if nf is not None:
        return nf
    excess = np.abs(p_box) - box.half_extents
    i = int(np.argmax(excess))
    bound = math.copysign(float(box.half_extents[i]), float(p_box[i]))
    return Violation(
        ViolationKind.WORKSPACE,
        float(p_box[i]),
        bound,
        i,
        f"tool tip {_AXES[i]} = {p_box[i]:.6g} m in the box frame, allowed ±{box.half_extents[i]:.6g} m "
        f"(tip in base {np.round(p_base, 5).tolist()} m)",
    )


def check_tool_speed(p: FloatArray, p_prev: FloatArray, dt: float, v_max: float) -> Violation | None:
    """``TOOL_SPEED`` when ‖p − p_prev‖/dt > v_max. p, p_prev [m] shape (3,); dt [s]; v_max [m/s]."""
    for name, x in (("tip position", p), ("previous tip position", p_prev)):
        shape = _shape_mismatch(name, x, (3,))
        if shape is not None:
            return shape
    if not (math.isfinite(dt) and dt > 0.0):
        return Violation(ViolationKind.INVALID_INPUT, dt, 0.0, None, f"dt must be finite and > 0 s, got {dt}")
    d = p - p_prev
    speed = math.sqrt(float(d @ d)) / dt
    if speed <= v_max:
        return None
    for name, x in (("tip position", p), ("previous tip position", p_prev)):
        nf = _non_finite(name, x)
        if nf is not None:
            return nf
    return Violation(
        ViolationKind.TOOL_SPEED, speed, v_max, None, f"tool tip speed {speed:.6g} m/s, limit {v_max:.6g} m/s"
    )


def check_manipulability(w: float, w_min: float) -> Violation | None:
    """``SINGULARITY`` when the manipulability w [-] is below w_min [-] (NaN → NON_FINITE)."""
    if w >= w_min:
        return None
    if not math.isfinite(w):
        return Violation(ViolationKind.NON_FINITE, w, w_min, None, f"manipulability is {w}")
    return Violation(
        ViolationKind.SINGULARITY,
        w,
        w_min,
        None,
        f"manipulability sqrt(det(J Jᵀ)) = {w:.6g}, minimum {w_min:.6g} (too close to a singularity)",
    )


def check_staleness(now: float, received: float, timeout: float, future_tolerance: float = 1e-3) -> Violation | None:
    """``STALE_STATE`` when the arm state is older than ``timeout`` [s] or from the future.

    Args:
        now: the caller's monotonic time [s].
        received: monotonic time at which the state arrived [s], or a lower bound of it (the age is then an
            upper bound: a state can be judged stale early, never late).
        timeout: largest allowed age [s].
        future_tolerance: how far ``received`` may lie after ``now`` (a race between threads) [s].
    """
    age = now - received
    if -future_tolerance <= age <= timeout:
        return None
    if not (math.isfinite(now) and math.isfinite(received)):
        return Violation(
            ViolationKind.NON_FINITE,
            age,
            timeout,
            None,
            f"state age is not finite (now {now}, received {received})",
        )
    if age < 0.0:
        return Violation(
            ViolationKind.STALE_STATE,
            age,
            -future_tolerance,
            None,
            f"arm state received {-age:.6g} s in the future (tolerance {future_tolerance:.3g} s)",
        )
    return Violation(
        ViolationKind.STALE_STATE,
        age,
        timeout,
        None,
        f"arm state is {age:.6g} s old, timeout {timeout:.6g} s",
    )


def check_clock(now: float, previous: float | None) -> Violation | None:
    """``CLOCK`` when the monotonic time now [s] is before previous [s]; NON_FINITE when now is NaN."""
    if not math.isfinite(now):
        return Violation(ViolationKind.NON_FINITE, now, math.nan, None, f"now is {now}")
    if previous is None or now >= previous:
        return None
    return Violation(
        ViolationKind.CLOCK,
        now,
        previous,
        None,
        f"time went backwards: now {now:.9g} s < previous {previous:.9g} s",
    )


def check_tracking(q_cmd_prev: FloatArray, q_meas: FloatArray, max_err: float) -> Violation | None:
    """``TRACKING_ERROR`` when |q_cmd_prev − q_meas| > max_err [rad] for a joint; arrays [rad] shape (n,)."""
    shape = _shape_mismatch("measured q", q_meas, q_cmd_prev.shape)
    if shape is not None:
        return shape
    e = q_cmd_prev - q_meas
    if (np.abs(e) <= max_err).all():
        return None
    for name, x in (("commanded q", q_cmd_prev), ("measured q", q_meas)):
        nf = _non_finite(name, x)
        if nf is not None:
            return nf
    i = int(np.argmax(np.abs(e)))
    return Violation(
        ViolationKind.TRACKING_ERROR,
        float(e[i]),
        max_err,
        i,
        f"joint {i}: commanded {q_cmd_prev[i]:.6g} rad, measured {q_meas[i]:.6g} rad, error {e[i]:.4g} rad, "
        f"limit ±{max_err:.4g} rad",
    )


def check_connection(quality: int, minimum: int) -> Violation | None:
    """``CONNECTION_QUALITY`` when the arm's connection-quality value (FRI: POOR 0, FAIR 1, GOOD 2, EXCELLENT 3)
    is below ``minimum`` — or above EXCELLENT, which no FRI arm sends (fail closed)."""
    if minimum <= quality <= CONNECTION_EXCELLENT:
        return None
    why = (
        f"is below {minimum}, the lowest that allows commanding"
        if quality < minimum
        else f"is not an FRI connection quality (at most {CONNECTION_EXCELLENT})"
    )
    return Violation(
        ViolationKind.CONNECTION_QUALITY,
        float(quality),
        float(minimum),
        None,
        f"arm connection quality {quality} {why} (FRI: POOR 0, FAIR 1, GOOD 2, EXCELLENT 3)",
    )


def check_session(state: int, allowed: Collection[int]) -> Violation | None:
    """``SESSION_STATE`` when the arm's session-state value is not in ``allowed`` (bound NaN: a set)."""
    if state in allowed:
        return None
    return Violation(
        ViolationKind.SESSION_STATE,
        float(state),
        math.nan,
        None,
        f"arm session state {state} does not allow commanding; allowed states: {sorted(allowed)}",
    )
