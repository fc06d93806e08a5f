"""Point-to-point joint motions for calibration: straight joint-space lines, jerk-limited, checked whole.

``q(t) = q0 + Δ s(t)`` with the path parameter ``s`` going 0 → 1 along a time-optimal jerk-limited profile
(ruckig, one degree of freedom, offline): zero velocity and acceleration at both ends. The profile's limits
follow from the caps (:class:`MotionCaps`): ``ṡ ≤ v_joint / max|Δ|`` and ``ṡ ≤ v_tool / max_s |dp/ds|`` (the
tip's path sensitivity, sampled), ``s̈ ≤ a_joint / max|Δ|``, ``s⃛ ≤ j_joint / max|Δ|``. Before a trajectory is
accepted every sample is checked against the joint limits (with the supervisor's margin), the tip against the
workspace box and the sampled tip speed against its cap (the profile is slowed until it holds): a motion that
would be stopped half-way by the supervisor is refused whole
(:class:`~runtime.calibration_routines.errors.MotionRefused`), nothing sent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import ruckig

from hardware.kinematics import RobotKinematics
from runtime.calibration_routines.errors import CalibrationRoutineError, MotionRefused
from safety.limits import SafetyLimits

__all__ = ["MotionCaps", "JointTrajectory", "sample_line", "plan_joint_move"]

FloatArray = npt.NDArray[np.float64]

_PATH_SAMPLES = 64
"""Samples of the tip's path sensitivity |dp/ds| along a move."""


