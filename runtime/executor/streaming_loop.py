"""The one control loop: joint setpoints streamed at the control rate, every one checked by the supervisor.

A dedicated thread paced by :class:`hardware.loop_pacer.LoopPacer` (absolute deadlines, ``time.monotonic``,
the clock of ``ArmState.received``). Each cycle:

1. read the newest arm state (``Arm.latest_state()``, never blocks) into a :class:`safety.ArmSnapshot`;
2. while RUNNING, look for faults found outside the supervisor, in this order: the e-stop latch, an abort
   request, the deadline counter (more than ``max_deadline_misses`` consecutive late cycles);
3. step the active :class:`MotionSource` (Cartesian reference → resolved rate → ``q_next``; a cut; a hold)
   from the last commanded joints; check ``q_next`` with the supervisor; send it only if accepted;
4. cautery: only a source that declares itself the cut may ask for energy, and energy is switched on only
   when :class:`safety.CauteryInterlock` allows it (cut phase, tip within ``cautery_max_distance`` of the
   target — the larger of the measured and the commanded tip's distance, the commanded tip being the one the
   supervisor has just computed for that setpoint when its model agrees with the loop's —, operator enable
   held, no e-stop, supervisor RUNNING with this very setpoint accepted and nothing reported). The enable is
   a lease renewed by calling ``enable()`` every such cycle; it is switched off the moment any condition
   fails and when the cut source ends.

Fault path — on ANY fault (supervisor verdict, e-stop, abort, deadline misses, stale arm state, which the
supervisor reports, or an exception anywhere in the cycle), in the same cycle: **cautery off first**, then
the supervisor's jerk-limited stop is planned ONCE from its last accepted state (``plan_joint_stop``, ~1 ms)
and its first row is sent in that same cycle; its rows follow one per cycle, each checked; then HOLD.

HOLD — keep sending, or stop sending? We keep sending the hold position (the last accepted setpoint, the rest
position of the stop), checked by the supervisor, every cycle for as long as this loop runs. Reasons:

* the stop ends at rest and the hold position equals its last row, so every command sent in HOLD is the
  position the arm already stands at: nothing moves;
* lbr_fri_ros2_stack's ``LBRJointPositionCommandController`` re-applies the last command it received on
  every controller update when commands stop, so on the real cell "stop sending" also holds the last
  command — provided that last command is a rest position, which it is here in either case;
* an arm-side command watchdog (the mock KUKA's, 0.1 s, like an FRI session that gets no commands) would
  otherwise end the commanding session by itself — a second, arm-side stop transient that buys nothing, and
  FACTS: "late commands end the commanding session". Keeping the session leaves recovery to an explicit
  operator reset of the supervisor.

Sending stops only when the loop closes (after the arm is at rest) or when even the stop or the hold cannot be
sent (an exception in STOPPING/HOLD, or the fault path itself raising — its stop's first row not sent): then the
last command that reached the arm is the one it holds, and its own command watchdog stops it.

Events: the supervisor records every violation (value, bound) and calls its ``on_event`` callback; faults
found here are passed to it with :meth:`SetpointSupervisor.trip`, so there is one event log. Timing: the
compute time of every cycle (wake → end of the cycle's work) is kept, with the pacer's period and lateness.
Logging: ``on_cycle(record)`` is called at the end of each cycle, after everything safety-relevant; it must
only enqueue (exceptions are counted and swallowed).
"""

from __future__ import annotations

import logging
import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Protocol

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from hardware.arm import Arm
from hardware.cautery import CauteryMode, CauteryUnit
from hardware.cpu_affinity import (
    AffinityResult,
    AffinityStatus,
    CpuChoice,
    available_cpus,
    control_cpu,
    pin_calling_thread,
)
from hardware.cpu_latency import (
    CPU_LATENCY_MAX_US,
    CpuLatencyRequest,
    CpuLatencyResult,
    CpuLatencyStatus,
    request_cpu_latency,
)
from hardware.errors import HardwareError
from hardware.kinematics import RobotKinematics
from hardware.loop_pacer import CycleTiming, LoopPacer
from hardware.realtime import (
    RaisedThreads,
    RealtimeResult,
    RealtimeStatus,
    fifo_priority_range,
    io_threads,
    make_thread_realtime,
    raise_threads,
)
from hardware.value_checks import integer
from runtime.executor.errors import ExecutorError
from runtime.exit_guard import watch_loop
from safety import (
    ArmSnapshot,
    CauteryInterlock,
    DeadlineCounter,
    EStopLatch,
    SafetyAction,
    SetpointSupervisor,
    StopPlanningError,
    SupervisorMode,
    Verdict,
    Violation,
    ViolationKind,
    check_tracking,
    plan_joint_stop,
)

__all__ = [
    "MotionStep",
    "MotionSource",
    "MotionFactory",
    "FaultKind",
    "LoopFault",
    "fault_message",
    "StopRecord",
    "CycleRecord",
    "LoopTiming",
    "LoopSettings",
    "StreamingLoop",
    "read_operator_enable",
]

FloatArray = npt.NDArray[np.float64]

_log = logging.getLogger(__name__)
_RUNNING = SupervisorMode.RUNNING
_STOPPING = SupervisorMode.STOPPING
_HOLD = SupervisorMode.HOLD


# ----------------------------------------------------------------------------------------------- interface
@dataclass(frozen=True)
class MotionStep:
    """One cycle's output of a motion source.

    Attributes:
        q_next: joint setpoint for the next cycle [rad], shape (7,).
        finished: this is the source's last setpoint (the next cycle starts the next source, or holds).
        energize: the source asks for cautery energy in this cycle (honoured only for a cut source, and only
            when the interlock allows it).
        target: the cautery target point in the base frame [m], shape (3,), or None (required to energize).
    """

    q_next: FloatArray
    finished: bool = False
    energize: bool = False
    target: FloatArray | None = None


class MotionSource(Protocol):
    """Produces one joint setpoint per cycle (returned to the loop thread by a :data:`MotionFactory`).

    Attributes:
        label: the phase label stamped on safety events while this source runs (e.g. ``"approach"``).
        cut_phase: True only for the cut: the only source whose ``energize`` requests are considered.
    """

    label: str
    cut_phase: bool

    def step(self, q_cmd: FloatArray, q_measured: FloatArray | None) -> MotionStep:
        """The next setpoint from the last commanded joints ``q_cmd`` [rad], shape (7,); ``q_measured`` [rad],
        shape (7,), is the newest measured state (None when none is known)."""
        ...


MotionFactory = Callable[[FloatArray], MotionSource]
"""Called in the loop thread with the last commanded joints [rad], shape (7,), at hand-over time, so consecutive
motions join without a gap and each starts exactly where the previous one left the arm. It returns a source
starting there: built then, or one built before from exactly those joints (the executor's first motion)."""


