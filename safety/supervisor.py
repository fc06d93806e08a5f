"""The setpoint supervisor: every joint setpoint is checked before it is sent; a violation latches a stop.

Usage in the control loop (one call per setpoint, in the executor's thread)::

    snapshot = ArmSnapshot(q_meas, session_state, received, connection_quality=quality)
    verdict = supervisor.check(q_cmd, time.monotonic(), snapshot)
    if verdict.ok:
        arm.send_joint_position(verdict.q)
    else:
        cautery.off()                                    # first
        s = supervisor.stop_start()                      # then a jerk-limited stop ...
        stop = plan_joint_stop(s.q, s.qd, s.qdd, limits.joints, supervisor.dt)
        # ... whose rows are sent, each through supervisor.check(), then the rest position (HOLD).

Modes (:class:`~safety.mode.SupervisorMode`):

RUNNING
    All checks block, measured against the previous *accepted* setpoints (finite differences at the nominal
    period ``dt``): non-finite / shape, joint position (margin applied), joint velocity, acceleration, step,
    stoppability (the time-optimal jerk-limited stop from the new state must stay inside the position
    limits and below the velocity limit), tool tip inside the workspace box, tool speed, manipulability,
    arm-state age, tracking error (last accepted command vs measured), session state, connection quality,
    clock, e-stop.
    The first setpoint is measured against the measured joints, assumed at rest.
STOPPING
    Entered on the first rejected setpoint or :meth:`SetpointSupervisor.trip`. Blocking: non-finite /
    shape of the setpoint, joint position, velocity, acceleration, step, the stop envelope (each joint must
    stay inside the position range of the time-optimal stop from the last accepted state, as planned by
    :func:`safety.stop.plan_joint_stop`) and the stop deadline (planned duration + grace). Workspace, tool
    speed, singularity, arm state, tracking, session, connection and e-stop are reported, never block the
    stop.
    A setpoint equal to the previous one (at rest) moves to HOLD; a rejected one moves to HOLD too.
HOLD
    Only the hold position (the last accepted setpoint) passes.

Back to RUNNING only through :meth:`SetpointSupervisor.reset` with an operator acknowledgement.

Fast path: in RUNNING, the fused pass first tries to prove, in one pass over the joints (the reference's own
expressions) and one tip / manipulability computation, that the setpoint passes every check with nothing to
report; only then is it accepted directly. It runs compiled (``safety._check_kernel.FusedCheck``: joints,
kinematics and Cartesian tests in one call, sharing its kinematics object with the reference path) when the
supervisor's :class:`~safety.tool_kinematics.ToolKinematics` is native, else as
:class:`~safety.fused_check.FusedRunningCheck` (Python floats), the reference the kernel is tested against.
Whenever it cannot (any violation, any NaN, a tip within 1e-9 of the workspace or tool-speed bound, a stop the
cheap bound cannot prove, STOPPING, HOLD, no history yet) the reference path below — the pure checks of
:mod:`safety.checks` — decides and describes. Both give the same verdict and the same state (a property test
compares them on random streams); ``fast_path=False`` runs the reference path only.

Events: every violation becomes a :class:`~safety.violation.SafetyEvent` (value and bound included) in a
bounded log and is passed to the optional ``on_event`` callback, called after the check has released its
lock, in the caller's thread: it must be cheap and must not block (put it on a queue). Violations that only
repeat (same kind, reported or rejected without a mode change) are logged once, when they start.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from safety.arm_snapshot import ArmSnapshot
from safety.braking import BrakeEnvelope, brake_bound, brake_envelope_unchecked
from safety.checks import (
    check_clock,
    check_connection,
    check_hold,
    check_joint_acceleration,
    check_joint_positions,
    check_joint_velocity,
    check_manipulability,
    check_session,
    check_staleness,
    check_step,
    check_stop_envelope,
    check_stoppable,
    check_tool_speed,
    check_tracking,
    check_workspace,
)
from safety.errors import KinematicsError, SafetyError
from safety.estop import EStopLatch
from safety.fused_check import FusedRunningCheck
from safety.limits import CONNECTION_EXCELLENT, SafetyLimits
from safety.mode import SupervisorMode
from safety.numeric import as_float, real_array, require_number, safe_repr
from safety.stop import MotionState, stop_acceleration
from safety.tool_kinematics import ToolKinematics
from safety.violation import SafetyAction, SafetyEvent, Violation, ViolationKind

if TYPE_CHECKING:
    from safety import _check_kernel

__all__ = ["Verdict", "StopBounds", "SetpointSupervisor"]

FloatArray = npt.NDArray[np.float64]

_HistoryLists = tuple[FloatArray, FloatArray, FloatArray, list[float], list[float], list[float]]
"""(q1, q2, p1, q1.tolist(), q2.tolist(), p1.tolist())."""

_STOP_SLACK = 1e-9
# (q1, q2, v1, a1, p1, commanded, accepted by the fused pass): the motion state before an accepted setpoint
_Array = FloatArray | None
_Before = tuple[_Array, _Array, _Array, _Array, _Array, bool, bool]
_MIN_DT = 1e-4
_MAX_DT = 0.1


@dataclass(frozen=True)
class StopBounds:
    """The joint positions a stop must stay within while the supervisor is STOPPING.

    Attributes:
        lower, upper: [rad], shape (n,) each (read-only copies).
    """

    lower: FloatArray
    upper: FloatArray

    def __post_init__(self) -> None:
        for name in ("lower", "upper"):
            a = np.array(getattr(self, name), dtype=np.float64)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if self.lower.shape != self.upper.shape or self.lower.ndim != 1:
            raise SafetyError(f"StopBounds: lower {self.lower.shape} and upper {self.upper.shape} must be (n,) each")


@dataclass(frozen=True)
class Verdict:
    """The supervisor's answer for one setpoint.

    Attributes:
        ok: True when the setpoint may be sent.
        q: the joint setpoint to send [rad], shape (n,) (read-only), or None when not ok. In HOLD it is the
            hold position.
        violations: everything found by this check, blocking or reported (may be non-empty when ok, e.g. a
            workspace report during a stop).
        mode: the supervisor's mode after this check.
    """

    ok: bool
    q: FloatArray | None
    violations: tuple[Violation, ...]
    mode: SupervisorMode

    def __post_init__(self) -> None:
        if self.ok != (self.q is not None):
            raise SafetyError(f"Verdict: ok={self.ok} but q is {'set' if self.q is not None else 'None'}")

    @property
    def cautery_allowed(self) -> bool:
        """True only in RUNNING with the setpoint accepted and nothing reported (input to the interlock)."""
        return self.ok and self.mode is SupervisorMode.RUNNING and not self.violations


class SetpointSupervisor:
    """Checks every joint setpoint; latches STOPPING then HOLD on a violation.

    Args:
        urdf: URDF text of the arm with its tool (the supervisor builds its own Pinocchio model).
        limits: every limit enforced.
        tcp_frame: name of the tool tip frame in the URDF.
        dt: nominal setpoint period [s], in [1e-4, 0.1].
        estop: an e-stop latch to consult on every check (optional).
        on_event: callback receiving each new :class:`SafetyEvent` (cheap, non-blocking; exceptions are
            counted in :attr:`callback_errors` and swallowed).
        max_events: size of the bounded event log (older events are dropped and counted).
        stop_grace: time allowed beyond the planned stop duration before STOPPING gives up [s], > 0 (it gives
            up when the clock AND the number of setpoints checked, one per period, are both past it).
        position_tolerance: tolerance of the stop-envelope and hold-position checks [rad], >= 0
            (absorbs rounding between the planned stop and the closed-form envelope).
        future_tolerance: how far an arm state's receive time may lie after ``now`` [s] (thread race).
        fast_path: try the fused no-violation pass first in RUNNING (same verdicts, see the module
            docstring); False runs the reference checks only (for comparison and tests).

    Thread-safety: :meth:`check` is meant for one control thread; :meth:`trip`, :meth:`enter_hold`,
    :meth:`reset` and the read-only properties may be called from other threads.
    """

    def __init__(
        self,
        urdf: str,
        limits: SafetyLimits,
        tcp_frame: str = "tcp",
        dt: float = 0.005,
        *,
        estop: EStopLatch | None = None,
        on_event: Callable[[SafetyEvent], None] | None = None,
        max_events: int = 1000,
        stop_grace: float = 0.1,
        position_tolerance: float = 1e-7,
        future_tolerance: float = 1e-3,
        fast_path: bool = True,
    ) -> None:
        if not isinstance(limits, SafetyLimits):
            raise SafetyError(f"limits must be a SafetyLimits, got {type(limits).__name__}")
        dt = require_number("dt", dt, "s", low=_MIN_DT, high=_MAX_DT)
        if isinstance(max_events, bool) or not isinstance(max_events, int) or max_events < 1:
            raise SafetyError(f"max_events must be an int >= 1, got {safe_repr(max_events)}")
        stop_grace = require_number("stop_grace", stop_grace, "s", low=0.0, low_open=True)
        position_tolerance = require_number("position_tolerance", position_tolerance, "rad", low=0.0)
        future_tolerance = require_number("future_tolerance", future_tolerance, "s", low=0.0)
        if estop is not None and not isinstance(estop, EStopLatch):
            raise SafetyError(f"estop must be an EStopLatch or None, got {type(estop).__name__}")
        if on_event is not None and not callable(on_event):
            raise SafetyError(f"on_event must be callable or None, got {safe_repr(on_event)}")
        self._kin = ToolKinematics(urdf, tcp_frame)
        n = limits.joints.n
        if self._kin.nq != n:
            raise KinematicsError(f"the URDF has {self._kin.nq} joints but the limits are for {n}")
        self._limits = limits
        self._n = n
        self._dt = float(dt)
        self._estop = estop
        self._on_event = on_event
        self._stop_grace = float(stop_grace)
        self._tol = float(position_tolerance)
        self._future_tol = float(future_tolerance)
        jl = limits.joints
        self._v_limit: FloatArray = np.minimum(jl.v_max, jl.max_step / self._dt)
        self._a_stop: FloatArray = stop_acceleration(jl)
        self._j: FloatArray = jl.j_max
        self._a_stop_list: list[float] = self._a_stop.tolist()
        self._j_list: list[float] = jl.j_max.tolist()
        # Same slack as check_stoppable's default, so the bound never accepts what the exact check refuses.
        self._v_bound: FloatArray = self._v_limit * (1.0 - _STOP_SLACK)
        self._lower_slack: FloatArray = jl.lower + _STOP_SLACK
        self._upper_slack: FloatArray = jl.upper - _STOP_SLACK
        self._fast = bool(fast_path)
        self._fused = FusedRunningCheck(
            limits, self._dt, self._a_stop, self._v_bound, self._lower_slack, self._upper_slack
        )
        native_kin = self._kin.native_kinematics
        # the compiled pass when the kinematics is the kernel's (the same tip / w function as the reference)
        self._native: _check_kernel.FusedCheck | None = None if native_kin is None else self._fused.native(native_kin)
        self._shape = (n,)
        self._state_timeout = float(limits.state_timeout)
        self._states = limits.commandable_states
        self._min_quality = limits.min_connection_quality
        self._fast_accepts = 0
        # (q1, q2, p1, q1.tolist(), q2.tolist(), p1.tolist()): the history as floats for the Python fused pass
        # (no kernel), valid while the arrays are the very objects held in _q1, _q2, _p1 (never modified in place)
        self._lists: _HistoryLists | None = None
        self._lock = threading.Lock()
        self._events: deque[SafetyEvent] = deque(maxlen=max_events)
        self._dropped = 0
        self._callback_errors = 0
        self._phase = ""
        self._mode = SupervisorMode.RUNNING
        self._active: frozenset[ViolationKind] = frozenset()
        self._last_now: float | None = None
        self._accepted = 0
        self._clear_motion()

    # ------------------------------------------------------------------ state
    def _clear_motion(self) -> None:
        self._q1: FloatArray | None = None  # last accepted (or seeded) setpoint
        self._q2: FloatArray | None = None  # the one before
        self._p1: FloatArray | None = None  # tip at _q1 [m]
        self._v1: FloatArray | None = None  # velocity estimate at _q1 [rad/s]
        self._a1: FloatArray | None = None  # acceleration estimate at _q1 [rad/s²]
        self._commanded = False  # an accepted setpoint exists since the last reset
        # the motion state before the last accepted setpoint, for withdraw()
        self._before: _Before | None = None
        self._stop_lo: FloatArray | None = None
        self._stop_hi: FloatArray | None = None
        self._stop_deadline = math.nan
        self._stop_checks = 0  # setpoints checked since STOPPING began
        self._stop_max_checks = 0  # its planned rows plus the grace, in periods
        self._hold: FloatArray | None = None

    @property
    def mode(self) -> SupervisorMode:
        return self._mode

    @property
    def dt(self) -> float:
        """Nominal setpoint period [s]."""
        return self._dt

    @property
    def limits(self) -> SafetyLimits:
        return self._limits

    @property
    def hold_position(self) -> FloatArray | None:
        """The position held in HOLD [rad], shape (n,), or None."""
        with self._lock:
            return None if self._hold is None else self._hold.copy()

    @property
    def last_accepted(self) -> FloatArray | None:
        """The last accepted (or, before any, the seeded measured) setpoint [rad], shape (n,), or None."""
        with self._lock:
            return None if self._q1 is None else self._q1.copy()

    @property
    def stop_envelope(self) -> StopBounds | None:
        """The joint positions [rad] a stop must stay within while STOPPING, or None (not stopping)."""
        with self._lock:
            if self._stop_lo is None or self._stop_hi is None:
                return None
            return StopBounds(self._stop_lo, self._stop_hi)

    @property
    def last_tip(self) -> FloatArray | None:
        """Tool tip [m], shape (3,), base frame, at :attr:`last_accepted` (this supervisor's kinematics), or
        None."""
        with self._lock:
            return None if self._p1 is None else self._p1.copy()

    def tip(self, q: npt.ArrayLike) -> FloatArray:
        """Tool tip [m], shape (3,), base frame, at joints ``q`` [rad], shape (n,), by this supervisor's own
        kinematics (thread-safe: serialised with :meth:`check`)."""
        qa = real_array(q)
        if qa is None:
            raise SafetyError(f"q must be numeric with shape ({self._n},) [rad], got {safe_repr(q)}")
        if qa.shape != self._shape:
            raise SafetyError(f"q must have shape ({self._n},) [rad], got {qa.shape}")
        with self._lock:
            return self._kin.tip(qa)

    @property
    def accepted_count(self) -> int:
        """Setpoints accepted since construction."""
        return self._accepted

    @property
    def native(self) -> bool:
        """True when the fused pass runs compiled (``safety._check_kernel``), sharing the reference path's
        kinematics; False when it runs in Python (the kernel absent, or refused by :class:`ToolKinematics`)."""
        return self._native is not None

    @property
    def fast_accepts(self) -> int:
        """Setpoints accepted by the fused pass (the rest of :attr:`accepted_count` by the reference)."""
        return self._fast_accepts

    @property
    def dropped_events(self) -> int:
        """Events pushed out of the bounded log."""
        return self._dropped

    @property
    def callback_errors(self) -> int:
        """Calls of ``on_event`` that raised."""
        return self._callback_errors

    def events(self) -> tuple[SafetyEvent, ...]:
        """The event log, oldest first (bounded)."""
        with self._lock:
            return tuple(self._events)

    def set_phase(self, phase: str) -> None:
        """Label stamped on later events (the trial phase, e.g. ``"approach"``, ``"cut"``)."""
        self._phase = str(phase)

    def stop_start(self) -> MotionState | None:
        """The state the stop starts from: the last accepted setpoint with its velocity and acceleration.

        The velocity is the finite difference of the last two accepted setpoints advanced by half a period
        (``(q1 − q2)/dt + a·dt/2``), the acceleration the second difference: with these, the sampled stop of
        :func:`~safety.stop.plan_joint_stop` continues the accepted sequence within the limits. None when no
        state is known (no valid arm state was ever seen).
        """
        with self._lock:
            if self._q1 is None or self._v1 is None or self._a1 is None:
                return None
            return MotionState(self._q1.copy(), self._v1.copy(), self._a1.copy())

    # --------------------------------------------------------------- control
    def check(self, q_cmd: npt.ArrayLike, now: float, arm: ArmSnapshot) -> Verdict:
        """Check one setpoint.

        Args:
            q_cmd: joint position setpoint [rad], shape (n,).
            now: the caller's monotonic time [s] (same clock as ``arm.received``).
            arm: the newest arm state.

        Returns:
            The verdict; never raises for bad values (they are violations).
        """
        with self._lock:
            if self._fast and self._mode is SupervisorMode.RUNNING:
                fast = self._check_fast(q_cmd, now, arm)
                if fast is not None:
                    return fast  # accepted with nothing to report: no event
            verdict, events = self._check_locked(q_cmd, now, arm)
        self._dispatch(events)
        return verdict

    def trip(self, violation: Violation, now: float) -> None:
        """Latch a fault found outside the supervisor (e-stop, deadline misses, interlock): RUNNING →
        STOPPING; in STOPPING or HOLD it is only logged. Never raises: a bad ``violation`` or ``now`` [s]
        still latches (the time of the last check is used for a ``now`` that is not a finite number)."""
        if not isinstance(violation, Violation):
            violation = Violation(
                ViolationKind.INVALID_INPUT, math.nan, math.nan, None, f"trip({safe_repr(violation)})"
            )
        t_now = as_float(now)
        with self._lock:
            t = t_now if math.isfinite(t_now) else (self._last_now if self._last_now is not None else math.nan)
            mode = self._mode
            if mode is SupervisorMode.RUNNING:
                action = self._enter_stopping(t)
            else:
                action = SafetyAction.REPORT
            events = self._record([(violation, action)], mode, t, always=True)
        self._dispatch(events)

    def withdraw(self, q_accepted: FloatArray) -> bool:
        """The setpoint just accepted in RUNNING was never sent (the arm link raised): forget it, so that the
        stop that follows continues from what the arm was last sent — not from a setpoint it never got, which
        would put two steps between its last command and the stop's first row.

        Args:
            q_accepted: the ``Verdict.q`` of the last accepted check (the very array, not a copy).
        Returns:
            True when it was the last accepted setpoint in RUNNING and the state before it is restored; else
            False, nothing changed (another setpoint was accepted since, or the mode is not RUNNING).
        """
        with self._lock:
            before = self._before
            if self._mode is not SupervisorMode.RUNNING or before is None or self._q1 is not q_accepted:
                return False
            self._q1, self._q2, self._v1, self._a1, self._p1, self._commanded, fast = before
            self._before = None
            self._accepted -= 1
            self._fast_accepts -= int(fast)
            return True

    def enter_hold(self) -> None:
        """Go to HOLD at the last accepted setpoint (e.g. the executor's stop is complete)."""
        with self._lock:
            self._enter_hold()

    def reset(self, operator_ack: str) -> None:
        """Back to RUNNING from HOLD (operator action). From a known hold position the history restarts there,
        at rest: the arm holds its last command, so the next setpoint is judged against it (step, velocity,
        acceleration, and the measured joints' tracking error from it) — seeded from the measured joints, the
        first setpoint after a reset could jump by the tracking gap in one period. With nothing ever accepted
        the next setpoint is measured against the measured joints. In RUNNING nothing is latched: the history
        stays (clearing it would let the next setpoint jump).

        Raises:
            SafetyError: no acknowledgement text, the e-stop latch is still triggered, or the supervisor is
                STOPPING (the stop still runs: a reset would judge its next row as if the arm were at rest).
        """
        if not isinstance(operator_ack, str) or not operator_ack.strip():
            raise SafetyError(
                f"a supervisor reset needs a non-empty operator acknowledgement, got {safe_repr(operator_ack)}"
            )
        if self._estop is not None and self._estop.is_triggered:
            raise SafetyError(f"cannot reset the supervisor while the e-stop is triggered ({self._estop.reason})")
        with self._lock:
            mode = self._mode
            if mode is SupervisorMode.STOPPING:
                raise SafetyError(
                    "cannot reset the supervisor while it is STOPPING: the stop still runs; reset once it holds "
                    "(modes: running, stopping, hold)"
                )
            if mode is SupervisorMode.RUNNING:
                self._active = frozenset()
                return
            hold = self._hold
            self._mode = SupervisorMode.RUNNING
            self._active = frozenset()
            self._clear_motion()
            if hold is not None:
                self._seed(hold)
                self._commanded = True  # the hold was sent: the tracking check applies from the first setpoint

    # -------------------------------------------------------------- internals
    def _enter_stopping(self, now: float) -> SafetyAction:
        if self._q1 is None or self._v1 is None or self._a1 is None:
            self._enter_hold()
            return SafetyAction.HOLD
        env = self._envelope(self._v1, self._a1)
        self._mode = SupervisorMode.STOPPING
        self._stop_lo = self._q1 + env.lo
        self._stop_hi = self._q1 + env.hi
        self._stop_deadline = now + env.duration + self._stop_grace + self._dt
        # A stop is one setpoint per check: a loop that runs late (skipped deadlines) sends its rows late, the
        # arm follows them more slowly, and the stop is still jerk-limited. It times out only when it is late
        # by the clock AND has had more checks than its rows plus the grace: freezing a stop that is still
        # moving would be a velocity step.
        self._stop_checks = 0
        self._stop_max_checks = math.ceil((env.duration + self._stop_grace) / self._dt) + 1
        return SafetyAction.STOP

    def _enter_hold(self) -> None:
        self._mode = SupervisorMode.HOLD
        self._hold = None if self._q1 is None else self._q1.copy()
        if self._hold is not None:
            self._hold.setflags(write=False)

    def _envelope(self, v: FloatArray, a: FloatArray) -> BrakeEnvelope:
        return brake_envelope_unchecked(v.tolist(), a.tolist(), self._a_stop_list, self._j_list)

    def _stoppable_by_bound(self, q: FloatArray, v: FloatArray, a: FloatArray) -> bool:
        """True when the cheap conservative bound already proves the stop from (q, v, a) stays inside the
        position limits and below the velocity limit (the exact envelope is then not needed)."""
        if not (np.abs(a) <= self._a_stop).all():
            return False
        peak, excursion = brake_bound(v, a, self._a_stop, self._j)
        return bool(
            (peak <= self._v_bound).all()
            & ((q - excursion) >= self._lower_slack).all()
            & ((q + excursion) <= self._upper_slack).all()
        )

    def _seed(self, q_meas: FloatArray) -> None:
        q = q_meas.copy()
        q.setflags(write=False)
        zero = np.zeros(self._n)
        self._q1 = q
        self._q2 = q
        self._v1 = zero
        self._a1 = zero
        self._p1 = self._kin.tip(q)

    def _check_fast(self, q_cmd: npt.ArrayLike, now: float, arm: ArmSnapshot) -> Verdict | None:
        """RUNNING only: the verdict when the fused pass proves the setpoint passes every check with nothing
        to report (state updated exactly as :meth:`_check_locked` would), else None with NOTHING changed."""
        q1, q2, p1 = self._q1, self._q2, self._p1
        if q1 is None or q2 is None or p1 is None or type(arm) is not ArmSnapshot:
            return None
        q = real_array(q_cmd)
        t = as_float(now)  # text, a bool: NaN, refused below (the reference path reports it)
        if q is None:  # anything that is not numbers: the reference path reports it
            return None
        shape = self._shape
        if q.shape != shape:
            return None
        # check_clock, check_staleness, check_session, check_connection, the e-stop latch
        last = self._last_now
        if not (math.isfinite(t) and (last is None or t >= last)):
            return None
        if not (-self._future_tol <= t - arm.received <= self._state_timeout):
            return None
        if arm.session_state not in self._states or not (
            self._min_quality <= arm.connection_quality <= CONNECTION_EXCELLENT
        ):
            return None
        estop = self._estop
        if estop is not None and estop.is_triggered:
            return None
        qm = arm.q_measured
        if qm.shape != shape:
            return None
        native = self._native
        if native is None:
            return self._check_fast_python(q, t, qm, q1, q2, p1)
        commanded = self._commanded
        # finiteness of the measured joints: with the tracking check the kernel refuses a NaN / inf itself
        if not commanded and not np.isfinite(qm).all():
            return None
        n = self._n
        v_est = np.empty(n)
        a_fd = np.empty(n)
        p = np.empty(3)
        try:
            w = native.running(q, q1, q2, qm if commanded else None, p1, v_est, a_fd, p)
        except (TypeError, ValueError):  # an array the kernel does not take (not ours): the reference decides
            return None
        if w is None:
            return None
        return self._accept_fast(t, q, q1, v_est, a_fd, p)

    def _check_fast_python(
        self, q: FloatArray, t: float, qm: FloatArray, q1: FloatArray, q2: FloatArray, p1: FloatArray
    ) -> Verdict | None:
        """The fused pass in Python (:class:`FusedRunningCheck`, no kernel): the rest of :meth:`_check_fast`."""
        qm_list: list[float] = qm.tolist()
        if not math.isfinite(sum(qm_list)):  # NaN / inf (or an overflowing sum: the reference decides)
            return None
        lists = self._lists
        if lists is None or lists[0] is not q1 or lists[1] is not q2 or lists[2] is not p1:
            lists = (q1, q2, p1, q1.tolist(), q2.tolist(), p1.tolist())
        q_list: list[float] = q.tolist()
        fused = self._fused
        motion = fused.joints(q_list, lists[3], lists[4], qm_list if self._commanded else None)
        if motion is None:
            return None
        p, w = self._kin.tip_and_manipulability(q)
        p_list: list[float] = p.tolist()
        if not fused.cartesian(p_list, lists[5], w):
            return None
        verdict = self._accept_fast(t, q, q1, np.array(motion[0]), np.array(motion[1]), p)
        self._lists = (q, q1, p, q_list, lists[3], p_list)
        return verdict

    def _accept_fast(
        self, t: float, q: FloatArray, q1: FloatArray, v_est: FloatArray, a_fd: FloatArray, p: FloatArray
    ) -> Verdict:
        """Accepted by the fused pass: exactly the reference's "ok in RUNNING" state update."""
        self._last_now = t
        q.setflags(write=False)
        self._before = (self._q1, self._q2, self._v1, self._a1, self._p1, self._commanded, True)
        self._q2 = q1
        self._q1 = q
        self._v1 = v_est
        self._a1 = a_fd
        self._p1 = p
        self._commanded = True
        self._accepted += 1
        self._fast_accepts += 1
        self._active = frozenset()
        return Verdict(True, q, (), SupervisorMode.RUNNING)

    def _check_locked(self, q_cmd: npt.ArrayLike, now: float, arm: ArmSnapshot) -> tuple[Verdict, list[SafetyEvent]]:
        mode = self._mode
        running = mode is SupervisorMode.RUNNING
        lim = self._limits
        jl = lim.joints
        n = self._n
        dt = self._dt
        blocking: list[Violation] = []
        reported: list[Violation] = []
        # the clock, the arm state and the e-stop: blocking while RUNNING; while STOPPING only reported (the
        # jerk-limited stop must go on whatever the arm reports); in HOLD see below
        arm_side: list[Violation] = []

        # --- the setpoint itself
        q: FloatArray | None = real_array(q_cmd)  # text and bools are not numbers (numpy would parse "0.5")
        if q is None:
            blocking.append(
                Violation(
                    ViolationKind.INVALID_INPUT,
                    math.nan,
                    math.nan,
                    None,
                    f"setpoint is not numeric: {safe_repr(q_cmd)}",
                )
            )
        if q is not None and q.shape != (n,):
            blocking.append(
                Violation(
                    ViolationKind.INVALID_INPUT,
                    float(q.size),
                    float(n),
                    None,
                    f"setpoint must have shape ({n},), got {q.shape}",
                )
            )
            q = None
        if q is not None and not np.all(np.isfinite(q)):
            i = int(np.flatnonzero(~np.isfinite(q))[0])
            blocking.append(Violation(ViolationKind.NON_FINITE, float(q[i]), math.nan, i, f"setpoint[{i}] is {q[i]}"))
            q = None

        # --- time
        t = as_float(now)  # not a number → NaN → a NON_FINITE clock violation
        v = check_clock(t, self._last_now)
        if v is not None:
            arm_side.append(v)
        elif math.isfinite(t):
            self._last_now = t

        # --- the arm state
        q_meas: FloatArray | None = None
        if not isinstance(arm, ArmSnapshot):
            arm_side.append(
                Violation(
                    ViolationKind.INVALID_INPUT,
                    math.nan,
                    math.nan,
                    None,
                    f"arm must be an ArmSnapshot, got {type(arm).__name__}",
                )
            )
        else:
            qm = arm.q_measured
            if qm.shape != (n,):
                arm_side.append(
                    Violation(
                        ViolationKind.INVALID_INPUT,
                        float(qm.size),
                        float(n),
                        None,
                        f"measured q must have shape ({n},), got {qm.shape}",
                    )
                )
            elif not np.all(np.isfinite(qm)):
                i = int(np.flatnonzero(~np.isfinite(qm))[0])
                arm_side.append(
                    Violation(ViolationKind.NON_FINITE, float(qm[i]), math.nan, i, f"measured q[{i}] is {qm[i]}")
                )
            else:
                q_meas = qm
            v = check_staleness(t, arm.received, lim.state_timeout, self._future_tol)
            if v is not None:
                arm_side.append(v)
            v = check_session(arm.session_state, lim.commandable_states)
            if v is not None:
                arm_side.append(v)
            v = check_connection(arm.connection_quality, lim.min_connection_quality)
            if v is not None:
                arm_side.append(v)
        arm_doubt = bool(arm_side)  # the clock or the arm state itself is in doubt (e-stop aside)
        if self._estop is not None:
            v = self._estop.violation()
            if v is not None:
                arm_side.append(v)
        if running:
            blocking.extend(arm_side)
        elif mode is SupervisorMode.HOLD:
            # HOLD streams a position the arm is only known to be at while its state is fresh, commandable and
            # tracking it: a stale state, a session that stopped commanding (the arm's own stop may have left it
            # elsewhere), a connection below the commanding quality or a measured position away from the hold
            # position refuses the hold setpoint — nothing is sent (the arm's side then holds on its command
            # timeout), rather than a position it may be driven to when commanding resumes. The e-stop is
            # reported only (the hold is its stop).
            for v in arm_side:
                (reported if v.kind is ViolationKind.ESTOP else blocking).append(v)
            if q_meas is not None and self._hold is not None:
                v = check_tracking(self._hold, q_meas, lim.max_tracking_error)
                if v is not None:
                    blocking.append(v)
        else:
            reported.extend(arm_side)

        if running and self._q1 is None and q_meas is not None and not arm_doubt:
            self._seed(q_meas)  # only from a state that passed every arm check: never from a stale one

        # --- motion checks
        p: FloatArray | None = None
        v_est: FloatArray | None = None
        a_fd: FloatArray | None = None
        if mode is SupervisorMode.HOLD:
            if q is not None:
                if self._hold is None:
                    blocking.append(
                        Violation(
                            ViolationKind.HOLD_MOTION,
                            math.nan,
                            0.0,
                            None,
                            "holding without a known hold position: no setpoint can be accepted",
                        )
                    )
                else:
                    v = check_hold(q, self._hold, self._tol)
                    if v is not None:
                        blocking.append(v)
        elif q is not None and self._q1 is not None and self._q2 is not None and self._p1 is not None:
            q1, q2 = self._q1, self._q2
            for v in (
                check_joint_positions(q, jl),
                check_joint_velocity(q, q1, dt, jl),
                check_joint_acceleration(q, q1, q2, dt, jl),
                check_step(q, q1, jl),
            ):
                if v is not None:
                    blocking.append(v)
            v_fd = (q - q1) / dt
            a_fd = (q - 2.0 * q1 + q2) / (dt * dt)
            v_est = v_fd + (0.5 * dt) * a_fd
            if running:
                if self._commanded and q_meas is not None:
                    v = check_tracking(q1, q_meas, lim.max_tracking_error)
                    if v is not None:
                        blocking.append(v)
                if not self._stoppable_by_bound(q, v_est, a_fd):
                    blocking.extend(check_stoppable(q, self._envelope(v_est, a_fd), jl, self._v_limit, _STOP_SLACK))
            else:
                if self._stop_lo is not None and self._stop_hi is not None:
                    v = check_stop_envelope(q, self._stop_lo, self._stop_hi, self._tol)
                    if v is not None:
                        blocking.append(v)
                self._stop_checks += 1
                if not t <= self._stop_deadline and self._stop_checks > self._stop_max_checks:
                    blocking.append(
                        Violation(
                            ViolationKind.STOP_TIMEOUT,
                            t,
                            self._stop_deadline,
                            None,
                            f"stop still running at {t:.6g} s, deadline {self._stop_deadline:.6g} s, "
                            f"after {self._stop_checks} setpoints (its rows and the grace: "
                            f"{self._stop_max_checks})",
                        )
                    )
                if q_meas is not None:
                    v = check_tracking(q1, q_meas, lim.max_tracking_error)
                    if v is not None:
                        reported.append(v)
            p, w = self._kin.tip_and_manipulability(q)
            cart_side = blocking if running else reported
            for v in (
                check_workspace(p, lim.workspace),
                check_tool_speed(p, self._p1, dt, lim.max_tool_speed),
                check_manipulability(w, lim.min_manipulability),
            ):
                if v is not None:
                    cart_side.append(v)
        elif q is not None and not blocking:
            # No motion history (no valid arm state ever seen): nothing to measure the setpoint against.
            blocking.append(
                Violation(
                    ViolationKind.INVALID_INPUT,
                    math.nan,
                    math.nan,
                    None,
                    "no valid arm state known yet: cannot check the setpoint",
                )
            )

        # --- decide
        ok = not blocking
        pairs: list[tuple[Violation, SafetyAction]]
        if ok:
            assert q is not None
            q.setflags(write=False)
            if mode is SupervisorMode.HOLD:
                out_q = self._hold
            else:
                at_rest = self._q1 is not None and bool(np.array_equal(q, self._q1))
                self._before = (self._q1, self._q2, self._v1, self._a1, self._p1, self._commanded, False)
                self._q2 = self._q1
                self._q1 = q
                self._v1 = v_est
                self._a1 = a_fd
                self._p1 = p
                self._commanded = True
                self._accepted += 1
                out_q = q
                if mode is SupervisorMode.STOPPING and at_rest:
                    self._enter_hold()
            pairs = [(r, SafetyAction.REPORT) for r in reported]
        else:
            out_q = None
            if mode is SupervisorMode.RUNNING:
                action = self._enter_stopping(t if math.isfinite(t) else math.nan)
            elif mode is SupervisorMode.STOPPING:
                self._enter_hold()
                action = SafetyAction.HOLD
            else:
                action = SafetyAction.REJECT
            pairs = [(b, action) for b in blocking] + [(r, SafetyAction.REPORT) for r in reported]
        events = self._record(pairs, mode, t, always=False)
        verdict = Verdict(ok, out_q, tuple(blocking) + tuple(reported), self._mode)
        return verdict, events

    def _record(
        self, pairs: list[tuple[Violation, SafetyAction]], mode: SupervisorMode, t: float, *, always: bool
    ) -> list[SafetyEvent]:
        """Log new violations; returns the events to dispatch. Kinds already active in the previous check
        are logged again only when the action changes the mode (STOP, HOLD) or ``always``."""
        events: list[SafetyEvent] = []
        previous = self._active
        kinds: set[ViolationKind] = set()
        for violation, action in pairs:
            kinds.add(violation.kind)
            if always or action in (SafetyAction.STOP, SafetyAction.HOLD) or violation.kind not in previous:
                ev = SafetyEvent(t, violation, mode, action, self._phase)
                if len(self._events) == self._events.maxlen:
                    self._dropped += 1
                self._events.append(ev)
                events.append(ev)
        if not always:
            self._active = frozenset(kinds)
        return events

    def _dispatch(self, events: list[SafetyEvent]) -> None:
        cb = self._on_event
        if cb is None:
            return
        for ev in events:
            try:
                cb(ev)
            except Exception:
                self._callback_errors += 1
