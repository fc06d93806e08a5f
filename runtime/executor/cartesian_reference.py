"""Jerk-limited Cartesian reference of the tool tip through waypoints (Ruckig, online, 3 DoF).

The planner's waypoints arrive in the TASK frame; they are mapped into the BASE frame with the calibration's
``T_base_task`` and the whole reference lives in base coordinates. Only the tip position is generated; the
tool orientation is held constant by the controller (the orientation at the start of the motion).

How the motion is shaped (all decided here, documented for review):

* **Limits as a norm bound.** Ruckig limits each axis separately. Each axis gets ``limit / √3`` for speed,
  acceleration and jerk, so the Euclidean norm of the tip's velocity, acceleration and jerk can never exceed
  the configured tool limits, whatever the direction and whatever the synchronisation Ruckig falls back to
  (``‖x‖ ≤ √3 · max|x_i|``). This is the conservative safe choice: along a single axis the tip moves at
  ``limit / √3`` (58 % of the limit). The per-axis box only changes while the tip is at rest (see the slow
  group below), so the bound also holds across target switches: a state that Ruckig produced under a box is
  a valid initial state for a new trajectory under the same box.
* **Pass-through waypoints.** The community Ruckig has no intermediate waypoints, so the reference is run
  ONLINE: Ruckig heads for one waypoint at a time (target velocity zero) and the target is switched to the
  next waypoint as soon as the tip is within ``blend_radius`` (default 3 mm) of the current one. The tip thus
  passes within the blend radius of every intermediate waypoint without stopping; the last waypoint is
  reached exactly, at rest. Phase synchronisation is requested, so rest-to-rest segments are straight lines.
* **Slower near the tissue.** The waypoints at the end of the list that lie within ``near_tissue_radius`` of
  the final target form the slow group. The point where the path enters that sphere is inserted as a stop:
  the tip comes to rest there (fast limits), then proceeds through the slow group with the speed limit
  ``tool_speed_near_tissue`` (same acceleration and jerk limits). If the motion starts inside the sphere the
  whole motion is slow. An earlier segment that passes through the sphere (a path that loops back over the
  target) is slow too, from a stop where it enters; the segment after it may speed up again. If the entry
  point falls within ``min_spacing`` of the waypoint before it or of the
  one after it (a waypoint on the sphere, a radius of ~0), the waypoint before becomes the stop instead: the
  slow segment always starts from rest, never with a brake that carries fast motion into the sphere.
* **Near-duplicates dropped.** A waypoint closer than ``min_spacing`` (default 1 mm; never less than 1 nm,
  as a segment of rounding error makes Ruckig raise) to the previously kept one (or to the start) is dropped;
  the last waypoint is always kept (an intermediate one too close to it is dropped instead).
* **Ruckig's own exceptions** (it raises on some numerical failures instead of returning an error code)
  become :class:`ExecutorError` naming the target and the state, like its error codes: the loop stops.

Per cycle :meth:`CartesianReference.step` costs one Ruckig update (a new trajectory calculation only when the
target changes) and a few small array copies; nothing is allocated in proportion to the waypoint count. The
control loop calls :meth:`CartesianReference.advance`, the same update written into two reused arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np
import numpy.typing as npt
import ruckig

from runtime.cell_config import ControlConfig
from runtime.executor.errors import ExecutorError
from runtime.executor.frames import check_transform, transform_points

__all__ = [
    "DEFAULT_BLEND_RADIUS",
    "DEFAULT_MIN_SPACING",
    "ReferenceLimits",
    "TargetKind",
    "ReferenceTarget",
    "CartesianSetpoint",
    "CartesianReference",
]

DEFAULT_BLEND_RADIUS = 0.003
"""[m] distance to an intermediate waypoint at which the reference switches to the next one."""
DEFAULT_MIN_SPACING = 0.001
"""[m] waypoints closer than this to the previously kept one are dropped."""

_SQRT3 = math.sqrt(3.0)
_DOFS = 3
_COINCIDENT = 1e-9  # [m] targets closer than this are one point (floor under min_spacing)


def _positive(name: str, value: float, upper: float = math.inf, allow_zero: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0.0 if allow_zero else value > 0.0) and value <= upper
    if not ok:
        low = "[0" if allow_zero else "(0"
        raise ExecutorError(f"{name} must be finite and within {low}, {upper}], got {value!r}")


@dataclass(frozen=True)
class ReferenceLimits:
    """Tool-tip limits and shaping parameters of the Cartesian reference (Euclidean norms, base frame).

    Attributes:
        tool_speed: tip speed limit away from the tissue [m/s].
        tool_speed_near_tissue: tip speed limit in the slow group [m/s], ≤ ``tool_speed``.
        tool_acceleration: tip acceleration limit [m/s²].
        tool_jerk: tip jerk limit [m/s³].
        near_tissue_radius: radius of the sphere about the final target inside which the motion is slow [m]
            (0 disables the slow group).
        blend_radius: pass-through distance at intermediate waypoints [m].
        min_spacing: waypoints closer than this to the previous kept one are dropped [m].
    """

    tool_speed: float
    tool_speed_near_tissue: float
    tool_acceleration: float
    tool_jerk: float
    near_tissue_radius: float
    blend_radius: float = DEFAULT_BLEND_RADIUS
    min_spacing: float = DEFAULT_MIN_SPACING

    def __post_init__(self) -> None:
        _positive("tool_speed [m/s]", self.tool_speed, 1.0)
        _positive("tool_speed_near_tissue [m/s]", self.tool_speed_near_tissue, self.tool_speed)
        _positive("tool_acceleration [m/s^2]", self.tool_acceleration, 10.0)
        _positive("tool_jerk [m/s^3]", self.tool_jerk, 100.0)
        _positive("near_tissue_radius [m]", self.near_tissue_radius, 1.0, allow_zero=True)
        _positive("blend_radius [m]", self.blend_radius, 0.05, allow_zero=True)
        _positive("min_spacing [m]", self.min_spacing, 0.05, allow_zero=True)

    @classmethod
    def from_control(
        cls,
        control: ControlConfig,
        blend_radius: float = DEFAULT_BLEND_RADIUS,
        min_spacing: float = DEFAULT_MIN_SPACING,
    ) -> ReferenceLimits:
        """Limits from the cell's ``control`` section ."""
        return cls(
            tool_speed=control.tool_speed,
            tool_speed_near_tissue=min(control.tool_speed_near_tissue, control.tool_speed),
            tool_acceleration=control.tool_acceleration,
            tool_jerk=control.tool_jerk,
            near_tissue_radius=control.near_tissue_radius,
            blend_radius=blend_radius,
            min_spacing=min_spacing,
        )


