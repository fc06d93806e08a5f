"""The executor: a trial's motion — APPROACH through the planned waypoints, CUT about the last one with the
cautery under its interlock, RETRACT straight up — and ``move_to`` for bring-up, all streamed by the one
:class:`~runtime.executor.streaming_loop.StreamingLoop` under the setpoint supervisor.

Phases (each a motion source run by the loop; consecutive ones join without a gap):

APPROACH
    :class:`CartesianReference` from the tip's current position through the waypoints (task frame, mapped to
    base by ``T_base_task``; slower inside ``near_tissue_radius`` of the last one), resolved-rate control with
    the tool orientation held at the orientation the trial started with. It ends when the reference is at
    rest on the last waypoint, the commanded tip has converged and the MEASURED tip is within
    ``settle_tolerance`` of it (or ``settle_timeout`` passed: the error is reported).
CUT
    :class:`CutMotion` about the last waypoint (lowered by ``cut.depth``; a slow lead-in reaches the lowered
    centre first). Only this source may ask for energy, and the loop grants it only when
    :func:`safety.cautery_allowed` (through :class:`safety.CauteryInterlock`) holds: phase CUT, tip within
    ``safety.cautery_max_distance`` of the cut centre, operator enable held, no e-stop, supervisor ok. The
    lease is renewed every cycle; energy goes off the cycle the cut ends or anything fails.
RETRACT
    Straight up (task +z) by ``control.retract_height``: first at the near-tissue speed for the
    ``near_tissue_radius`` nearest the tissue, then at the tool speed.
DONE
    The loop holds the final position (and keeps sending it) until the executor is closed.

Before anything is sent, every motion is checked: the arm must be commandable with a fresh state, the
e-stop clear, the supervisor RUNNING; every waypoint, the cut's stroke and the retract point must lie in the
workspace box; and (``preflight=True``) the whole chain is run once in a kinematic dry run — the same sources,
the same controller law, an arm that tracks perfectly — through a second supervisor with the same limits. A
joint-limit, workspace, speed, acceleration or singularity violation found there refuses the motion with
status REFUSED: not one setpoint has been sent. The live supervisor still checks every real setpoint.

Any fault while moving (supervisor, e-stop, abort/Ctrl-C, deadline misses, stale state, exception): the
loop's fault path — cautery off first, jerk-limited stop, hold. Recovery only through :meth:`Executor.reset`
with an operator acknowledgement.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import Enum
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from hardware.arm import Arm
from hardware.cautery import CauteryUnit
from hardware.errors import HardwareError
from hardware.kinematics import RobotKinematics
from runtime.cell_config import CellConfig, SafetyLimitsConfig
from runtime.executor.acceleration_governor import JointAccelerationGovernor
from runtime.executor.cartesian_reference import CartesianReference, ReferenceLimits
from runtime.executor.collector_pause import collector_paused, release_frozen
from runtime.executor.cut_motion import CutMotion, retract_waypoint
from runtime.executor.errors import ExecutorError
from runtime.executor.frames import check_transform, transform_points
from runtime.executor.rate_kernel import NativeRateStep, native_rate_step
from runtime.executor.resolved_rate import RateGains, ResolvedRateController, joint_speed_bound
from runtime.executor.safety_limits import safety_limits_from_config
from runtime.executor.streaming_loop import (
    CycleRecord,
    FaultKind,
    LoopFault,
    LoopSettings,
    LoopTiming,
    MotionFactory,
    MotionSource,
    MotionStep,
    StopRecord,
    StreamingLoop,
)
from safety import (
    COMMANDING_ACTIVE,
    CONNECTION_GOOD,
    ArmSnapshot,
    CauteryInterlock,
    EStopLatch,
    SafetyAction,
    SafetyEvent,
    SafetyLimits,
    SetpointSupervisor,
    SupervisorMode,
    Violation,
    ViolationKind,
)

__all__ = [
    "Phase",
    "Frame",
    "ExecutionStatus",
    "MotionReport",
    "PreflightReport",
    "ExecutionResult",
    "JointAccelerationGovernor",
    "TipKinematics",
    "Drive",
    "MotionOutcome",
    "CartesianSource",
    "CutSource",
    "Executor",
    "workspace_violations",
    "trial_workspace_violations",
    "target_workspace_violations",
]

FloatArray = npt.NDArray[np.float64]
_log = logging.getLogger(__name__)

_CMD_CONVERGED = 1e-5  # [m] commanded tip within this of the final point: the controller has converged


class Phase(str, Enum):
    """Phase of the executor's motion (the label stamped on safety events)."""

    IDLE = "idle"
    MOVE = "move"
    APPROACH = "approach"
    CUT = "cut"
    RETRACT = "retract"
    DONE = "done"


class Frame(str, Enum):
    """Frame of a ``move_to`` target."""

    TASK = "task"
    BASE = "base"


class ExecutionStatus(str, Enum):
    """How a motion ended."""

    DONE = "done"
    """Every phase completed."""
    REFUSED = "refused"
    """Refused before anything was sent (pre-checks or the dry run found a violation)."""
    STOPPED_SAFETY = "stopped_safety"
    """The supervisor (or the deadline counter / state watchdog) stopped the arm."""
    ESTOP = "estop"
    """The e-stop stopped the arm (or was already triggered)."""
    ABORTED = "aborted"
    """:meth:`Executor.abort` or Ctrl-C stopped the arm."""
    FAULT = "fault"
    """An exception in the control cycle, a motion that did not complete in time, or a broken link."""


@dataclass(frozen=True)
class MotionReport:
    """One motion source as it ended.

    Attributes:
        phase: the phase it belonged to.
        target_base: its final target in the base frame [m], shape (3,).
        final_tip_error: measured tip to target distance when it ended [m] (NaN if never measured).
        reached: ``final_tip_error`` within the executor's ``reach_tolerance``.
        cycles: control cycles it ran.
    """

    phase: Phase
    target_base: FloatArray
    final_tip_error: float
    reached: bool
    cycles: int