class FaultKind(str, Enum):
    """Why the loop stopped the arm."""

    SAFETY = "safety"
    """The supervisor refused a setpoint (its violations name the limit: workspace, speed, stale state...)."""
    ESTOP = "estop"
    """The e-stop latch was triggered."""
    ABORT = "abort"
    """:meth:`StreamingLoop.request_abort` (operator, Ctrl-C, executor timeout)."""
    DEADLINE = "deadline"
    """More consecutive control deadlines were missed than allowed."""
    EXCEPTION = "exception"
    """An exception in the cycle (source, arm link, cautery link, interlock)."""


@dataclass(frozen=True)
class LoopFault:
    """The first fault since the last reset.

    Attributes:
        kind: the fault class.
        violations: what was violated (value and bound each).
        time: monotonic time of the cycle [s].
        cycle: loop cycle index.
        label: label of the motion source running at the time ("" when idle).
        message: human-readable summary.
    """

    kind: FaultKind
    violations: tuple[Violation, ...]
    time: float
    cycle: int
    label: str
    message: str


# a fault of this kind caused by a violation of that kind: the violation's own kind would repeat the cause
# ("abort: estop: abort: …"), so the message names the fault's kind once and then the violation's text
_SAME_CAUSE = {
    (FaultKind.ESTOP, ViolationKind.ESTOP),
    (FaultKind.ABORT, ViolationKind.ESTOP),
    (FaultKind.DEADLINE, ViolationKind.DEADLINE),
}


def fault_message(kind: FaultKind, violations: Sequence[Violation]) -> str:
    """The operator's line for a fault: ``"<kind>: <what>"``, the kind named once.

    Each violation reads as ``str(v)`` (its kind, index and text: "safety: workspace[2]: …"), except one that
    only restates the fault's cause (an e-stop's, an abort's, a deadline's), which reads as its text alone
    ("estop: e-stop from zenoh: …", "abort: operator abort (Ctrl-C)"); a text that already begins with the
    fault's kind is not prefixed again. With no violations, the kind alone.
    """
    parts = [v.message if (kind, v.kind) in _SAME_CAUSE and v.message else str(v) for v in violations]
    text = "; ".join(parts)
    if not text:
        return kind.value
    prefix = f"{kind.value}: "
    return text if text.startswith(prefix) else prefix + text


@dataclass(frozen=True)
class StopRecord:
    """The jerk-limited stop the loop executed.

    Attributes:
        q_start: last accepted setpoint when the fault hit [rad], shape (7,).
        qd_start: its velocity estimate [rad/s], shape (7,).
        qdd_start: its acceleration estimate [rad/s²], shape (7,).
        planned_distance: rest position minus ``q_start`` per joint [rad], shape (7,).
        duration: planned stop duration [s].
        rows: number of stop setpoints.
        plan_cost: wall time spent planning it [s].
        time: monotonic time of the fault cycle [s].
    """

    q_start: FloatArray
    qd_start: FloatArray
    qdd_start: FloatArray
    planned_distance: FloatArray
    duration: float
    rows: int
    plan_cost: float
    time: float


@dataclass(frozen=True)
class CycleRecord:
    """What one cycle did (for the trial log; built only when ``on_cycle`` is set).

    Attributes:
        index: cycle index since the loop started.
        time: monotonic wake time [s].
        label: running source's label ("" when idle, "stop" while stopping, "hold" in HOLD).
        mode: supervisor mode after the cycle.
        q_sent: setpoint sent [rad], shape (7,), or None when nothing was sent.
        q_measured: newest measured joints [rad], shape (7,), or None.
        state_received: monotonic receive time of that state [s], a lower bound of its arrival
            (:attr:`hardware.arm.ArmState.received`; NaN when none).
        cautery_on: energy requested at the end of the cycle.
        compute: wall time of the cycle's work [s].
        lateness: wake time after the deadline [s].
    """

    index: int
    time: float
    label: str
    mode: SupervisorMode
    q_sent: FloatArray | None
    q_measured: FloatArray | None
    state_received: float
    cautery_on: bool
    compute: float
    lateness: float


@dataclass(frozen=True)
class LoopTiming:
    """Per-cycle timing statistics (percentiles over the last ``history`` cycles). Times in seconds.

    Attributes:
        rate_hz: nominal rate [Hz].
        cycles: cycles run.
        compute_p50, compute_p99, compute_p999, compute_max: cycle work, wake → end [s].
        period_p50, period_p99, period_max: achieved period [s].
        jitter_p99, jitter_max: |period − nominal| [s].
        lateness_max: largest wake delay after a deadline [s].
        missed: cycles flagged late by the pacer; skipped: whole deadlines skipped.
        over_budget: cycles whose work took longer than one period.
        scheduling: the loop thread's scheduling (``RealtimeResult.summary``: "SCHED_FIFO 50", or why not).
        io_scheduling: the process's I/O threads while the loop ran (``RaisedThreads.summary``), or why
            they were left alone.
        gil_wait_p999, gil_wait_max: the wait for the interpreter lock after the kernel woke the loop thread
            (:attr:`hardware.loop_pacer.CycleTiming.gil_wait`) [s]; NaN when the pacer does not measure it.
        cpu_latency: the CPUs' wake-up latency request while the loop ran (``CpuLatencyResult.summary``:
            "CPU wake-up latency held at 0 µs …", or why not).
        cpu_affinity: where the loop thread ran (``AffinityResult.summary``: "on CPU 1 only", or why not).
    """

    rate_hz: float
    cycles: int
    compute_p50: float
    compute_p99: float
    compute_p999: float
    compute_max: float
    period_p50: float
    period_p99: float
    period_max: float
    jitter_p99: float
    jitter_max: float
    lateness_max: float
    missed: int
    skipped: int
    over_budget: int
    scheduling: str = ""
    io_scheduling: str = ""
    gil_wait_p999: float = math.nan
    gil_wait_max: float = math.nan
    cpu_latency: str = ""
    cpu_affinity: str = ""

    def summary(self) -> str:
        """One line in milliseconds."""
        ms = 1e3
        gil = (
            "GIL wait after wake not measured"
            if math.isnan(self.gil_wait_max)
            else f"GIL wait after wake p99.9 {self.gil_wait_p999 * ms:.3f} ms, max {self.gil_wait_max * ms:.3f} ms"
        )
        return (
            f"{self.cycles} cycles at {self.rate_hz:g} Hz: compute p50 {self.compute_p50 * ms:.3f} ms, p99.9 "
            f"{self.compute_p999 * ms:.3f} ms, max {self.compute_max * ms:.3f} ms; period p99 "
            f"{self.period_p99 * ms:.3f} ms, max {self.period_max * ms:.3f} ms; jitter p99 "
            f"{self.jitter_p99 * ms:.3f} ms, max {self.jitter_max * ms:.3f} ms; missed {self.missed}, "
            f"skipped {self.skipped}, over budget {self.over_budget}; {gil}; "
            f"{self.scheduling or 'scheduling unknown'}"
            + (f"; {self.io_scheduling}" if self.io_scheduling else "")
            + (f"; {self.cpu_latency}" if self.cpu_latency else "")
            + (f"; the loop thread {self.cpu_affinity}" if self.cpu_affinity else "")
        )


