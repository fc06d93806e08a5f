"""The supervisor's fused no-violation pass: every RUNNING motion check in one loop over the joints.

:class:`FusedRunningCheck` answers one question — "does the reference path of
:meth:`safety.supervisor.SetpointSupervisor.check` accept this setpoint with nothing to report?" — with
either *yes, certainly* (and the motion estimates the reference would store) or *don't know*. It never says
no: on "don't know" the supervisor runs the reference path (the pure checks of :mod:`safety.checks`), which
finds and describes the violations. So the fast pass can only make a check cheaper, never change a verdict,
provided that whenever it says yes the reference says yes too. It is written to guarantee exactly that:

* joint position, velocity, acceleration, step, tracking and the stoppability bound are computed with the
  reference's own expressions, term for term in the same order, on Python floats (IEEE double, the same
  correctly rounded operations numpy applies element-wise): the same numbers, the same comparisons, the same
  result bit for bit — also the velocity / acceleration estimates handed back for the stop;
* the manipulability is the reference's own number (the same :class:`~safety.tool_kinematics.ToolKinematics`
  call, the same comparison);
* workspace and tool speed are computed differently from the reference (a hand-written 3×3 product,
  ``math.sqrt`` of a sum of squares instead of numpy's ``@``), so they pass only with a margin far above the
  rounding difference (:data:`WORKSPACE_MARGIN`, :data:`SPEED_MARGIN`); a value inside the margin goes to the
  reference path;
* NaN compares false, so every test is written "passes only if the comparison holds": a NaN anywhere falls
  through to the reference path, which reports it.

The equality of both paths on random streams (violations, NaNs, stale states, wrong session states, values
placed on the bounds) is a Hypothesis property test (``tests/test_supervisor_fast_path.py``).

Compiled form: :meth:`FusedRunningCheck.native` builds ``safety._check_kernel.FusedCheck``, the same pass
(the same expressions in IEEE double, built without fused multiply-add, on the very bounds packed here) plus
the tip and manipulability in one call; the supervisor uses it whenever its
:class:`~safety.tool_kinematics.ToolKinematics` runs on the kernel. This class stays the reference the kernel
is tested against (``tests/test_safety_check_kernel.py``) and the fallback when the kernel is not built.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from safety.limits import SafetyLimits

if TYPE_CHECKING:
    from safety import _check_kernel

__all__ = [
    "WORKSPACE_MARGIN",
    "SPEED_MARGIN",
    "FusedRunningCheck",
]

FloatArray = npt.NDArray[np.float64]

WORKSPACE_MARGIN = 1e-9
"""[m] the fused pass accepts a tip only this far inside each face of the workspace box."""
SPEED_MARGIN = 1e-9
"""[-] relative: the fused pass accepts a tool speed only below ``max_tool_speed·(1 − SPEED_MARGIN)``."""


class FusedRunningCheck:
    """Precomputed bounds (as Python floats) and the fused joint and Cartesian passes.

    Args:
        limits: the supervisor's limits.
        dt: the supervisor's nominal period [s].
        a_stop: stop deceleration per joint [rad/s²], shape (n,) (``safety.stop.stop_acceleration``).
        v_bound: the stop's speed bound per joint [rad/s], shape (n,) (``v_limit·(1 − slack)``).
        lower_slack, upper_slack: the stop's position bounds per joint [rad], shape (n,) (limits ∓ slack).

    The bound arrays are the supervisor's own (the very numbers its reference path compares against).
    """

    def __init__(
        self,
        limits: SafetyLimits,
        dt: float,
        a_stop: FloatArray,
        v_bound: FloatArray,
        lower_slack: FloatArray,
        upper_slack: FloatArray,
    ) -> None:
        jl = limits.joints
        self.n = jl.n
        self._dt = float(dt)
        self._dt2 = self._dt * self._dt
        self._hdt = 0.5 * self._dt
        j = jl.j_max
        # per joint: (lower, upper, v_max, a_max, max_step, a_stop, 2·j, 2·a_stop, j, v_bound, lo_s, hi_s)
        self._joint_bounds: list[tuple[float, ...]] = list(
            zip(
                jl.lower.tolist(),
                jl.upper.tolist(),
                jl.v_max.tolist(),
                jl.a_max.tolist(),
                jl.max_step.tolist(),
                a_stop.tolist(),
                (2.0 * j).tolist(),
                (2.0 * a_stop).tolist(),
                j.tolist(),
                v_bound.tolist(),
                lower_slack.tolist(),
                upper_slack.tolist(),
                strict=True,
            )
        )
        self._max_tracking = float(limits.max_tracking_error)
        box = limits.workspace
        self._box_rows: list[list[float]] = box.R_box_base.tolist()
        self._box_t: list[float] = box.t_base_box.tolist()
        self._box_half: list[float] = [h - WORKSPACE_MARGIN for h in box.half_extents.tolist()]
        self._speed_bound = float(limits.max_tool_speed) * (1.0 - SPEED_MARGIN)
        self._w_min = float(limits.min_manipulability)

    def packed(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The bounds of this pass, as the kernel takes them (the very floats the Python pass compares with).

        Returns:
            ``joint_bounds`` shape (n, 12) (per joint: lower, upper [rad], v_max [rad/s], a_max [rad/s²],
            max_step [rad], a_stop [rad/s²], 2·j [rad/s³], 2·a_stop [rad/s²], j [rad/s³], v_bound [rad/s],
            lower_slack, upper_slack [rad]); ``timing`` shape (4,) (dt [s], dt·dt [s²], 0.5·dt [s],
            max_tracking [rad]); ``cartesian`` shape (17,) (R_box_base (9, row-major), t_base_box [m] (3),
            half extents − margin [m] (3), tool speed bound [m/s], w_min [-]).
        """
        joint_bounds = np.array(self._joint_bounds, dtype=np.float64).reshape(self.n, 12)
        timing = np.array([self._dt, self._dt2, self._hdt, self._max_tracking], dtype=np.float64)
        cartesian = np.array(
            [*(x for row in self._box_rows for x in row), *self._box_t, *self._box_half, self._speed_bound,
             self._w_min],
            dtype=np.float64,
        )  # fmt: skip
        return joint_bounds, timing, cartesian

    def native(self, kinematics: _check_kernel.Kinematics) -> _check_kernel.FusedCheck:
        """This pass compiled (``safety._check_kernel.FusedCheck``), computing the tip with ``kinematics``
        (which must be the reference path's own, see :attr:`ToolKinematics.native_kinematics`)."""
        from safety import _check_kernel  # importable: the kinematics object came from it

        return _check_kernel.FusedCheck(kinematics, *self.packed())

    def joints(
        self,
        q: list[float],
        q1: list[float],
        q2: list[float],
        q_meas: list[float] | None,
    ) -> tuple[list[float], list[float]] | None:
        """The joint checks of RUNNING, fused.

        Args:
            q: the setpoint [rad], n values.
            q1, q2: the last two accepted (or seeded) setpoints [rad], n values each.
            q_meas: measured joints [rad] for the tracking check, or None when it does not apply.

        Returns:
            ``(v_est [rad/s], a_fd [rad/s²])`` (n values each, bit-identical to the reference's) when the
            position, velocity, acceleration, step and tracking limits hold and the stop bound
            (``safety.braking.brake_bound``) proves the arm stoppable; None otherwise (the reference decides).
        """
        dt = self._dt
        dt2 = self._dt2
        hdt = self._hdt
        trk = self._max_tracking
        v_est: list[float] = []
        a_fd: list[float] = []
        # |x| <= b is written -b <= x <= b (the same for every float, NaN included: both false)
        for qi, q1i, q2i, b in zip(q, q1, q2, self._joint_bounds, strict=True):
            lo, hi, vmax, amax, step, a_stop, two_j, two_a_stop, jerk, vb, lo_s, hi_s = b
            d = qi - q1i
            v = d / dt  # check_joint_velocity: (q − q_prev)/dt
            a = (qi - 2.0 * q1i + q2i) / dt2  # check_joint_acceleration: (q − 2 q_prev + q_prev2)/(dt·dt)
            if not (lo <= qi <= hi and -vmax <= v <= vmax and -amax <= a <= amax and -step <= d <= step):
                return None
            ve = v + hdt * a  # the supervisor's v_est = v_fd + (0.5·dt)·a_fd
            # safety.braking.brake_bound (valid for |a| <= a_stop), term for term
            aa = abs(a)
            peak = abs(ve) + (a * a) / two_j
            excursion = peak * ((aa + two_a_stop) / jerk + peak / a_stop)
            if not (aa <= a_stop and peak <= vb and qi - excursion >= lo_s and qi + excursion <= hi_s):
                return None
            v_est.append(ve)
            a_fd.append(a)
        if q_meas is not None:
            for q1i, qmi in zip(q1, q_meas, strict=True):
                if not -trk <= q1i - qmi <= trk:  # check_tracking: |q_cmd_prev − q_meas| <= max_err
                    return None
        return v_est, a_fd

    def cartesian(self, p: list[float], p1: list[float], w: float) -> bool:
        """True when the tip p [m] (3 values) is inside the workspace, the tool speed from the previous
        accepted tip p1 [m] below its limit (each by its margin) and the manipulability w [-] (the
        reference's value) not below its minimum; False otherwise (the reference decides)."""
        px, py, pz = p
        tx, ty, tz = self._box_t
        dx, dy, dz = px - tx, py - ty, pz - tz
        for (r0, r1, r2), h in zip(self._box_rows, self._box_half, strict=True):
            if not abs(r0 * dx + r1 * dy + r2 * dz) <= h:
                return False
        ex, ey, ez = px - p1[0], py - p1[1], pz - p1[2]
        if not math.sqrt(ex * ex + ey * ey + ez * ez) / self._dt <= self._speed_bound:
            return False
        return w >= self._w_min  # check_manipulability: ok when w >= w_min