@dataclass(frozen=True)
class PreflightReport:
    """The dry run of a chain before anything is sent.

    Attributes:
        ok: no violation found.
        cycles: simulated cycles.
        duration: simulated motion time [s].
        violations: what the dry run's supervisor refused (value and bound each).
        phase: the phase where it was found (or the last phase run).
        cost: wall time of the dry run [s].
    """

    ok: bool
    cycles: int
    duration: float
    violations: tuple[Violation, ...]
    phase: Phase
    cost: float


@dataclass(frozen=True)
class ExecutionResult:
    """The outcome of :meth:`Executor.execute` or :meth:`Executor.move_to`.

    Attributes:
        status: how it ended.
        phase_reached: the last phase that started (IDLE when nothing started, DONE when all completed).
        final_tip_error: measured tip to the target of the phase reached, after the arm came to rest [m]
            (NaN when unknown).
        events: every safety event of this run (value and bound each), oldest first.
        timing: the loop's timing statistics (whole loop life).
        cautery_on_time: energy requested during this run [s].
        motions: one report per completed motion.
        fault: the loop's fault, or None.
        stop: the jerk-limited stop executed, or None.
        preflight: the dry run, or None.
        setpoints_sent: setpoints sent during this run.
        message: one line for humans.
    """

    status: ExecutionStatus
    phase_reached: Phase
    final_tip_error: float
    events: tuple[SafetyEvent, ...]
    timing: LoopTiming
    cautery_on_time: float
    motions: tuple[MotionReport, ...] = ()
    fault: LoopFault | None = None
    stop: StopRecord | None = None
    preflight: PreflightReport | None = None
    setpoints_sent: int = 0
    message: str = ""

    @property
    def ok(self) -> bool:
        """DONE and every motion reached its target."""
        return self.status is ExecutionStatus.DONE and all(m.reached for m in self.motions)