@dataclass(frozen=True)
class LoopSettings:
    """Parameters of the loop.

    Attributes:
        rate_hz: control rate [Hz], in [10, 1000] (the supervisor's ``dt`` must be ``1 / rate_hz``).
        max_deadline_misses: consecutive late cycles tolerated while RUNNING, >= 0.
        spin_s: the pacer's spin before each deadline [s] (2e-4 suits 1 kHz).
        hold_settle: after a stop has reached HOLD, time before the fault is reported complete [s] (lets the
            arm come to rest behind its command), >= 0.
        history: cycles kept for the timing percentiles, >= 1.
        switch_interval: while the loop runs, the interpreter's thread switch interval is lowered to this
            [s] (``sys.setswitchinterval``, process-wide, restored on close): a thread that computes
            without releasing the GIL (a dry run, a decode) then delays a cycle by at most this much instead
            of the default 5 ms. None leaves it alone.
        realtime_priority: the loop thread asks for ``SCHED_FIFO`` at this priority (1..99) when it starts
            (:func:`hardware.realtime.make_thread_realtime`); None keeps the default policy. A refusal is not
            an error: the thread runs at the default policy, :attr:`StreamingLoop.scheduling` and
            ``LoopTiming.scheduling`` say why, and the deadline counter still guards every cycle.
        io_thread_priority: while the loop runs at ``realtime_priority``, the process's I/O threads
            (:func:`hardware.realtime.io_threads`: zenoh's runtime threads, zenoh-python's callback threads,
            the arm state's among them, and the helpers marked with
            :func:`hardware.realtime.mark_io_thread`, the cautery keep-alive) run at ``SCHED_FIFO`` at this
            priority, which must be below
            ``realtime_priority``; they are put back when the loop ends. Why: they take the interpreter lock at
            every message, and one preempted at the default policy while holding it keeps the loop waiting
            after its wake (:attr:`StreamingLoop.gil_wait_times`). None leaves them alone; so does a loop that
            did not get its own real-time priority (the I/O threads must never run above the loop).
        cpu_latency_us: while the loop runs, no CPU enters an idle state slower to wake than this [µs], in
            [0, 2e9] (:func:`hardware.cpu_latency.request_cpu_latency`; 0: the CPUs poll when idle); released
            when the loop ends. None makes no request. A refusal is not an error: the loop runs,
            ``LoopTiming.cpu_latency`` says why, and the deadline counter still guards every cycle.
        cpu: the loop thread runs on this CPU only (:func:`hardware.cpu_affinity.control_cpu`: a CPU number,
            "last": the highest CPU the process may use when it may use two or more; None: any CPU), so that
            its caches stay its own between cycles. A CPU the process may not use is not an error: the thread
            runs on any CPU and ``LoopTiming.cpu_affinity`` says why.
    """

    rate_hz: float
    max_deadline_misses: int = 10
    spin_s: float = 2e-4
    hold_settle: float = 0.2
    history: int = 200_000
    switch_interval: float | None = 1e-4
    realtime_priority: int | None = None
    io_thread_priority: int | None = None
    cpu_latency_us: int | None = None
    cpu: CpuChoice = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 10.0 <= self.rate_hz <= 1000.0):
            raise ExecutorError(f"rate_hz must be within [10, 1000] Hz, got {self.rate_hz!r}")
        m = self.max_deadline_misses
        if isinstance(m, bool) or not isinstance(m, int) or m < 0:
            raise ExecutorError(f"max_deadline_misses must be an int >= 0, got {m!r}")
        if not (math.isfinite(self.spin_s) and 0.0 <= self.spin_s <= 1.0 / self.rate_hz):
            raise ExecutorError(f"spin_s must be within [0, {1.0 / self.rate_hz}] s, got {self.spin_s!r}")
        if not (math.isfinite(self.hold_settle) and 0.0 <= self.hold_settle <= 10.0):
            raise ExecutorError(f"hold_settle must be within [0, 10] s, got {self.hold_settle!r}")
        if isinstance(self.history, bool) or not isinstance(self.history, int) or self.history < 1:
            raise ExecutorError(f"history must be an int >= 1, got {self.history!r}")
        si = self.switch_interval
        if si is not None and not (math.isfinite(si) and 1e-6 <= si <= 0.005):
            raise ExecutorError(f"switch_interval must be None or within [1e-6, 0.005] s, got {si!r}")
        rp = _fifo_priority("realtime_priority", self.realtime_priority, "for the default policy")
        ip = _fifo_priority("io_thread_priority", self.io_thread_priority, "to leave the I/O threads alone")
        if rp is not None and ip is not None and ip >= rp:
            raise ExecutorError(
                f"io_thread_priority must be below realtime_priority ({rp}): the I/O threads must never "
                f"preempt the control loop; got {ip} (or None to leave them alone)"
            )
        object.__setattr__(self, "realtime_priority", rp)
        object.__setattr__(self, "io_thread_priority", ip)
        if self.cpu_latency_us is not None:
            try:
                lat = integer("cpu_latency_us [µs]", self.cpu_latency_us, low=0, high=CPU_LATENCY_MAX_US)
            except HardwareError as e:
                raise ExecutorError(f"{e} (or None to leave the CPU idle states alone)") from e
            object.__setattr__(self, "cpu_latency_us", lat)
        try:
            control_cpu(self.cpu, ())
        except HardwareError as e:
            raise ExecutorError(f"cpu: {e}") from e


def _fifo_priority(name: str, value: int | None, none_means: str) -> int | None:
    """``value`` checked as a ``SCHED_FIFO`` priority of this kernel, or None; ExecutorError naming ``name``."""
    if value is None:
        return None
    lo, hi = fifo_priority_range()
    try:
        return integer(name, value, low=lo, high=hi)
    except HardwareError as e:
        raise ExecutorError(f"{e} (or None {none_means})") from e


def raise_io_threads(loop: RealtimeResult, priority: int | None) -> tuple[RaisedThreads | None, str]:
    """Raise the process's I/O threads (:func:`hardware.realtime.io_threads`: the zenoh threads and the marked
    helpers, the cautery keep-alive among them) to ``SCHED_FIFO`` ``priority`` for a control loop whose own
    request for real-time scheduling gave ``loop``; returns what was raised (None: nothing) and a line for
    the log.

    Nothing is raised when no priority is asked for, or when the loop itself is not real-time: the I/O
    threads must never run above the control loop.
    """
    if priority is None:
        return None, "I/O threads at their own policy (no I/O thread priority requested)"
    if not loop.applied:
        return None, "I/O threads at their own policy (the control loop is not real-time)"
    raised = raise_threads(io_threads(), priority)
    return raised, raised.summary()


class _OsRequest(Protocol):
    """What a request to the OS for the loop thread reports (``RealtimeResult``, ``AffinityResult``,
    ``CpuLatencyResult``): applied, not requested, or refused."""

    @property
    def applied(self) -> bool: ...

    @property
    def status(self) -> Enum: ...

    def summary(self) -> str: ...