@dataclass(frozen=True)
class MotionCaps:
    """Caps of a planned calibration motion (below the supervisor's limits, which stay the authority).

    Attributes:
        joint_velocity: peak joint speed [rad/s], > 0.
        joint_acceleration: peak joint acceleration [rad/s²], > 0.
        joint_jerk: peak joint jerk [rad/s³], > 0.
        tool_speed: peak tool-tip speed [m/s], > 0.
        min_duration: shortest motion [s], > 0.
    """

    joint_velocity: float = 0.5
    joint_acceleration: float = 2.0
    joint_jerk: float = 20.0
    tool_speed: float = 0.08
    min_duration: float = 0.1

    def __post_init__(self) -> None:
        for name in ("joint_velocity", "joint_acceleration", "joint_jerk", "tool_speed", "min_duration"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise CalibrationRoutineError(f"motion cap {name} must be finite and > 0, got {v!r}")

    @classmethod
    def within(
        cls, limits: SafetyLimits, dt: float, joint_fraction: float = 0.6, tool_fraction: float = 0.85
    ) -> MotionCaps:
        """Caps at ``joint_fraction`` of the supervisor's joint velocity (its per-step bound ``max_step / dt``,
        ``dt`` [s] the setpoint period, included), acceleration and jerk limits, and ``tool_fraction`` of its
        tool speed limit (every sample's tip speed is checked exactly by :func:`plan_joint_move`, so less
        headroom is needed there). With 0.6, ``v + a²/(2 j)`` stays below the supervisor's stoppability bound."""
        for name, f in (("joint_fraction", joint_fraction), ("tool_fraction", tool_fraction)):
            if not (0.0 < f <= 0.9):
                raise CalibrationRoutineError(f"{name} must lie in (0, 0.9], got {f}")
        jl = limits.joints
        v = float(np.min(np.minimum(jl.v_max, jl.max_step / dt)))
        return cls(
            joint_velocity=joint_fraction * v,
            joint_acceleration=joint_fraction * float(np.min(jl.a_max)),
            joint_jerk=joint_fraction * float(np.min(jl.j_max)),
            tool_speed=tool_fraction * limits.max_tool_speed,
        )


@dataclass(frozen=True, eq=False)
class JointTrajectory:
    """A sampled joint trajectory along a straight joint-space line.

    Attributes:
        positions: setpoints [rad], shape (K, n), one per ``dt``; row 0 is one period after the start, the
            last row the goal.
        path: the path parameter ``s`` of each row, shape (K,), ending at exactly 1.
        dt: sample period [s]; duration: the profile's duration [s].
        peak_tool_speed: largest sampled tip speed [m/s].
    """

    positions: FloatArray
    path: FloatArray
    dt: float
    duration: float
    peak_tool_speed: float

    def __post_init__(self) -> None:
        p = np.array(self.positions, dtype=np.float64)
        s = np.array(self.path, dtype=np.float64).reshape(-1)
        if p.ndim != 2 or p.shape[0] < 1 or not np.all(np.isfinite(p)) or s.shape != (p.shape[0],):
            raise CalibrationRoutineError(
                f"trajectory positions must be finite (K >= 1, n) with K path values, got {p.shape}, {s.shape}"
            )
        p.setflags(write=False)
        s.setflags(write=False)
        object.__setattr__(self, "positions", p)
        object.__setattr__(self, "path", s)


def sample_line(q0: npt.ArrayLike, q1: npt.ArrayLike, path: npt.ArrayLike) -> FloatArray:
    """Points ``q0 + s (q1 − q0)`` [rad], shape (K, n), for path values ``s``, shape (K,)."""
    a = np.asarray(q0, dtype=np.float64)
    b = np.asarray(q1, dtype=np.float64)
    s = np.asarray(path, dtype=np.float64).reshape(-1, 1)
    return np.asarray(a + s * (b - a), dtype=np.float64)


def _profile(v: float, a: float, j: float, dt: float) -> tuple[FloatArray, float]:
    """Path values s(k dt), k = 1 … ceil(T / dt) (the last exactly 1), of a 0 → 1 jerk-limited profile."""
    otg = ruckig.Ruckig(1)
    inp = ruckig.InputParameter(1)
    traj = ruckig.Trajectory(1)
    inp.current_position = [0.0]
    inp.current_velocity = [0.0]
    inp.current_acceleration = [0.0]
    inp.target_position = [1.0]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_velocity = [v]
    inp.max_acceleration = [a]
    inp.max_jerk = [j]
    try:
        res = otg.calculate(inp, traj)
    except (ruckig.RuckigError, RuntimeError) as e:
        raise CalibrationRoutineError(f"ruckig refused the move profile (v {v}, a {a}, j {j}): {e}") from e
    if res not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise CalibrationRoutineError(f"ruckig could not plan the move profile: {res}")
    T = float(traj.duration)
    n = max(1, math.ceil(T / dt - 1e-9))
    s = np.array([traj.at_time(min(k * dt, T))[0][0] for k in range(1, n + 1)], dtype=np.float64)
    s[-1] = 1.0
    return np.clip(s, 0.0, 1.0), T


def plan_joint_move(
    q_start: npt.ArrayLike,
    q_goal: npt.ArrayLike,
    dt: float,
    caps: MotionCaps,
    limits: SafetyLimits,
    kin: RobotKinematics,
) -> JointTrajectory:
    """A jerk-limited straight joint move from ``q_start`` to ``q_goal`` [rad], (n,), sampled every ``dt`` [s].

    Args:
        q_start: the current (last accepted) setpoint [rad].
        q_goal: the goal [rad].
        dt: setpoint period [s].
        caps: peak velocity / acceleration / jerk / tool-speed caps.
        limits: the supervisor's limits (joint range with margin, workspace box).
        kin: kinematics with the tool the supervisor uses (for the tip).

    Raises:
        MotionRefused: a sample outside the joint range or the workspace box, or the tip speed cap unmet.
    """
    q0 = np.asarray(q_start, dtype=np.float64)
    q1 = np.asarray(q_goal, dtype=np.float64)
    d = float(np.max(np.abs(q1 - q0)))
    if d < 1e-12:
        return JointTrajectory(positions=q1[None, :].copy(), path=np.ones(1), dt=dt, duration=dt, peak_tool_speed=0.0)
    line = sample_line(q0, q1, np.linspace(0.0, 1.0, _PATH_SAMPLES + 1))
    tips = np.stack([kin.tcp_position(q) for q in line])
    sens = float(np.max(np.linalg.norm(np.diff(tips, axis=0), axis=1)) * _PATH_SAMPLES)  # max |dp/ds| [m]
    v = caps.joint_velocity / d
    if sens > 0.0:
        v = min(v, caps.tool_speed / sens)
    a = caps.joint_acceleration / d
    j = caps.joint_jerk / d
    v = min(v, 1.0 / caps.min_duration)
    jl = limits.joints
    for _ in range(10):
        path, T = _profile(v, a, j, dt)
        pos = sample_line(q0, q1, path)
        for k, q in enumerate(pos):
            below = np.flatnonzero(q < jl.lower)
            above = np.flatnonzero(q > jl.upper)
            if below.size or above.size:
                i = int(below[0]) if below.size else int(above[0])
                bound = jl.lower[i] if below.size else jl.upper[i]
                raise MotionRefused(f"joint A{i + 1} position [rad]", float(q[i]), float(bound), k)
        tips = np.stack([kin.tcp_position(q) for q in pos])
        for k, p in enumerate(tips):
            if not limits.workspace.contains(p):
                excess = float(np.max(np.abs(limits.workspace.to_box(p)) - limits.workspace.half_extents))
                raise MotionRefused(
                    "tool tip distance outside the workspace box [m]",
                    excess,
                    0.0,
                    k,
                    f"tip {np.round(p, 4).tolist()} m",
                )
        prev = np.vstack([kin.tcp_position(q0)[None, :], tips[:-1]])
        speed = float(np.max(np.linalg.norm(tips - prev, axis=1)) / dt)
        if speed <= caps.tool_speed:
            return JointTrajectory(positions=pos, path=path, dt=dt, duration=T, peak_tool_speed=speed)
        v *= 0.95 * caps.tool_speed / speed
        a *= 0.95 * caps.tool_speed / speed
    raise MotionRefused("tool tip speed [m/s]", speed, caps.tool_speed, None, "no profile met the cap")