class TargetKind(str, Enum):
    """How the reference treats one target."""

    BLEND = "blend"
    """Intermediate waypoint: switch to the next one within the blend radius."""
    STOP = "stop"
    """Entry into the slow group: come to rest exactly, then continue with the slow limits."""
    FINAL = "final"
    """Last waypoint: reached exactly, at rest."""


@dataclass(frozen=True)
class ReferenceTarget:
    """One target of the reference, in the base frame.

    Attributes:
        position: [m], shape (3,).
        speed: speed limit (Euclidean) on the way to this target [m/s].
        kind: how the target is passed.
        source_index: index of the planner waypoint this target belongs to (for a STOP inserted at the
            slow-group boundary: the waypoint the segment leads to).
    """

    position: npt.NDArray[np.float64]
    speed: float
    kind: TargetKind
    source_index: int

    def __post_init__(self) -> None:
        if self.position.shape != (3,) or not np.all(np.isfinite(self.position)):
            raise ExecutorError(f"target position must be finite with shape (3,), got {self.position!r}")
        _positive("target speed [m/s]", self.speed, 1.0)


@dataclass(frozen=True)
class CartesianSetpoint:
    """The tip reference at one control cycle, base frame.

    Attributes:
        p: position [m], shape (3,).
        v: velocity [m/s], shape (3,).
        a: acceleration [m/s²], shape (3,).
        time: time since the start of the motion [s].
        target_index: index (into the planner's waypoint list) of the waypoint this sample heads for.
        finished: True once the last waypoint is reached exactly, at rest.
    """

    p: npt.NDArray[np.float64]
    v: npt.NDArray[np.float64]
    a: npt.NDArray[np.float64]
    time: float
    target_index: int
    finished: bool

    def __post_init__(self) -> None:
        # Cheap on purpose (per-cycle path): shapes, and one finiteness test over the 9 numbers.
        if self.p.shape != (3,) or self.v.shape != (3,) or self.a.shape != (3,):
            raise ExecutorError(
                f"setpoint arrays must have shape (3,), got p {self.p.shape}, v {self.v.shape}, a {self.a.shape}"
            )
        if not math.isfinite(sum(self.p.tolist()) + sum(self.v.tolist()) + sum(self.a.tolist())):
            raise ExecutorError(f"setpoint must be finite, got p={self.p}, v={self.v}, a={self.a}")