def _warn_if_refused(result: _OsRequest) -> None:
    """Log a request the OS refused (neither applied nor left unasked): the loop runs without it."""
    if not result.applied and result.status.value != "not_requested":
        _log.warning("control loop: %s; the deadline counter still guards every cycle", result.summary())


def _distance(p: FloatArray, target: FloatArray) -> float:
    """‖p − target‖ [m] of two points [m], shape (3,) (NaN in → NaN out)."""
    d = p - target
    return math.sqrt(float(d @ d))


def _same_tip(
    supervisor: SetpointSupervisor, kinematics: RobotKinematics, model: pin.Model, data: pin.Data, tcp: int
) -> bool:
    """True when the supervisor's tool tip equals the loop's (within 1e-9 m) at a few configurations
    across the joint ranges: the supervisor's tip of a setpoint may then stand for the loop's own."""
    lo, hi = kinematics.q_lower, kinematics.q_upper
    for f in (0.5, 0.3, 0.7, 0.45):
        q = lo + f * (hi - lo)
        q[::2] = lo[::2] + (1.0 - f) * (hi[::2] - lo[::2])
        pin.framesForwardKinematics(model, data, q)
        mine = np.array(data.oMf[tcp].translation)
        try:
            theirs = supervisor.tip(q)
        except Exception:  # a supervisor for another arm: do not reuse
            return False
        if not float(np.abs(mine - theirs).max()) <= 1e-9:
            return False
    return True


# ------------------------------------------------------------------------------------------------ the loop


def read_operator_enable(callback: Callable[[], object]) -> bool | None:
    """The operator's enable as the cautery interlock takes it: exactly True or False, else None ("unknown").

    Anything but a bool, or a callback that raises, is *unknown* — which the interlock treats as not held AND
    not a release, so a glitching enable input cannot re-arm energy after a cut (only an explicit False
    followed by a new True does).
    """
    try:
        v = callback()
    except Exception:
        return None
    return v if isinstance(v, bool) else None