# --------------------------------------------------------------------------------------------- sources
class TipKinematics:
    """Tip position from a private Pinocchio ``Data`` (one per thread: the loop, a dry run, the caller).

    Args:
        kinematics: the arm with its tool (its model and tip frame id are used).
    """

    def __init__(self, kinematics: RobotKinematics) -> None:
        self._model = kinematics.model
        self._data = self._model.createData()
        self._tcp = kinematics.tcp_id

    def __call__(self, q: FloatArray) -> FloatArray:
        """Tip in the base frame [m], shape (3,), at joints ``q`` [rad], shape (7,)."""
        pin.framesForwardKinematics(self._model, self._data, q)
        return np.array(self._data.oMf[self._tcp].translation)

    def pose(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(tip [m] shape (3,), rotation shape (3, 3)) in the base frame at ``q`` [rad]."""
        pin.framesForwardKinematics(self._model, self._data, q)
        M = self._data.oMf[self._tcp]
        return np.array(M.translation), np.array(M.rotation)


class Drive:
    """Controller + acceleration governor + tip kinematics, used from one thread at a time (the loop, a dry run,
    or the caller building a chain's first source while the loop runs none).

    Args:
        controller: the resolved-rate controller.
        governor: the joint acceleration governor.
        tip: tip kinematics (a private Pinocchio ``Data``).
        native: step through the compiled kernel (:mod:`runtime.executor.rate_kernel`) when it is built and
            reproduces ``controller`` + ``governor``; False keeps the Python path. When the kernel is asked for
            but not usable, the Python path is kept and :attr:`native_refused` says why (logged once).
    """

    def __init__(
        self,
        controller: ResolvedRateController,
        governor: JointAccelerationGovernor,
        tip: TipKinematics,
        native: bool = True,
    ) -> None:
        self.controller = controller
        self.governor = governor
        self.tip = tip
        self.dt = controller.dt
        self._native: NativeRateStep | None = None
        self.native_refused = "not asked for"
        if native:
            self._native, self.native_refused = native_rate_step(controller, governor)
            if self._native is None:
                _warn_once(f"the executor steps in Python: {self.native_refused}")

    @property
    def native(self) -> bool:
        """True when the steps run in the compiled kernel."""
        return self._native is not None

    def step(
        self, q_cmd: FloatArray, p_ref: FloatArray, v_ref: FloatArray, R_ref: FloatArray
    ) -> tuple[FloatArray, float]:
        """(governed setpoint [rad] shape (7,), position error [m]) for the reference ``p_ref`` [m],
        ``v_ref`` [m/s] (each float64 shape (3,)) and orientation ``R_ref`` (C-contiguous float64 (3, 3))."""
        native = self._native
        if native is not None:
            return native.step(q_cmd, p_ref, v_ref, R_ref)
        cmd = self.controller.step(q_cmd, p_ref, v_ref, R_ref)
        return self.governor(q_cmd, cmd.q_next), cmd.position_error


_warned: set[str] = set()


def _warn_once(message: str) -> None:
    if message not in _warned:
        _warned.add(message)
        _log.warning(message)


@dataclass
class MotionOutcome:
    """Filled in by a source as it runs (read by the executor after the chain; mutable on purpose).

    Attributes:
        phase: the source's phase.
        target_base: its final target, base frame [m], shape (3,).
        final_tip_error: measured tip to target when it ended [m] (NaN until measured).
        cycles: cycles stepped.
        finished: set by the source when it has finished.
    """

    phase: Phase
    target_base: FloatArray
    final_tip_error: float = math.nan
    cycles: int = 0
    finished: bool = False

    @property
    def started(self) -> bool:
        """The loop has run the source: it steps a source in the cycle it takes it, so this is cycles > 0
        (a source built but never run — ahead of submit, or by a chain that ended first — has not started)."""
        return self.cycles > 0


class CartesianSource:
    """A Cartesian reference through waypoints, followed by resolved-rate control (a :class:`MotionSource`).

    Args:
        phase: phase label.
        drive: controller, governor and tip kinematics (used only from the thread that steps this source).
        q_start: commanded joints at the start [rad], shape (7,) (the reference starts at their tip).
        waypoints: [m], shape (N, 3), in the frame ``T_base_frame`` maps to base.
        T_base_frame: shape (4, 4) (``T_base_task``, or the identity for base-frame waypoints).
        limits: speed, acceleration, jerk, slow group.
        R_ref: tool orientation to hold, base frame, shape (3, 3).
        settle_tolerance: the measured tip must come within this of the last waypoint [m].
        settle_cycles: the most cycles spent settling after the reference has finished.
        outcome: filled in as the source runs.
    """

    cut_phase = False

    def __init__(
        self,
        phase: Phase,
        drive: Drive,
        q_start: FloatArray,
        waypoints: FloatArray,
        T_base_frame: FloatArray,
        limits: ReferenceLimits,
        R_ref: FloatArray,
        settle_tolerance: float,
        settle_cycles: int,
        outcome: MotionOutcome,
    ) -> None:
        self.label = phase.value
        self.phase = phase
        self._drive = drive
        self._tip = drive.tip
        self._R = np.ascontiguousarray(R_ref, dtype=np.float64)  # the kernel reads it row-major
        self.reference = CartesianReference(drive.tip(q_start), waypoints, T_base_frame, limits, drive.dt)
        self._final = self.reference.final_position
        self._zero = np.zeros(3)
        self._settle_tol = settle_tolerance
        self._settle_max = settle_cycles
        self._settling = 0
        self.outcome = outcome

    def step(self, q_cmd: FloatArray, q_measured: FloatArray | None) -> MotionStep:
        """One period: the reference's next tip position [m] and velocity [m/s], shape (3,) each, through the
        resolved-rate drive from the last commanded joints ``q_cmd`` [rad], shape (7,), to the next setpoint
        [rad], shape (7,). Once the reference has ended it holds the final point until the measured tip
        (``q_measured`` [rad], shape (7,), None when unknown) is within ``settle_tolerance`` [m] and the
        command has converged, or ``settle_cycles`` have passed."""
        ref = self.reference
        out = self.outcome
        out.cycles += 1
        if not ref.finished:
            p, v = ref.advance()  # arrays the reference reuses: the drive reads them at once, keeps none
            q_next, _ = self._drive.step(q_cmd, p, v, self._R)
            return MotionStep(q_next)
        q_next, e_cmd = self._drive.step(q_cmd, self._final, self._zero, self._R)
        self._settling += 1
        if q_measured is None:
            return MotionStep(q_next, finished=self._settling >= self._settle_max)
        err = float(np.linalg.norm(self._tip(q_measured) - self._final))
        out.final_tip_error = err
        done = (e_cmd < _CMD_CONVERGED and err < self._settle_tol) or self._settling >= self._settle_max
        if done:
            out.finished = True
        return MotionStep(q_next, finished=done)


class CutSource:
    """The cut (a :class:`MotionSource` with ``cut_phase = True``): an optional slow lead-in to the lowered
    centre, then the left/right oscillation of :class:`CutMotion`; energy requested during both.

    Args:
        drive, R_ref: as for :class:`CartesianSource`.
        q_start: commanded joints at the start [rad], shape (7,).
        cut: the cut motion (its path is in the base frame).
        lead_in_limits: limits of the lead-in reference (used only when the tip is not at the centre).
        tail: time after the oscillation ends (at rest on the centre, energy off) before the source ends [s].
        outcome: filled in as the source runs.
    """

    cut_phase = True

    def __init__(
        self,
        drive: Drive,
        q_start: FloatArray,
        cut: CutMotion,
        R_ref: FloatArray,
        lead_in_limits: ReferenceLimits,
        tail: float,
        outcome: MotionOutcome,
    ) -> None:
        self.label = Phase.CUT.value
        self.phase = Phase.CUT
        self._drive = drive
        self._tip = drive.tip
        self._R = np.ascontiguousarray(R_ref, dtype=np.float64)  # the kernel reads it row-major
        self.cut = cut
        self.center = cut.center_base
        p0 = drive.tip(q_start)
        self._lead_in: CartesianReference | None = None
        if float(np.linalg.norm(self.center - p0)) > _CMD_CONVERGED:
            self._lead_in = CartesianReference(p0, self.center, np.eye(4), lead_in_limits, drive.dt)
        self._dt = drive.dt
        self._k = 0
        self._end = cut.duration + tail
        self.outcome = outcome

    def step(self, q_cmd: FloatArray, q_measured: FloatArray | None) -> MotionStep:
        """One period: the lead-in's, then the oscillation's tip position [m] and velocity [m/s], shape (3,)
        each, at ``k · dt`` [s] into the cut, through the drive from ``q_cmd`` [rad], shape (7,), to the next
        setpoint [rad], shape (7,); energy is requested during the lead-in and the oscillation (not in the
        tail), with the cut's centre [m], shape (3,), as the interlock's target; finished ``tail`` [s] after
        the oscillation (the measured tip's distance from the centre [m] recorded from ``q_measured`` [rad],
        shape (7,), when known)."""
        out = self.outcome
        out.cycles += 1
        lead = self._lead_in
        if lead is not None and not lead.finished:
            p, v = lead.advance()
            q_next, _ = self._drive.step(q_cmd, p, v, self._R)
            return MotionStep(q_next, energize=True, target=self.center)
        self._k += 1
        t = self._k * self._dt
        p, v = self.cut.cut_path(t)
        q_next, _ = self._drive.step(q_cmd, p, v, self._R)
        done = t >= self._end
        if done:
            out.finished = True
            if q_measured is not None:
                out.final_tip_error = float(np.linalg.norm(self._tip(q_measured) - self.center))
        return MotionStep(q_next, finished=done, energize=t <= self.cut.duration, target=self.center)


# ------------------------------------------------------------------------------------------- executor
_SourceFactory = Callable[[Drive, FloatArray, FloatArray], MotionSource]
"""(drive, commanded joints at hand-over [rad], orientation to hold) → source."""


@dataclass
class _Plan:
    """One chain to run: its phases' factories, their outcomes, the targets."""

    factories: list[_SourceFactory]
    outcomes: list[MotionOutcome]
    checkpoints: list[tuple[Phase, FloatArray]] = field(default_factory=list)


class Executor:
    """Runs trials' motions and bring-up moves on a cell's parts.

    Args:
        arm, cautery: the arm and cautery links (``Cell.arm``, ``Cell.cautery``).
        kinematics: the arm with its calibrated tool (``Cell.kinematics``).
        urdf: that model's URDF (``Cell.urdf``; the supervisor builds its own model from it).
        T_base_task: calibrated task frame, shape (4, 4) (``Cell.frames.T_base_task``).
        config: the cell configuration (control, safety, cut sections).
        estop: the cell's e-stop latch (``Cell.estop``).
        operator_enable: returns True while the operator holds the cautery enable (the CLI sets it; the
            mock's ``--yes`` holds it). Default: never held (no energy).
        on_event: optional callback for every safety event (called in the loop thread: must not block).
        on_cycle: optional per-cycle logging hook (see :class:`StreamingLoop`).
        rate_hz: control rate [Hz]; default ``config.control.rate_hz``.
        gains: resolved-rate gains (its ``velocity_scale`` is replaced by the supervisor-derived bound).
        preflight: dry-run every chain before sending (refuse on any violation).
        reach_tolerance: a motion counts as reached when the measured tip ends within this [m].
        settle_tolerance: the measured tip must come within this of a target before the next phase [m].
        settle_timeout: the most time spent waiting for it [s].
        governor_acceleration: joint acceleration bound of the sources [rad/s²]; default 40 % of
            ``safety.joint_acceleration`` (see :class:`JointAccelerationGovernor`).

    Use as a context manager (or call :meth:`close`): closing stops the arm if it moves and ends the loop.
    """

    def __init__(
        self,
        arm: Arm,
        cautery: CauteryUnit,
        kinematics: RobotKinematics,
        urdf: str,
        T_base_task: npt.ArrayLike,
        config: CellConfig,
        *,
        estop: EStopLatch,
        operator_enable: Callable[[], bool] | None = None,
        on_event: Callable[[SafetyEvent], None] | None = None,
        on_cycle: Callable[[CycleRecord], None] | None = None,
        rate_hz: float | None = None,
        gains: RateGains | None = None,
        preflight: bool = True,
        reach_tolerance: float = 1e-3,
        settle_tolerance: float = 1e-4,
        settle_timeout: float = 1.0,
        governor_acceleration: float | None = None,
    ) -> None:
        rate = float(config.control.rate_hz if rate_hz is None else rate_hz)
        self.settings = LoopSettings(
            rate_hz=rate,
            max_deadline_misses=config.control.max_deadline_misses,
            realtime_priority=config.control.realtime_priority,
            io_thread_priority=config.control.io_thread_priority,
            cpu_latency_us=config.control.cpu_latency_us,
            cpu=config.control.cpu,
        )
        for name, value, high in (
            ("reach_tolerance [m]", reach_tolerance, 0.05),
            ("settle_tolerance [m]", settle_tolerance, 0.01),
            ("settle_timeout [s]", settle_timeout, 10.0),
        ):
            if not (math.isfinite(value) and 0.0 < value <= high):
                raise ExecutorError(f"{name} must be within (0, {high}], got {value!r}")
        self.arm = arm
        self.cautery = cautery
        self.kinematics = kinematics
        self.urdf = urdf
        self.config = config
        self.T_base_task = check_transform(T_base_task, "T_base_task")
        self.estop = estop
        self.dt = 1.0 / rate
        self.preflight_enabled = bool(preflight)
        self.reach_tolerance = float(reach_tolerance)
        self.settle_tolerance = float(settle_tolerance)
        self.settle_cycles = max(1, int(math.ceil(settle_timeout * rate)))
        self.limits: SafetyLimits = safety_limits_from_config(config.safety, urdf, self.T_base_task)
        if governor_acceleration is None:
            governor_acceleration = 0.4 * config.safety.joint_acceleration
        a_sup = config.safety.joint_acceleration
        if not (math.isfinite(governor_acceleration) and 0.0 < governor_acceleration <= 0.8 * a_sup):
            raise ExecutorError(
                f"governor_acceleration must be within (0, {0.8 * a_sup}] rad/s² (80 % of "
                f"safety.joint_acceleration), got {governor_acceleration!r}"
            )
        self._operator_enable = operator_enable if operator_enable is not None else (lambda: False)
        self._user_on_event = on_event
        self._events: list[SafetyEvent] = []
        self.gains = gains if gains is not None else RateGains()
        self._qdot_max = joint_speed_bound(kinematics, self.dt, config.safety)
        self.governor_acceleration = governor_acceleration
        # one thread at a time: the loop while a chain runs; the caller's, holding _run_lock, to build a chain's
        # first source while none runs (_run_collector_paused)
        self._drive = self.new_drive()
        self._run_lock = threading.Lock()
        self._tip_caller = TipKinematics(kinematics)  # caller thread only
        self.supervisor = SetpointSupervisor(
            urdf, self.limits, "tcp", self.dt, estop=estop, on_event=self._on_event
        )
        self.interlock = CauteryInterlock(config.safety.cautery_max_distance)
        self.loop = StreamingLoop(
            arm,
            cautery,
            self.supervisor,
            kinematics,
            self.settings,
            estop=estop,
            interlock=self.interlock,
            operator_enable=self._operator_enable,
            on_cycle=on_cycle,
        )
        self._closed = False
        self._frozen = False  # this executor froze the collector (collector_pause); released at close
        self.prebuilt_taken: bool | None = None
        """For the last motion call that ran (one refused because another was running leaves it): True when
        the control loop ran its first motion from the source built before submit, False when it built its own
        (its setpoint had changed); None when the loop never decided — no source was built ahead (the loop
        was not yet streaming, or busy), the call was refused, or the chain ended before its first motion."""

    @classmethod
    def from_cell(cls, cell: Any, arm: Arm | None = None, **kwargs: Any) -> Executor:
        """An executor on an opened :class:`runtime.cell.Cell` (arm, cautery, kinematics, frames, e-stop);
        ``arm`` stands in for the cell's arm when given (a wrapper around it, e.g. a benchmark's timing
        proxy)."""
        return cls(
            cell.arm if arm is None else arm,
            cell.cautery,
            cell.kinematics,
            cell.urdf,
            cell.frames.T_base_task,
            cell.config,
            estop=cell.estop,
            **kwargs,
        )

    @property
    def native(self) -> bool:
        """True when the loop's drive steps through the compiled rate kernel (see :class:`Drive`)."""
        return self._drive.native

    def new_drive(self) -> Drive:
        """A fresh controller + governor + tip kinematics with this executor's settings (one per thread)."""
        ctl = ResolvedRateController(self.kinematics, self.dt, self.gains, qdot_max=self._qdot_max)
        gov = JointAccelerationGovernor(self.governor_acceleration, self.dt)
        return Drive(ctl, gov, TipKinematics(self.kinematics))

    # ------------------------------------------------------------------------------------ lifecycle
    def __enter__(self) -> Executor:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        """Stop the arm if it moves, end the loop (sending ends at the hold position), cautery off."""
        if self._closed:
            return
        self._closed = True
        self.loop.close()
        if self._frozen and not self.loop.running:
            release_frozen()  # the thread has ended: a full collection stalls nothing now

    def abort(self, reason: str = "abort requested") -> None:
        """Stop now, from any thread: cautery off, jerk-limited stop, hold (the run returns ABORTED)."""
        self.loop.request_abort(reason)

    def reset(self, operator_ack: str) -> None:
        """Operator acknowledgement after a stop: the supervisor back to RUNNING from its hold position (the
        arm's last command; refused when the arm is measured farther from it than the tracking bound).

        Raises:
            SafetyError: empty acknowledgement, or the e-stop latch is still triggered (reset it first).
            ExecutorError: the stop is still running, the loop has stopped sending, or the arm is not at its
                hold position.
        """
        self.loop.reset(operator_ack)
        self.interlock.deny()

    @property
    def events(self) -> tuple[SafetyEvent, ...]:
        """Every safety event since construction (dry-run refusals included), oldest first."""
        return tuple(self._events)

    def _on_event(self, ev: SafetyEvent) -> None:
        self._events.append(ev)
        cb = self._user_on_event
        if cb is not None:
            try:
                cb(ev)
            except Exception:  # noqa: S110 - a logging callback must not break the loop
                pass

    # ---------------------------------------------------------------------------------------- motions
    def execute(self, waypoints_task: npt.ArrayLike, timeout: float | None = None) -> ExecutionResult:
        """A trial's motion: APPROACH through the waypoints, CUT about the last one, RETRACT.

        Args:
            waypoints_task: the planner's waypoints in the TASK frame [m], shape (N, 3); the last one is the
                estimated attachment point.
            timeout: the most time the chain may take [s]; default from the dry run (×1.5 + 5 s).

        Returns:
            The result (never raises for a refused or stopped motion; see ``status``).
        """
        t_call = time.monotonic()
        try:
            wp, cut, up = _trial_geometry(waypoints_task, self.config, self.T_base_task)
        except (ExecutorError, TypeError, ValueError) as e:
            return self._refused(f"invalid trial: {e}", t_call)
        bad = workspace_violations(_trial_checkpoints(wp, cut, up), self.config.safety)  # task frame, as the box
        if bad:
            return self._refused("outside the workspace", t_call, bad)
        plan = self._trial_plan(wp, cut, up)
        return self._run(plan, t_call, timeout)

    def move_to(
        self, p: npt.ArrayLike, frame: Frame | str = Frame.TASK, timeout: float | None = None
    ) -> ExecutionResult:
        """Move the tip to ``p`` in ``frame`` (task or base), orientation held (bring-up).

        Args:
            p: the target [m], shape (3,); or a path, shape (N, 3): the tip passes within the blend radius
                of each point and stops on the last.
            frame: frame of ``p``.
            timeout: the most time the motion may take [s]; default from the dry run.

        Returns:
            The result; ``final_tip_error`` is the measured distance to the (last) target at rest [m].
        """
        t_call = time.monotonic()
        try:
            fr = Frame(frame)
        except ValueError:
            return self._refused(f"frame {frame!r} is not valid; valid: {[f.value for f in Frame]}", t_call)
        try:
            pts = np.array(p, dtype=np.float64)
        except (TypeError, ValueError) as e:
            return self._refused(f"target must be 3 numbers [m] or an (N, 3) path, got {p!r}: {e}", t_call)
        if pts.shape == (3,):
            pts = pts[None, :]
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 1 or not np.all(np.isfinite(pts)):
            return self._refused(
                f"target must be 3 finite numbers [m] or an (N, 3) path, got {pts.shape}: {pts.tolist()}",
                t_call,
            )
        T = self.T_base_task if fr is Frame.TASK else np.eye(4)
        pts_base = transform_points(T, pts)
        bad = target_workspace_violations(pts, fr, self.T_base_task, self.config.safety)
        if bad:
            return self._refused("outside the workspace", t_call, bad)
        limits = ReferenceLimits.from_control(self.config.control)
        out = MotionOutcome(Phase.MOVE, pts_base[-1])

        def move(drive: Drive, q: FloatArray, R: FloatArray) -> MotionSource:
            return CartesianSource(
                Phase.MOVE, drive, q, pts, T, limits, R, self.settle_tolerance, self.settle_cycles, out
            )

        plan = _Plan([move], [out], [(Phase.MOVE, pts_base[-1])])
        return self._run(plan, t_call, timeout)

    # ------------------------------------------------------------------------------------- internals
    def _trial_plan(self, wp: FloatArray, cut: CutMotion, up: FloatArray) -> _Plan:
        c = self.config.control
        approach_limits = ReferenceLimits.from_control(c)
        slow = ReferenceLimits(
            c.tool_speed_near_tissue, c.tool_speed_near_tissue, c.tool_acceleration, c.tool_jerk, 0.0
        )
        fast = ReferenceLimits(c.tool_speed, c.tool_speed_near_tissue, c.tool_acceleration, c.tool_jerk, 0.0)
        T = self.T_base_task
        centre = cut.center_task
        lift = min(c.near_tissue_radius, c.retract_height)
        mid = centre + np.array([0.0, 0.0, lift])
        o_app = MotionOutcome(Phase.APPROACH, transform_points(T, wp[-1]))
        o_cut = MotionOutcome(Phase.CUT, cut.center_base)
        o_up1 = MotionOutcome(Phase.RETRACT, transform_points(T, mid))
        o_up2 = MotionOutcome(Phase.RETRACT, transform_points(T, up))
        st, sc = self.settle_tolerance, self.settle_cycles

        def approach(drive: Drive, q: FloatArray, R: FloatArray) -> MotionSource:
            return CartesianSource(Phase.APPROACH, drive, q, wp, T, approach_limits, R, st, sc, o_app)

        def cutting(drive: Drive, q: FloatArray, R: FloatArray) -> MotionSource:
            return CutSource(drive, q, cut, R, slow, 0.1, o_cut)

        def lift_slow(drive: Drive, q: FloatArray, R: FloatArray) -> MotionSource:
            return CartesianSource(Phase.RETRACT, drive, q, mid, T, slow, R, st, sc, o_up1)

        def lift_fast(drive: Drive, q: FloatArray, R: FloatArray) -> MotionSource:
            return CartesianSource(Phase.RETRACT, drive, q, up, T, fast, R, st, sc, o_up2)

        factories: list[_SourceFactory] = [approach, cutting, lift_slow]
        outcomes = [o_app, o_cut, o_up1]
        if c.retract_height > lift + 1e-6:
            factories.append(lift_fast)
            outcomes.append(o_up2)
        checkpoints = [(o.phase, o.target_base) for o in outcomes]
        return _Plan(factories, outcomes, checkpoints)

    def _snapshot_ok(self) -> tuple[FloatArray | None, str]:
        """The measured joints when the arm is ready to be commanded, else (None, why)."""
        st = self.arm.latest_state()
        if st is None:
            return None, "no arm state received"
        age = time.monotonic() - st.received
        if not age <= self.config.safety.state_timeout:
            return None, f"the arm state is {age:.3f} s old (timeout {self.config.safety.state_timeout} s)"
        if int(st.session_state) != COMMANDING_ACTIVE or not st.commandable:
            return None, (
                f"the arm is not commandable ({st.session_state.name} / {st.connection_quality.name}); "
                "needs COMMANDING_ACTIVE with GOOD or better"
            )
        return np.array(st.q, dtype=np.float64), ""

    def _refused(
        self,
        message: str,
        t_call: float,
        violations: tuple[Violation, ...] = (),
        preflight: PreflightReport | None = None,
        phase: Phase = Phase.IDLE,
    ) -> ExecutionResult:
        now = time.monotonic()
        events = tuple(
            SafetyEvent(now, v, SupervisorMode.RUNNING, SafetyAction.REJECT, phase.value) for v in violations
        )
        for ev in events:
            self._on_event(ev)
        status = ExecutionStatus.ESTOP if self.estop.is_triggered else ExecutionStatus.REFUSED
        detail = "; ".join(str(v) for v in violations)
        return ExecutionResult(
            status=status,
            phase_reached=Phase.IDLE,
            final_tip_error=math.nan,
            events=events,
            timing=self.loop.timing(),
            cautery_on_time=0.0,
            preflight=preflight,
            message=f"refused, nothing sent: {message}" + (f" ({detail})" if detail else ""),
        )

    def _preflight(self, plan: _Plan, q0: FloatArray, R: FloatArray) -> PreflightReport:
        """Dry run of the chain: same sources and controller law, a perfectly tracking arm, own supervisor."""
        t0 = time.perf_counter()
        drive = self.new_drive()
        sup = SetpointSupervisor(self.urdf, self.limits, "tcp", self.dt)
        q = q0.copy()
        t = 0.0
        cycles = 0
        phase = Phase.IDLE
        # the factories write into the plan's outcomes: run them on copies so the real run starts clean
        saved = [(o.final_tip_error, o.cycles, o.finished) for o in plan.outcomes]
        max_cycles = int(600.0 / self.dt)
        try:
            for factory in plan.factories:
                src = factory(drive, q, R)
                phase = Phase(src.label)
                sup.set_phase(src.label)
                while True:
                    if cycles % 8 == 0:
                        time.sleep(0)  # let the control loop thread take the GIL (it may be holding)
                    step = src.step(q, q)
                    snap = ArmSnapshot(q, COMMANDING_ACTIVE, t, connection_quality=CONNECTION_GOOD)
                    verdict = sup.check(step.q_next, t, snap)
                    t += self.dt
                    cycles += 1
                    if not verdict.ok or verdict.q is None:
                        return PreflightReport(
                            False, cycles, t, verdict.violations, phase, time.perf_counter() - t0
                        )
                    q = np.array(verdict.q)
                    if step.finished:
                        break
                    if cycles > max_cycles:
                        v = Violation(
                            ViolationKind.INVALID_INPUT,
                            t,
                            600.0,
                            None,
                            f"{phase.value} did not finish within 600 s",
                        )
                        return PreflightReport(False, cycles, t, (v,), phase, time.perf_counter() - t0)
        except ExecutorError as e:
            v = Violation(ViolationKind.INVALID_INPUT, math.nan, math.nan, None, f"{phase.value}: {e}")
            return PreflightReport(False, cycles, t, (v,), phase, time.perf_counter() - t0)
        finally:
            for o, (err, cyc, finished) in zip(plan.outcomes, saved, strict=True):
                o.final_tip_error, o.cycles, o.finished = err, cyc, finished
        return PreflightReport(True, cycles, t, (), phase, time.perf_counter() - t0)

    def _run(self, plan: _Plan, t_call: float, timeout: float | None) -> ExecutionResult:
        # No full cyclic-GC pass may stall the control thread (collector_pause): it streams from the first
        # motion until close, between motions too. So: collect only before it starts, freeze, keep the
        # collector off for the motion and the objects frozen until close; then a fresh arm state is taken.
        # One motion call at a time on an executor: the first source of a chain is built on the loop's drive in
        # the caller's thread, which is safe only while no other caller builds or submits. A second call is
        # refused, not queued: nothing is built or sent for it.
        if not self._run_lock.acquire(blocking=False):
            return self._refused("another motion call on this executor is still running", t_call)
        try:
            streaming = self.loop.running
            self._frozen = True
            with collector_paused(collect=not streaming, unfreeze=False):
                return self._run_collector_paused(plan, t_call, timeout)
        finally:
            self._run_lock.release()

    def _run_collector_paused(self, plan: _Plan, t_call: float, timeout: float | None) -> ExecutionResult:
        self.prebuilt_taken = None
        if self._closed:
            return self._refused("the executor is closed", t_call)
        if self.estop.is_triggered:
            return self._refused(f"the e-stop is triggered ({self.estop.reason})", t_call)
        if self.supervisor.mode is not SupervisorMode.RUNNING or self.loop.fault is not None:
            why = self.loop.fault.message if self.loop.fault is not None else self.supervisor.mode.value
            return self._refused(f"the supervisor is not running ({why}); reset it first", t_call)
        try:
            self.arm.wait_for_state(1.0)
        except HardwareError as e:
            return self._refused(f"no fresh arm state: {e}", t_call)
        q0, why = self._snapshot_ok()
        if q0 is None:
            return self._refused(why, t_call)
        q_ref = self.loop.last_sent
        q_start = q0 if q_ref is None else q_ref
        _, R = self._tip_caller.pose(q_start)
        pre: PreflightReport | None = None
        if self.preflight_enabled:
            pre = self._preflight(plan, q_start, R)
            if not pre.ok:
                return self._refused(
                    f"the dry run found a violation in {pre.phase.value}",
                    t_call,
                    pre.violations,
                    pre,
                    pre.phase,
                )
        if timeout is None:
            expected = pre.duration if pre is not None else 60.0
            timeout = 1.5 * expected + 5.0 + len(plan.factories) * self.settle_cycles * self.dt
        elif pre is not None and pre.duration > timeout:  # it would be stopped part way: do not start it
            return self._refused(
                f"the dry run's motion takes {pre.duration:.3g} s, longer than the timeout {timeout:.3g} s: it "
                "would be stopped part way (give a longer timeout, or none: then the dry run's duration sets it)",
                t_call,
            )
        n_events = len(self._events)
        sent0 = self.loop.sent
        on0 = self.loop.cautery_on_time
        started: list[Phase] = []
        # The first motion's source is built here, in the caller's thread, when the loop holds a known setpoint
        # and runs no chain (so nothing uses the drive meanwhile, and only this thread submits): building one
        # (its Ruckig reference, the checks of its waypoints and frames, the start tip) costs 0.4-0.8 ms of
        # CPU, which in the control thread made the first cycle of every motion overrun its period. The loop
        # takes it only if its own last setpoint is still exactly the one it was built from; otherwise it
        # builds the source from its own setpoint, as it always did. A source that cannot be built is
        # refused here, before anything is sent. While this runs the loop's hold cycles may wait for the GIL
        # for up to one C call of it (a Ruckig calculation) beyond the switch interval.
        prebuilt: tuple[MotionSource, FloatArray] | None = None  # (the source, the setpoint it starts from)
        if q_ref is not None and not self.loop.busy:
            try:
                prebuilt = (plan.factories[0](self._drive, q_ref, R), q_ref)
            except Exception as e:  # in the loop this would have been a fault: here nothing was sent yet
                return self._refused(f"the first motion cannot be built: {type(e).__name__}: {e}", t_call)

        def bind(f: _SourceFactory, pre: tuple[MotionSource, FloatArray] | None) -> MotionFactory:
            def factory(q: FloatArray) -> MotionSource:
                if pre is None:
                    src = f(self._drive, q, R)
                else:
                    self.prebuilt_taken = bool(np.array_equal(q, pre[1]))
                    src = pre[0] if self.prebuilt_taken else f(self._drive, q, R)
                started.append(Phase(src.label))
                return src

            return factory

        try:
            self.loop.submit([bind(f, prebuilt if i == 0 else None) for i, f in enumerate(plan.factories)])
        except ExecutorError as e:
            return self._refused(str(e), t_call)
        timed_out = self._wait(timeout)
        return self._result(plan, started, n_events, sent0, on0, pre, timed_out)

    def _wait(self, timeout: float) -> bool:
        """Wait for the chain (or its stop); Ctrl-C aborts. Returns True when the executor timed out."""
        deadline = time.monotonic() + timeout
        timed_out = False
        stop_deadline = math.inf
        while True:
            try:
                if self.loop.wait(0.05):
                    return timed_out
                now = time.monotonic()
                if not self.loop.running and self.loop.busy:
                    return timed_out
                if now > deadline and not timed_out:
                    timed_out = True
                    self.loop.request_abort(f"the motion did not complete within {timeout:.3g} s")
                    stop_deadline = now + 10.0
                if now > stop_deadline:
                    return timed_out
            except KeyboardInterrupt:
                self.abort("Ctrl-C")
                stop_deadline = min(stop_deadline, time.monotonic() + 10.0)

    def _result(
        self,
        plan: _Plan,
        started: list[Phase],
        n_events: int,
        sent0: int,
        on0: float,
        pre: PreflightReport | None,
        timed_out: bool,
    ) -> ExecutionResult:
        fault = self.loop.fault
        if fault is not None:  # a fault right after the chain completed: report once the stop has settled
            self.loop.wait(10.0)
        complete = fault is None and not self.loop.busy and all(o.finished for o in plan.outcomes)
        if fault is None and not complete:
            status = ExecutionStatus.FAULT
            message = "the control loop stopped before the motion completed"
        elif fault is None:
            status = ExecutionStatus.DONE
            message = "done"
        else:
            status = {
                FaultKind.ESTOP: ExecutionStatus.ESTOP,
                FaultKind.ABORT: ExecutionStatus.FAULT if timed_out else ExecutionStatus.ABORTED,
                FaultKind.EXCEPTION: ExecutionStatus.FAULT,
                FaultKind.SAFETY: ExecutionStatus.STOPPED_SAFETY,
                FaultKind.DEADLINE: ExecutionStatus.STOPPED_SAFETY,
            }[fault.kind]
            message = fault.message
        phase = started[-1] if started else Phase.IDLE
        if status is ExecutionStatus.DONE and plan.outcomes and plan.outcomes[0].phase is not Phase.MOVE:
            phase = Phase.DONE
        # the error to the target of the phase reached, measured now (the arm is at rest)
        target = None
        for o in plan.outcomes:
            if o.started:
                target = o.target_base
        err = math.nan
        st = self.arm.latest_state()
        if target is not None and st is not None:
            err = float(np.linalg.norm(self._tip_caller(np.array(st.q)) - target))
        motions = tuple(
            MotionReport(
                o.phase,
                o.target_base.copy(),
                o.final_tip_error,
                bool(o.final_tip_error <= self.reach_tolerance),
                o.cycles,
            )
            for o in plan.outcomes
            if o.finished
        )
        return ExecutionResult(
            status=status,
            phase_reached=phase,
            final_tip_error=err,
            events=tuple(self._events[n_events:]),
            timing=self.loop.timing(),
            cautery_on_time=self.loop.cautery_on_time - on0,
            motions=motions,
            fault=fault,
            stop=self.loop.stop_record if fault is not None else None,
            preflight=pre,
            setpoints_sent=self.loop.sent - sent0,
            message=message,
        )


def workspace_violations(
    points_task: Sequence[tuple[str, npt.ArrayLike]], safety: SafetyLimitsConfig
) -> tuple[Violation, ...]:
    """A WORKSPACE violation per named TASK-frame point [m], shape (3,) each, outside the cell's box
    (``safety.workspace_min`` … ``workspace_max``), with the value and the bound of the worst axis."""
    lo = np.array(safety.workspace_min)
    hi = np.array(safety.workspace_max)
    out: list[Violation] = []
    for name, p_task in points_task:
        p = np.asarray(p_task, dtype=np.float64)
        if not np.isfinite(p).all():  # NaN compares false with every bound: it would pass as inside
            axis = int(np.argmin(np.isfinite(p)))
            out.append(
                Violation(
                    ViolationKind.NON_FINITE,
                    float(p[axis]),
                    math.nan,
                    axis,
                    f"{name} at task {p.tolist()} m is not a finite point (task {'xyz'[axis]} = {p[axis]})",
                )
            )
            continue
        excess = np.maximum(lo - p, p - hi)
        axis = int(np.argmax(excess))
        if not excess[axis] > 0.0:
            continue
        bound = float(hi[axis] if p[axis] > hi[axis] else lo[axis])
        out.append(
            Violation(
                ViolationKind.WORKSPACE,
                float(p[axis]),
                bound,
                axis,
                f"{name} at task {np.round(p, 4).tolist()} m is outside the workspace box: task "
                f"{'xyz'[axis]} = {_past(float(p[axis]), bound)}, bound {bound:.4f} m "
                f"(box {lo.tolist()} to {hi.tolist()})",
            )
        )
    return tuple(out)


def target_workspace_violations(
    points: FloatArray, frame: Frame, T_base_task: FloatArray, safety: SafetyLimitsConfig
) -> tuple[Violation, ...]:
    """A WORKSPACE violation per target [m], shape (N, 3), given in ``frame``, outside the cell's box (task
    frame). A task-frame target is judged as given — the box's own frame: a round trip through the base frame
    rounds a point on a face of the box past it —, a base-frame one mapped into the task frame by
    ``T_base_task``, shape (4, 4)."""
    named = [f"target {i} ({frame.value} frame)" for i in range(len(points))]
    if frame is Frame.TASK:
        return workspace_violations(list(zip(named, points, strict=True)), safety)
    R, t = T_base_task[:3, :3], T_base_task[:3, 3]
    return workspace_violations([(n, (np.asarray(p) - t) @ R) for n, p in zip(named, points, strict=True)], safety)


def _past(value: float, bound: float) -> str:
    """``value`` [m] to 4 decimals, or — when that would read as the bound itself — in full, with the excess."""
    text = f"{value:.4f}"
    if text != f"{bound:.4f}":
        return f"{text} m"
    return f"{value!r} m (past the bound by {abs(value - bound):.2g} m)"


def _trial_geometry(
    waypoints_task: npt.ArrayLike, config: CellConfig, T_base_task: FloatArray
) -> tuple[FloatArray, CutMotion, FloatArray]:
    """(waypoints [m] shape (N, 3), the cut about the last one, the retract point [m]), all in the TASK frame.

    Raises:
        ExecutorError: waypoints not of shape (N, 3) with N >= 1 (TypeError / ValueError: not numbers).
    """
    wp = np.array(waypoints_task, dtype=np.float64)
    if wp.ndim == 1 and wp.shape == (3,):
        wp = wp[None, :]
    if wp.ndim != 2 or wp.shape[1] != 3 or wp.shape[0] < 1:
        raise ExecutorError(f"waypoints must have shape (N, 3) [m], got {wp.shape}")
    cut = CutMotion.from_config(wp[-1], config.cut, T_base_task)
    return wp, cut, retract_waypoint(cut.center_task, config.control.retract_height)


def _trial_checkpoints(wp: FloatArray, cut: CutMotion, up: FloatArray) -> list[tuple[str, FloatArray]]:
    """The TASK-frame points [m] a trial's motion passes: each waypoint, both ends of the cut's stroke, the
    retract point."""
    checks = [(f"waypoint {i}", p) for i, p in enumerate(wp)]
    stroke = np.array([cut.amplitude, 0.0, 0.0])
    checks += [("cut stroke +x", cut.center_task + stroke), ("cut stroke -x", cut.center_task - stroke)]
    return checks + [("retract point", up)]


def trial_workspace_violations(
    waypoints_task: npt.ArrayLike, config: CellConfig, T_base_task: npt.ArrayLike
) -> tuple[Violation, ...]:
    """The workspace violations of a trial's motion through ``waypoints_task`` [m], shape (N, 3), TASK frame —
    the check :meth:`Executor.execute` refuses with, made before an executor exists (the trial asks it before
    the operator reviews a plan that could never run).

    Raises:
        ExecutorError: the waypoints are not of shape (N, 3), or ``T_base_task`` not rigid.
    """
    T = check_transform(T_base_task, "T_base_task")
    try:
        wp, cut, up = _trial_geometry(waypoints_task, config, T)
    except (TypeError, ValueError) as e:
        raise ExecutorError(f"waypoints must be numbers of shape (N, 3) [m]: {e}") from e
    return workspace_violations(_trial_checkpoints(wp, cut, up), config.safety)