def _as_point(value: npt.ArrayLike, name: str) -> npt.NDArray[np.float64]:
    try:
        p = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ExecutorError(f"{name} must be a 3-vector of floats [m], got {value!r}") from e
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ExecutorError(f"{name} must be finite with shape (3,) [m], got {p.tolist()}")
    return p


def _as_waypoints(waypoints: npt.ArrayLike) -> npt.NDArray[np.float64]:
    try:
        w = np.array(waypoints, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ExecutorError(f"waypoints must be an (N, 3) array of floats [m], got {waypoints!r}") from e
    if w.ndim == 1 and w.shape == (3,):
        w = w[None, :]
    if w.ndim != 2 or w.shape[1] != 3 or w.shape[0] < 1:
        raise ExecutorError(f"waypoints must have shape (N, 3) with N >= 1, got {w.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(w), axis=1))
    if bad.size:
        i = int(bad[0])
        raise ExecutorError(f"waypoint {i} must be finite, got {w[i].tolist()} ({bad.size} non-finite rows)")
    return w


def _sphere_entry(
    a: npt.NDArray[np.float64], b: npt.NDArray[np.float64], c: npt.NDArray[np.float64], r: float
) -> npt.NDArray[np.float64]:
    """Point where segment a→b first enters the sphere (centre c, radius r [m]); a outside, b inside or beyond it
    (a segment that passes through). Shape (3,)."""
    d = b - a
    f = a - c
    qa = float(d @ d)
    qb = 2.0 * float(f @ d)
    qc = float(f @ f) - r * r
    disc = max(qb * qb - 4.0 * qa * qc, 0.0)
    s = (-qb - math.sqrt(disc)) / (2.0 * qa)
    return a + min(max(s, 0.0), 1.0) * d


def _segment_distance(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64], c: npt.NDArray[np.float64]) -> float:
    """Distance [m] from point ``c`` to the segment ``a``–``b`` (each shape (3,), [m])."""
    d = b - a
    dd = float(d @ d)
    s = 0.0 if dd == 0.0 else min(max(float((c - a) @ d) / dd, 0.0), 1.0)
    return float(np.linalg.norm(a + s * d - c))


def _build_targets(
    start: npt.NDArray[np.float64], wp: npt.NDArray[np.float64], lim: ReferenceLimits
) -> list[ReferenceTarget]:
    """Drop near-duplicates, find the slow group, insert its entry stop. Positions in base [m]."""
    n = wp.shape[0]
    # Two targets closer than _COINCIDENT (whatever min_spacing says, 0 included) make a segment of rounding
    # error that Ruckig cannot time (it raises in its step 2), so the floor applies to every spacing below.
    spacing = max(lim.min_spacing, _COINCIDENT)
    kept: list[int] = []
    prev = start
    for i in range(n - 1):
        if float(np.linalg.norm(wp[i] - prev)) >= spacing:
            kept.append(i)
            prev = wp[i]
    if kept and float(np.linalg.norm(wp[n - 1] - wp[kept[-1]])) < spacing:
        kept.pop()
    kept.append(n - 1)

    final = wp[n - 1]
    r = lim.near_tissue_radius
    # First kept index of the longest suffix lying inside the near-tissue sphere.
    j = len(kept) - 1
    while j > 0 and float(np.linalg.norm(wp[kept[j - 1]] - final)) <= r:
        j -= 1
    start_inside = j == 0 and float(np.linalg.norm(start - final)) <= r
    targets: list[ReferenceTarget] = []
    for m, i in enumerate(kept):
        a = start if m == 0 else wp[kept[m - 1]]
        # A segment before the final approach that passes through the sphere (a sampled path may loop back over
        # the attachment) is slow too, from its own entry stop: the tip never crosses the tissue's
        # neighbourhood at full speed. After it leaves the sphere the next segment may speed up again.
        passes = m < j and r > 0.0 and _segment_distance(a, wp[i], final) <= r
        # (a segment that starts inside the sphere follows one that was slow already: no entry stop)
        enters_here = passes and float(np.linalg.norm(a - final)) > r
        if (m == j and not start_inside and r > 0.0) or enters_here:
            entry = _sphere_entry(a, wp[i], final, r)
            on_entry = float(np.linalg.norm(wp[i] - entry)) < spacing  # wp[i] on the sphere, or r ~ 0
            if not on_entry and float(np.linalg.norm(entry - a)) >= spacing:
                targets.append(ReferenceTarget(entry, lim.tool_speed, TargetKind.STOP, i))
            elif targets:  # the previous waypoint already sits on the sphere, or wp[i] does: stop at the previous
                # one, so that the slow segment starts from rest (never a brake that runs into the sphere)
                t = targets[-1]
                targets[-1] = ReferenceTarget(t.position, t.speed, TargetKind.STOP, t.source_index)
        slow = (m >= j and r > 0.0) or passes
        kind = TargetKind.FINAL if m == len(kept) - 1 else TargetKind.BLEND
        speed = lim.tool_speed_near_tissue if slow else lim.tool_speed
        targets.append(ReferenceTarget(wp[i].copy(), speed, kind, i))
    return targets


class CartesianReference:
    """Online jerk-limited reference of the tip through waypoints (see the module docstring for the shaping).

    Args:
        start: tip position at the start of the motion, BASE frame [m], shape (3,).
        waypoints: planner waypoints in the TASK frame [m], shape (N, 3) (or (3,) for one point).
        T_base_task: calibration transform, shape (4, 4); pass the identity for base-frame waypoints.
        limits: tool limits and shaping.
        dt: control period [s], in [1e-4, 0.1].
        start_velocity: tip velocity at the start [m/s], shape (3,); zero when None. It should lie within the
            per-axis box (``tool_speed / √3`` per axis), otherwise Ruckig first brakes it into the box and
            the norm bound does not hold during that braking.
        start_acceleration: likewise [m/s²], shape (3,).

    Raises:
        ExecutorError: a waypoint that is not finite or has the wrong shape (naming its index and value), an
            invalid transform, start or period.

    Not thread-safe; one instance per motion. Call :meth:`step` (or :meth:`advance`, its allocation-free
    form) once per control cycle.
    """

    def __init__(
        self,
        start: npt.ArrayLike,
        waypoints: npt.ArrayLike,
        T_base_task: npt.ArrayLike,
        limits: ReferenceLimits,
        dt: float,
        start_velocity: npt.ArrayLike | None = None,
        start_acceleration: npt.ArrayLike | None = None,
    ) -> None:
        if not (math.isfinite(dt) and 1e-4 <= dt <= 0.1):
            raise ExecutorError(f"dt must be within [1e-4, 0.1] s, got {dt!r}")
        self.dt = float(dt)
        self.limits = limits
        self.T_base_task = check_transform(T_base_task, "T_base_task")
        self.start = _as_point(start, "start")
        self.waypoints_task = _as_waypoints(waypoints)
        self.waypoints_base = transform_points(self.T_base_task, self.waypoints_task)
        v0 = np.zeros(3) if start_velocity is None else _as_point(start_velocity, "start_velocity")
        a0 = np.zeros(3) if start_acceleration is None else _as_point(start_acceleration, "start_acceleration")
        self.targets: tuple[ReferenceTarget, ...] = tuple(_build_targets(self.start, self.waypoints_base, limits))

        self._otg = ruckig.Ruckig(_DOFS, self.dt)
        self._inp = ruckig.InputParameter(_DOFS)
        self._out = ruckig.OutputParameter(_DOFS)
        self._inp.current_position = self.start.tolist()
        self._inp.current_velocity = v0.tolist()
        self._inp.current_acceleration = a0.tolist()
        self._inp.synchronization = ruckig.Synchronization.Phase
        self._acc_axis = [limits.tool_acceleration / _SQRT3] * _DOFS
        self._jerk_axis = [limits.tool_jerk / _SQRT3] * _DOFS
        self._k = 0
        self._steps = 0
        self._blend2 = limits.blend_radius**2
        self._last: CartesianSetpoint | None = None
        self._finished = False
        self._sample_target = self.targets[0].source_index
        self._p_buf = self.start.copy()
        self._v_buf = v0.copy()
        self._aim(0)

    @property
    def final_position(self) -> npt.NDArray[np.float64]:
        """The last waypoint in the base frame [m], shape (3,)."""
        return self.targets[-1].position.copy()

    @property
    def target(self) -> ReferenceTarget:
        """The target currently pursued."""
        return self.targets[self._k]

    @property
    def finished(self) -> bool:
        """True once the last waypoint is reached exactly, at rest (the last sample was the final one)."""
        return self._finished

    def _aim(self, k: int) -> None:
        t = self.targets[k]
        self._k = k
        self._target_xyz = (float(t.position[0]), float(t.position[1]), float(t.position[2]))
        self._inp.target_position = list(self._target_xyz)
        self._inp.target_velocity = [0.0, 0.0, 0.0]
        self._inp.target_acceleration = [0.0, 0.0, 0.0]
        self._inp.max_velocity = [t.speed / _SQRT3] * _DOFS
        self._inp.max_acceleration = self._acc_axis
        self._inp.max_jerk = self._jerk_axis

    def step(self) -> CartesianSetpoint:
        """Advance one control period and return the reference at the new time (t + dt).

        Raises:
            ExecutorError: Ruckig reported an error (the message carries its result code and the state), or
                it produced a value that is not finite.
        """
        if self._finished:
            if self._last is None:  # finished through advance(): the final sample, as a setpoint
                self._last = self._setpoint()
            return self._last
        self._update()
        sp = self._setpoint()
        self._last = sp
        return sp

    def advance(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """:meth:`step` without the :class:`CartesianSetpoint` (the control loop's per-cycle path).

        Returns:
            (position [m], velocity [m/s]) at the new time, base frame, each shape (3,): two arrays owned
            by this reference and overwritten by the next call (copy them to keep them). Once finished, the
            final sample again.

        Raises:
            ExecutorError: as :meth:`step`.
        """
        if not self._finished:
            self._update()
            self._last = None
        out = self._out  # the newest sample, whichever of step() and advance() took it
        self._p_buf[:] = out.new_position
        self._v_buf[:] = out.new_velocity
        return self._p_buf, self._v_buf

    def _setpoint(self) -> CartesianSetpoint:
        out = self._out
        return CartesianSetpoint(
            p=np.array(out.new_position),
            v=np.array(out.new_velocity),
            a=np.array(out.new_acceleration),
            time=self._steps * self.dt,
            target_index=self._sample_target,
            finished=self._finished,
        )

    def _update(self) -> None:
        """One Ruckig update: the new sample is in ``self._out``; the target advances as shaped."""
        try:
            res = self._otg.update(self._inp, self._out)
        except (ruckig.RuckigError, RuntimeError) as e:  # a numerical failure ruckig raises instead of returns
            raise ExecutorError(
                f"ruckig raised heading for target {self._k} at {self._target_xyz} from "
                f"p={self._inp.current_position}, v={self._inp.current_velocity}, "
                f"a={self._inp.current_acceleration}: {e}"
            ) from e
        if res != ruckig.Result.Working and res != ruckig.Result.Finished:
            raise ExecutorError(
                f"ruckig failed with {res} heading for target {self._k} at {self._target_xyz} from "
                f"p={self._inp.current_position}, v={self._inp.current_velocity}, "
                f"a={self._inp.current_acceleration}; valid results: Working, Finished"
            )
        out = self._out
        pos = out.new_position
        vel = out.new_velocity
        acc = out.new_acceleration
        # Cheap on purpose (per-cycle path): one finiteness test over the 9 numbers (as CartesianSetpoint's)
        if not math.isfinite(sum(pos) + sum(vel) + sum(acc)):
            raise ExecutorError(f"ruckig produced a setpoint that is not finite: p={pos}, v={vel}, a={acc}")
        out.pass_to_input(self._inp)
        self._steps += 1
        target = self.targets[self._k]
        self._sample_target = target.source_index
        done = res == ruckig.Result.Finished
        self._finished = done and target.kind is TargetKind.FINAL
        if target.kind is TargetKind.BLEND:
            tx, ty, tz = self._target_xyz
            d2 = (pos[0] - tx) ** 2 + (pos[1] - ty) ** 2 + (pos[2] - tz) ** 2
            if done or d2 <= self._blend2:
                self._aim(self._k + 1)
        elif target.kind is TargetKind.STOP and done:
            self._aim(self._k + 1)

    def plan_duration(self) -> float:
        """Estimated duration of the whole motion [s].

        Sum of the rest-to-rest Ruckig durations of the segments between consecutive targets (under each
        segment's limits). Blending removes the stops at intermediate waypoints, so the executed motion is
        usually somewhat shorter; it is an estimate, not a bound.
        """
        otg = ruckig.Ruckig(_DOFS)
        total = 0.0
        prev = self.start
        for t in self.targets:
            inp = ruckig.InputParameter(_DOFS)
            inp.current_position = prev.tolist()
            inp.target_position = t.position.tolist()
            inp.max_velocity = [t.speed / _SQRT3] * _DOFS
            inp.max_acceleration = self._acc_axis
            inp.max_jerk = self._jerk_axis
            inp.synchronization = ruckig.Synchronization.Phase
            traj = ruckig.Trajectory(_DOFS)
            try:
                res = otg.calculate(inp, traj)
            except (ruckig.RuckigError, RuntimeError) as e:
                raise ExecutorError(f"ruckig could not estimate the segment to {t.position.tolist()}: {e}") from e
            if res != ruckig.Result.Working and res != ruckig.Result.Finished:
                raise ExecutorError(f"ruckig could not estimate the segment to {t.position.tolist()}: {res}")
            total += float(traj.duration)
            prev = t.position
        return total