class StreamingLoop:
    """The control loop thread (see the module docstring).

    Args:
        arm: the arm link (states in, setpoints out).
        cautery: the cautery enable line.
        supervisor: checks every setpoint; its ``dt`` must equal ``1 / settings.rate_hz``.
        kinematics: the arm with its tool (its model is used with a private ``Data`` for the tip).
        settings: rate, deadline bound, hold settle time.
        estop: the cell's e-stop latch (checked first in every cycle).
        interlock: the stateful cautery interlock (dead-man enable, re-arm after a cut-off).
        operator_enable: returns True while the operator holds the cautery enable (called in the loop
            thread in cut cycles only; an exception counts as not held).
        on_cycle: optional logging hook, called with a :class:`CycleRecord` at the end of every cycle; must
            not block.

    Lifecycle: the thread starts with the first :meth:`submit` and from then on sends a setpoint every cycle
    (motion, hold in RUNNING, stop, hold in HOLD) until :meth:`close`.
    """

    def __init__(
        self,
        arm: Arm,
        cautery: CauteryUnit,
        supervisor: SetpointSupervisor,
        kinematics: RobotKinematics,
        settings: LoopSettings,
        *,
        estop: EStopLatch,
        interlock: CauteryInterlock,
        operator_enable: Callable[[], bool],
        on_cycle: Callable[[CycleRecord], None] | None = None,
    ) -> None:
        dt = 1.0 / settings.rate_hz
        if abs(supervisor.dt - dt) > 1e-12:
            raise ExecutorError(f"supervisor dt {supervisor.dt} s must equal 1 / rate_hz = {dt} s")
        if not callable(operator_enable):
            raise ExecutorError(f"operator_enable must be callable, got {operator_enable!r}")
        self.arm = arm
        self.cautery = cautery
        self.supervisor = supervisor
        self.settings = settings
        self.estop = estop
        self.interlock = interlock
        self.dt = dt
        self._operator_enable = operator_enable
        self._on_cycle = on_cycle
        self._model = kinematics.model
        self._data = self._model.createData()
        self._tcp = kinematics.tcp_id
        self._n = int(self._model.nq)
        self._no_state = ArmSnapshot(np.full(self._n, math.nan), -1, -math.inf, connection_quality=-1)
        # the snapshot of the last state object read (an ArmState is immutable: the same object, the same
        # snapshot — no copy when no new state arrived since the previous cycle)
        self._snap_state: object = None
        self._snap = self._no_state
        # the commanded tip for the cautery distance: the supervisor's own tip of the setpoint it has just
        # accepted (no second forward kinematics), when both kinematic models agree
        self._reuse_tip = _same_tip(supervisor, kinematics, self._model, self._data, self._tcp)
        self._deadlines = DeadlineCounter(settings.max_deadline_misses)
        self._lock = threading.Lock()
        self._queue: deque[MotionFactory] = deque()
        self._active: MotionSource | None = None
        self._done = threading.Event()
        self._done.set()
        self._closing = threading.Event()
        self._thread: threading.Thread | None = None
        self._scheduling = RealtimeResult(RealtimeStatus.NOT_REQUESTED, None)
        self._io_threads: RaisedThreads | None = None
        self._io_scheduling = ""
        self._cpu_latency = CpuLatencyResult(CpuLatencyStatus.NOT_REQUESTED, None)
        self._affinity = AffinityResult(AffinityStatus.NOT_REQUESTED, None)
        self._abort_reason: str | None = None
        self._reset_request: str | None = None
        self._reset_done = threading.Event()
        self._reset_error: BaseException | None = None
        self._fault: LoopFault | None = None
        self._stop: StopRecord | None = None
        self._stop_rows: FloatArray | None = None
        self._stop_k = 0
        self._stop_planned = False  # the fault path planned (or tried to plan) the stop since the last reset
        self._hold_q: FloatArray | None = None
        self._hold_since = math.nan
        self._q_last: FloatArray | None = None
        self._cautery_on = False
        self._on_since = 0.0
        self._on_time = 0.0
        self._cycle_index = 0
        self._sent = 0
        self._sent_cycle = -1
        self._callback_errors = 0
        self._exit_error: BaseException | None = None
        # the pacer keeps the cycles' periods and GIL waits (period_times, gil_wait_times) in rings as long as
        # the loop's own; it records a cycle when it wakes, the loop when the cycle ends: the loop reads them
        # by its own count (while it streams and the ring has wrapped, the entry of the cycle in progress is
        # already the pacer's newest)
        self._pacer = LoopPacer(
            settings.rate_hz, spin_s=settings.spin_s, history=settings.history, clock=time.monotonic
        )
        self._compute = np.zeros(settings.history)
        self._cpu = np.zeros(settings.history)
        self._wakes = np.zeros(settings.history)
        self._over_budget = 0

    # ------------------------------------------------------------------------------------ properties
    @property
    def running(self) -> bool:
        """True while the loop thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def scheduling(self) -> RealtimeResult:
        """The loop thread's scheduling as it started (NOT_REQUESTED before the thread starts or when no
        real-time priority is configured)."""
        return self._scheduling

    @property
    def io_threads(self) -> RaisedThreads | None:
        """The I/O threads raised while the loop runs (``LoopSettings.io_thread_priority``), None when none
        were (not asked for, the loop itself not real-time, or before the thread starts); put back at close."""
        return self._io_threads

    @property
    def cpu_affinity(self) -> AffinityResult:
        """Where the loop thread runs (``LoopSettings.cpu``; NOT_REQUESTED before the thread starts, when no CPU
        is asked for, or "last" with one CPU available)."""
        return self._affinity

    @property
    def cpu_latency(self) -> CpuLatencyResult:
        """The CPUs' wake-up latency request of the loop's last run (``LoopSettings.cpu_latency_us``;
        NOT_REQUESTED before the thread starts or when none is asked for); released when the loop ends."""
        return self._cpu_latency

    @property
    def fault(self) -> LoopFault | None:
        """The first fault since the last reset, or None."""
        return self._fault

    @property
    def stop_record(self) -> StopRecord | None:
        """The last stop executed since the last reset, or None."""
        return self._stop

    @property
    def cautery_on(self) -> bool:
        return self._cautery_on

    @property
    def cautery_on_time(self) -> float:
        """Total time energy was requested [s] (the current burst included)."""
        extra = time.monotonic() - self._on_since if self._cautery_on else 0.0
        return self._on_time + extra

    @property
    def sent(self) -> int:
        """Setpoints sent since construction."""
        return self._sent

    @property
    def last_sent(self) -> FloatArray | None:
        """The last setpoint sent [rad], shape (7,), or None."""
        q = self._q_last
        return None if q is None else q.copy()

    @property
    def callback_errors(self) -> int:
        """Calls of ``on_cycle`` that raised."""
        return self._callback_errors

    @property
    def exit_error(self) -> BaseException | None:
        """The exception that made the loop stop sending (a stop or hold setpoint, or the fault path's first stop
        row, could not be sent), or None."""
        return self._exit_error

    @property
    def busy(self) -> bool:
        """True while a submitted motion chain (or a stop after a fault) is not complete."""
        return not self._done.is_set()

    # --------------------------------------------------------------------------------------- control
    def submit(self, factories: Sequence[MotionFactory]) -> None:
        """Queue a chain of motions (run back to back, then hold) and start the thread if needed.

        Raises:
            ExecutorError: a chain is still running, a fault is latched (reset first), the loop stopped
                sending, or the chain is empty.
        """
        if not factories:
            raise ExecutorError("submit needs at least one motion")
        with self._lock:
            if self._exit_error is not None or self._closing.is_set():
                raise ExecutorError(
                    f"the control loop has stopped sending ({self._exit_error!r}); open a new one"
                )
            if self._fault is not None:
                raise ExecutorError(f"a fault is latched ({self._fault.message}); reset it first")
            if not self._done.is_set():
                raise ExecutorError("a motion chain is still running; wait for it or abort it")
            self._queue.extend(factories)
            self._done.clear()
        self._start_thread()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the submitted chain is complete or the stop after a fault has settled in HOLD.

        Returns True when complete, False on timeout.
        """
        return self._done.wait(timeout)

    def request_abort(self, reason: str) -> None:
        """Stop the arm the safe way (cautery off, jerk-limited stop, hold) at the next cycle; thread-safe."""
        text = str(reason) or "abort requested"
        with self._lock:
            if self._abort_reason is None:
                self._abort_reason = text

    def reset(self, operator_ack: str, timeout: float = 2.0) -> None:
        """Operator reset after a fault: the supervisor back to RUNNING (from the hold position, at rest:
        :meth:`SetpointSupervisor.reset`), the deadline counter and the latched fault cleared; the loop holds
        where it stands (its last command).

        Waits (up to ``timeout`` [s]) for a running stop to settle in HOLD first.

        Raises:
            SafetyError: the acknowledgement is empty or the e-stop latch is still triggered.
            ExecutorError: the stop did not settle, or the loop did not take the reset in time.
        """
        if self._exit_error is not None:  # a stop that could not be sent ended the loop in STOPPING
            raise ExecutorError(
                f"the control loop has stopped sending ({self._exit_error!r}); nothing to reset — open a new one"
            )
        deadline = time.monotonic() + timeout
        while self.supervisor.mode is _STOPPING or (self.running and self._fault is not None and self.busy):
            if time.monotonic() > deadline:
                raise ExecutorError(f"the stop is still running after {timeout} s; reset once the arm holds")
            self._done.wait(0.01)
        if not self.running:
            st = self.arm.latest_state()
            if st is not None:
                self._refuse_reset_away_from_hold(np.asarray(st.q, dtype=np.float64))
            self._do_reset(operator_ack)
            return
        with self._lock:
            self._reset_error = None
            self._reset_done.clear()
            self._reset_request = operator_ack
        if not self._reset_done.wait(timeout):
            raise ExecutorError(f"the control loop did not take the reset within {timeout} s")
        if self._reset_error is not None:
            raise self._reset_error

    def close(self, timeout: float = 5.0) -> None:
        """Stop the arm if it moves (abort → stop → hold), then end the thread (sending stops at the hold
        position) and switch the cautery off. Never raises."""
        try:
            if self.running and not self._done.is_set():
                if self.supervisor.mode is _RUNNING:
                    self.request_abort("control loop closing")
                self._done.wait(timeout)  # the stop runs to HOLD before sending ends
        except Exception:  # noqa: S110 - closing goes on
            pass
        self._closing.set()
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout)
        self._cautery_off(time.monotonic())

    def compute_times(self) -> FloatArray:
        """Work time of each recorded cycle [s], shape (min(cycles, history),) (ring order)."""
        return self._compute[: min(self._cycle_index, self.settings.history)].copy()

    def cpu_times(self) -> FloatArray:
        """CPU time of the loop thread in each recorded cycle [s] (excludes time the OS ran other work; the
        compute times are wall time), shape (min(cycles, history),) (ring order)."""
        return self._cpu[: min(self._cycle_index, self.settings.history)].copy()

    def period_times(self) -> FloatArray:
        """Achieved period of each recorded cycle [s], shape (min(cycles, history),) (ring order; the pacer's
        record, :meth:`hardware.loop_pacer.LoopPacer.period_times`, of the cycles this loop has completed)."""
        return self._pacer.period_times()[: min(self._cycle_index, self.settings.history)]

    def wake_times(self) -> FloatArray:
        """When each recorded cycle woke, on ``time.monotonic`` (system-wide: comparable with other processes'
        CLOCK_MONOTONIC) [s], shape (min(cycles, history),) (ring order); cycle k's period ended at its wake."""
        return self._wakes[: min(self._cycle_index, self.settings.history)].copy()

    def gil_wait_times(self) -> FloatArray:
        """How long each recorded cycle waited for the interpreter lock after the kernel woke the loop thread
        [s] (:attr:`hardware.loop_pacer.CycleTiming.gil_wait`: 0.0 for a wait that did not sleep, NaN when the
        pacer cannot tell), shape (min(cycles, history),) (ring order)."""
        return self._pacer.gil_wait_times()[: min(self._cycle_index, self.settings.history)]

    def timing(self) -> LoopTiming:
        """Timing statistics of the cycles so far (zeros before the first cycle)."""
        n = min(self._cycle_index, self.settings.history)
        if n == 0:
            z = 0.0
            return LoopTiming(
                self.settings.rate_hz,
                0,
                z, z, z, z, z, z, z, z, z, z,
                0, 0, 0,
                self.scheduling.summary(),
                self._io_scheduling,
                cpu_latency=self._cpu_latency.summary(),
                cpu_affinity=self._affinity.summary(),
            )
        c = self._compute[:n]
        p50, p99, p999 = (float(x) for x in np.percentile(c, [50.0, 99.0, 99.9]))
        st = self._pacer.stats()
        jit = np.abs(self._pacer.period_times()[:n] - self.dt)
        gil = self._pacer.gil_wait_times()[:n]
        gil = gil[~np.isnan(gil)]
        return LoopTiming(
            rate_hz=self.settings.rate_hz,
            cycles=self._cycle_index,
            compute_p50=p50,
            compute_p99=p99,
            compute_p999=p999,
            compute_max=float(c.max()),
            period_p50=st.period_p50,
            period_p99=st.period_p99,
            period_max=st.period_max,
            jitter_p99=float(np.percentile(jit, 99.0)),
            jitter_max=float(jit.max()),
            lateness_max=st.lateness_max,
            missed=st.missed,
            skipped=st.skipped,
            over_budget=self._over_budget,
            scheduling=self.scheduling.summary(),
            io_scheduling=self._io_scheduling,
            cpu_latency=self._cpu_latency.summary(),
            cpu_affinity=self._affinity.summary(),
            gil_wait_p999=float(np.percentile(gil, 99.9)) if gil.size else math.nan,
            gil_wait_max=float(gil.max()) if gil.size else math.nan,
        )

    # ---------------------------------------------------------------------------------------- thread
    def _start_thread(self) -> None:
        if self._thread is not None:
            return
        # A daemon, so that an exit never waits on it; runtime.exit_guard still closes it the orderly way.
        self._thread = threading.Thread(target=self._run, name="cautery-control-loop", daemon=True)
        watch_loop(self)
        self._thread.start()

    def _run(self) -> None:
        self._scheduling = make_thread_realtime(self.settings.realtime_priority)  # this thread only
        _warn_if_refused(self._scheduling)
        self._affinity = pin_calling_thread(control_cpu(self.settings.cpu, available_cpus()))  # this thread only
        _warn_if_refused(self._affinity)
        latency: CpuLatencyRequest | None = None
        try:
            latency = request_cpu_latency(self.settings.cpu_latency_us)  # held until this thread ends
            self._cpu_latency = latency.result
            _warn_if_refused(latency.result)
            self._io_threads, self._io_scheduling = raise_io_threads(
                self._scheduling, self.settings.io_thread_priority
            )
            if self._io_threads is not None and self._io_threads.refused:
                _log.warning("control loop: %s", self._io_scheduling)
            self._loop()
        except BaseException:
            # an exception escaped the cycle's own handlers (which turn the cautery off themselves): fail closed
            # before the thread dies, not only when the unit's lease runs out
            try:
                self._cautery_off(time.monotonic())
            except Exception:  # noqa: S110 - a unit's disable must not raise; this thread is ending anyway
                pass
            raise
        finally:
            if self._io_threads is not None:
                self._io_threads.restore()
            if latency is not None:
                latency.release()
        self._done.set()  # only on a normal exit: a thread that died leaves the loop busy (Executor checks)

    def _loop(self) -> None:
        si = self.settings.switch_interval
        previous_si = sys.getswitchinterval()
        if si is not None and si < previous_si:
            sys.setswitchinterval(si)
        try:
            self._cycles()
        finally:  # an exception that escapes the cycles must not leave the process at the loop's interval
            if si is not None and sys.getswitchinterval() == si:
                sys.setswitchinterval(previous_si)

    def _cycles(self) -> None:
        pacer = self._pacer
        clock = time.monotonic
        compute = self._compute
        cpu = self._cpu
        cpu_clock = time.thread_time
        wakes = self._wakes
        hist = self.settings.history
        period = self.dt
        self._await_fresh_state()
        pacer.start()
        while not self._closing.is_set():
            timing = pacer.wait()
            t0 = clock()
            c0 = cpu_clock()
            label, q_sent, snap = self._cycle(timing, t0)
            work = clock() - t0
            i = self._cycle_index % hist
            cpu[i] = cpu_clock() - c0
            compute[i] = work
            wakes[i] = timing.wake
            if work > period:
                self._over_budget += 1
            if self._on_cycle is not None:
                self._emit(timing, t0, label, q_sent, snap, work)
            self._cycle_index += 1
            if self._exit_error is not None:
                break

    def _await_fresh_state(self) -> None:
        """Wait (at most the state watchdog's timeout) for an arm state that arrived after the loop started.

        A link that reads its state when asked (``ZenohArm``: from a ring, on this thread) knows only that a
        state arrived after its previous read: after a pause in reading — between the last state read before
        this motion and this thread's first cycle — the state it finds carries that earlier read's time, and
        the first cycle's watchdog would stop a healthy stream. One wait here, and the reads of every cycle
        after it, keep the receive times within a cycle of the arrivals. When none comes, the first cycle's
        watchdog stops the loop as it should: this only waits, it decides nothing.
        """
        try:
            self.arm.wait_for_state(self.supervisor.limits.state_timeout)
        except Exception:  # noqa: BLE001 - DeviceTimeoutError, a disconnected arm: the first cycle's checks decide
            pass

    def _emit(
        self,
        timing: CycleTiming,
        t0: float,
        label: str,
        q_sent: FloatArray | None,
        snap: ArmSnapshot,
        work: float,
    ) -> None:
        cb = self._on_cycle
        if cb is None:
            return
        try:
            ok = math.isfinite(snap.received)
            cb(
                CycleRecord(
                    index=self._cycle_index,
                    time=t0,
                    label=label,
                    mode=self.supervisor.mode,
                    q_sent=q_sent,
                    q_measured=snap.q_measured if ok else None,
                    state_received=snap.received if ok else math.nan,
                    cautery_on=self._cautery_on,
                    compute=work,
                    lateness=timing.lateness,
                )
            )
        except Exception:
            self._callback_errors += 1

    # ----------------------------------------------------------------------------------------- cycle
    def _cycle(self, timing: CycleTiming, wake: float) -> tuple[str, FloatArray | None, ArmSnapshot]:
        """One cycle; returns (label, setpoint sent or None, the snapshot used)."""
        state = self.arm.latest_state()
        # the check's time is taken AFTER the state is read: a state that arrived while this thread was
        # descheduled must not look as if it came from the future (it can only look older: conservative)
        now = max(time.monotonic(), wake)
        if state is None:
            snap = self._no_state
        elif state is self._snap_state:
            snap = self._snap
        else:
            snap = ArmSnapshot(
                state.q, int(state.session_state), state.received, connection_quality=int(state.connection_quality)
            )
            self._snap_state = state
            self._snap = snap
        if self._reset_request is not None:
            self._take_reset(snap)
        sup = self.supervisor
        mode = sup.mode
        if mode is _RUNNING:
            try:
                return self._running_cycle(timing, now, snap)
            except Exception as e:  # anything in the cycle: fail closed
                if sup.mode is not _RUNNING:
                    # the fault path had begun in this cycle and raised itself (its stop's first row could not
                    # be sent, or planning the stop failed): the supervisor counts that row as the arm's last
                    # command, so a second fault path would plan again from a row the arm never got and send a
                    # setpoint two steps from its last command — stop sending instead
                    return self._stop_sending(e, now, snap)
                v = Violation(
                    ViolationKind.INVALID_INPUT,
                    math.nan,
                    math.nan,
                    None,
                    f"exception in the control cycle: {type(e).__name__}: {e}",
                )
                label = self._active.label if self._active is not None else ""
                try:
                    return self._fault_cycle(FaultKind.EXCEPTION, (v,), now, snap, label)
                except Exception as e2:  # the stop's first row cannot be sent either
                    return self._stop_sending(e2, now, snap)
        try:
            if mode is _STOPPING:
                return "stop", self._stopping_cycle(now, snap), snap
            return "hold", self._hold_cycle(now, snap), snap
        except Exception as e:  # even the stop / hold cannot be sent: stop sending (see the docstring)
            return self._stop_sending(e, now, snap)

    def _stop_sending(self, e: Exception, now: float, snap: ArmSnapshot) -> tuple[str, None, ArmSnapshot]:
        """A stop or hold setpoint could not be sent (or the fault path raised): cautery off, the fault kept
        (the first one, or this exception), and the loop ends after this cycle (``exit_error``) — the arm's
        own command watchdog stops it. Sending on would start from a setpoint the arm may never have got."""
        self._cautery_off(now)
        self._exit_error = e
        if self._fault is None:
            v = Violation(ViolationKind.INVALID_INPUT, math.nan, math.nan, None, f"{type(e).__name__}: {e}")
            message = fault_message(FaultKind.EXCEPTION, (v,))
            self._fault = LoopFault(FaultKind.EXCEPTION, (v,), now, self._cycle_index, "", message)
        return "hold", None, snap

    def _running_cycle(
        self, timing: CycleTiming, now: float, snap: ArmSnapshot
    ) -> tuple[str, FloatArray | None, ArmSnapshot]:
        active = self._active
        label = active.label if active is not None else ""
        # --- faults found outside the supervisor (the supervisor also consults the e-stop latch itself)
        if self.estop.is_triggered:
            v = self.estop.violation() or Violation(ViolationKind.ESTOP, 1.0, 0.0, None, "e-stop")
            return self._fault_cycle(FaultKind.ESTOP, (v,), now, snap, label)
        if self._abort_reason is not None:
            v = Violation(ViolationKind.ESTOP, 1.0, 0.0, None, f"abort: {self._abort_reason}")
            return self._fault_cycle(FaultKind.ABORT, (v,), now, snap, label)
        if self._deadlines.record(not timing.missed):
            v = self._deadlines.violation() or Violation(ViolationKind.DEADLINE, math.nan, math.nan)
            return self._fault_cycle(FaultKind.DEADLINE, (v,), now, snap, label)

        # --- the motion source
        q_last = self._q_last
        if q_last is None:  # first cycle: start from the measured joints (the supervisor seeds from them)
            if not math.isfinite(snap.received):
                v = Violation(
                    ViolationKind.STALE_STATE, math.inf, math.nan, None, "no arm state received yet"
                )
                return self._fault_cycle(FaultKind.SAFETY, (v,), now, snap, label)
            q_last = np.array(snap.q_measured, dtype=np.float64)
            self._q_last = q_last
        if active is None and self._queue:
            with self._lock:
                factory = self._queue.popleft() if self._queue else None
            if factory is not None:
                active = factory(q_last)
                self._active = active
                label = active.label
                self.supervisor.set_phase(label)
        q_meas = snap.q_measured if math.isfinite(snap.received) else None
        if active is not None:
            step = active.step(q_last, q_meas)
            q_next = step.q_next
        else:
            step = None
            q_next = q_last  # idle: hold the last setpoint (RUNNING, checked like any other)

        verdict = self.supervisor.check(q_next, now, snap)
        if not verdict.ok:  # an e-stop latched since the check above is found by the supervisor: same kind
            estop = any(v.kind is ViolationKind.ESTOP for v in verdict.violations)
            kind = FaultKind.ESTOP if estop else FaultKind.SAFETY
            return self._fault_cycle(kind, verdict.violations, now, snap, label)
        q_sent = verdict.q
        assert q_sent is not None
        try:
            self.arm.send_joint_position(q_sent)
        except Exception:
            # it never went out: the stop that follows (the cycle's exception handler) continues from what the
            # arm was last sent, not from this setpoint (which would put two steps before the stop's first row)
            self.supervisor.withdraw(q_sent)
            raise
        self._q_last = q_sent
        self._sent += 1
        self._sent_cycle = self._cycle_index

        # --- cautery: only the cut may ask, only the interlock decides; off the moment anything fails
        if step is not None and step.energize and active is not None and active.cut_phase:
            self._cautery_cycle(now, step, q_sent, q_meas, verdict)
        elif self._cautery_on:
            self._cautery_off(now)

        if step is not None and step.finished:
            if self._cautery_on:
                self._cautery_off(now)
            self._active = None
            with self._lock:
                if not self._queue:
                    self._done.set()
        return label, q_sent, snap

    def _cautery_cycle(
        self,
        now: float,
        step: MotionStep,
        q_sent: FloatArray,
        q_meas: FloatArray | None,
        verdict: Verdict,
    ) -> None:
        held = read_operator_enable(self._operator_enable)
        il = self.interlock
        il.set_operator_enable(held, now)
        target = step.target
        if target is None or q_meas is None:
            distance = math.nan  # unknown → denied
        else:
            tip_cmd = self.supervisor.last_tip if self._reuse_tip else None  # the tip of q_sent, just checked
            d_cmd = self._tip_distance(q_sent, target) if tip_cmd is None else _distance(tip_cmd, target)
            distance = max(self._tip_distance(q_meas, target), d_cmd)
        decision = il.evaluate(now, True, distance, self.estop.is_triggered, verdict.cautery_allowed)
        if decision.allowed:
            self.cautery.enable(CauteryMode.CUT)
            if not self._cautery_on:
                self._cautery_on = True
                self._on_since = now
        elif self._cautery_on:
            self._cautery_off(now)

    def _tip_distance(self, q: FloatArray, target: FloatArray) -> float:
        pin.framesForwardKinematics(self._model, self._data, q)
        return _distance(self._data.oMf[self._tcp].translation, target)

    def _cautery_off(self, now: float) -> None:
        """Request the output off (``disable`` never raises) and close the on-time interval."""
        self.cautery.disable()
        if self._cautery_on:
            self._on_time += max(now - self._on_since, 0.0)
            self._cautery_on = False

    # ----------------------------------------------------------------------------------- fault path
    def _fault_cycle(
        self, kind: FaultKind, violations: tuple[Violation, ...], now: float, snap: ArmSnapshot, label: str
    ) -> tuple[str, FloatArray | None, ArmSnapshot]:
        """Cautery off FIRST, then latch the supervisor, plan the stop once and send its first row."""
        self._cautery_off(now)
        sup = self.supervisor
        if sup.mode is _RUNNING:
            for v in violations[:1]:
                sup.trip(v, now)
        if self._fault is None:
            self._fault = LoopFault(kind, violations, now, self._cycle_index, label, fault_message(kind, violations))
        with self._lock:
            self._queue.clear()
            self._done.clear()  # busy until the stop has settled in HOLD (even if a chain just completed)
        self._active = None
        self._plan_stop(now)
        if self._sent_cycle == self._cycle_index:
            # this cycle's setpoint already went out (the fault came after the send, e.g. in the cautery
            # logic): the stop's first row is the NEXT cycle's setpoint, never a second one in this cycle
            return ("stop" if sup.mode is _STOPPING else "hold"), None, snap
        if sup.mode is _STOPPING:
            return "stop", self._stopping_cycle(now, snap), snap
        return "hold", self._hold_cycle(now, snap), snap

    def _plan_stop(self, now: float) -> None:
        sup = self.supervisor
        self._stop_rows = None
        self._stop_k = 0
        self._stop_planned = True
        if sup.mode is not _STOPPING:
            return
        start = sup.stop_start()
        if start is None:
            sup.enter_hold()
            return
        t0 = time.perf_counter()
        try:
            traj = plan_joint_stop(start.q, start.qd, start.qdd, sup.limits.joints, self.dt)
        except StopPlanningError:
            sup.enter_hold()
            return
        cost = time.perf_counter() - t0
        self._stop_rows = traj.positions
        self._stop = StopRecord(
            q_start=np.array(start.q),
            qd_start=np.array(start.qd),
            qdd_start=np.array(start.qdd),
            planned_distance=np.array(traj.stopping_distance),
            duration=traj.duration,
            rows=int(traj.positions.shape[0]),
            plan_cost=cost,
            time=now,
        )

    def _stopping_cycle(self, now: float, snap: ArmSnapshot) -> FloatArray | None:
        rows = self._stop_rows
        sup = self.supervisor
        if rows is None and not self._stop_planned:
            # tripped from outside the loop (``SetpointSupervisor.trip`` from another thread): the fault path
            # runs here, once — cautery off, the fault kept, the jerk-limited stop planned and its first row
            # sent; holding at the last setpoint straight away would be a velocity step
            v = next((e.violation for e in reversed(sup.events()) if e.action is SafetyAction.STOP), None) or Violation(
                ViolationKind.INVALID_INPUT, math.nan, math.nan, None, "the supervisor was tripped outside the loop"
            )
            label = self._active.label if self._active is not None else ""
            kind = FaultKind.ESTOP if v.kind is ViolationKind.ESTOP else FaultKind.SAFETY
            _, q_sent, _ = self._fault_cycle(kind, (v,), now, snap, label)
            return q_sent
        if rows is None:
            sup.enter_hold()
            return self._hold_cycle(now, snap)
        k = min(self._stop_k, rows.shape[0] - 1)
        self._stop_k += 1
        verdict = sup.check(rows[k], now, snap)
        q_sent = None
        if verdict.ok and verdict.q is not None:
            q_sent = verdict.q
            self.arm.send_joint_position(q_sent)
            self._q_last = q_sent
            self._sent += 1
            self._sent_cycle = self._cycle_index
        if sup.mode is _HOLD:
            self._enter_hold(now)
        return q_sent

    def _enter_hold(self, now: float) -> None:
        # The settle clock starts once, when HOLD is entered — also when no hold position is known (an
        # abort before the first setpoint: nothing was ever commanded, nothing is sent, and the stop has
        # settled after ``hold_settle`` like any other).
        if math.isnan(self._hold_since):
            self._hold_since = now
        if self._hold_q is None:
            self._hold_q = self.supervisor.hold_position

    def _hold_cycle(self, now: float, snap: ArmSnapshot) -> FloatArray | None:
        self._enter_hold(now)
        if self._cautery_on:
            self._cautery_off(now)
        hold = self._hold_q
        q_sent = None
        if hold is not None:
            verdict = self.supervisor.check(hold, now, snap)
            if verdict.ok and verdict.q is not None:
                q_sent = verdict.q
                self.arm.send_joint_position(q_sent)
                self._q_last = q_sent
                self._sent += 1
                self._sent_cycle = self._cycle_index
        if not self._done.is_set() and now - self._hold_since >= self.settings.hold_settle:
            self._done.set()
        return q_sent

    # ---------------------------------------------------------------------------------------- reset
    def _take_reset(self, snap: ArmSnapshot) -> None:
        with self._lock:
            ack = self._reset_request
            self._reset_request = None
        if ack is None:
            return
        try:
            if math.isfinite(snap.received):
                self._refuse_reset_away_from_hold(snap.q_measured)
            self._do_reset(ack)
            seed = self.supervisor.last_accepted  # the hold position the supervisor restarts from, if known
            if seed is not None:
                self._q_last = seed
            elif math.isfinite(snap.received):
                self._q_last = np.array(snap.q_measured, dtype=np.float64)
        except BaseException as e:  # reported to the caller of reset()
            self._reset_error = e
        finally:
            self._reset_done.set()

    def _refuse_reset_away_from_hold(self, q_measured: FloatArray) -> None:
        """``ExecutorError`` (nothing reset) when the measured joints [rad], shape (n,), are farther from the hold
        position — the arm's last command, where the reset restarts — than the tracking bound: the first setpoint
        after it would fault at once, and every reset again."""
        hold = self.supervisor.hold_position
        if hold is None or self.supervisor.mode is not _HOLD:
            return
        v = check_tracking(hold, np.asarray(q_measured, dtype=np.float64), self.supervisor.limits.max_tracking_error)
        if v is not None:  # the very check the first setpoint after the reset would fail
            raise ExecutorError(
                f"reset refused: joint {v.index} is measured {abs(v.value):.6g} rad from the hold position (the "
                f"arm's last command), bound {v.bound:.6g} rad (safety.max_tracking_error): the arm is not where "
                f"it was held — nothing was reset; open a new motion once it is at rest ({v.message})"
            )

    def _do_reset(self, ack: str) -> None:
        self.supervisor.reset(ack)
        self._deadlines.reset()
        with self._lock:
            self._fault = None
            self._abort_reason = None
            self._queue.clear()
        self._active = None
        self._stop_rows = None
        self._stop_k = 0
        self._stop_planned = False
        self._stop = None
        self._hold_q = None
        self._hold_since = math.nan
        self._done.set()
