"""Mock KUKA LBR Med: a zenoh node speaking exactly lbr_fri_ros2_stack's wire, simulating the arm at 1 kHz.

Wire (see ``hardware.wire_keys``): subscribes ``<ns>/command/joint_position`` (``LBRJointPositionCommand``)
and ``<prefix>/sim/control`` (``SimControl``); publishes ``<ns>/state`` (``LBRState``), ``<ns>/joint_states``
(``sensor_msgs/JointState``, names A1..A7) every cycle, and ``<prefix>/sim/events`` (``SimEvent``).

Behaviour (:class:`MockKukaCore`, pure and clocked by its caller):

* **Session states, FRI-like.** Starts in MONITORING_READY; after ``startup_delay`` goes to COMMANDING_WAIT
  and ``commanding_wait`` later to COMMANDING_ACTIVE (not with ``commanding=False``: then only a REARM
  starts it).
  Connection quality EXCELLENT (POOR during a simulated fault, FAIR after DEGRADE_LINK). Commands are only accepted in
  COMMANDING_ACTIVE; in every other state they are ignored (counted).
* **Tracking.** Each joint follows the last accepted command as a first-order lag (``tracking_tau``),
  rate-limited so that it never exceeds its data-sheet velocity limit.
* **Command guard** (as lbr_fri_ros2's ``CommandGuard`` ends the connection on a bad command): a command that
  is non-finite, outside the hardware position limits, or whose step from the previous accepted command
  (the hold position for the first one) exceeds ``v_max · (dt · (1 + velocity_tolerance) + jump_tolerance_s)``
  — ``dt`` between the two commands' arrival times — is REJECTED: the arm holds where it is, the session drops
  to MONITORING_READY and a ``command_rejected`` event names the joint, the value and the bound.
* **Watchdog.** In COMMANDING_ACTIVE, once a command has arrived, no command for ``command_timeout`` → hold,
  MONITORING_READY, ``watchdog`` event.
* Back to commanding only through ``SimControl`` REARM. HOME puts the arm at its home joints (holding);
  FAULT simulates a robot-side fault (IDLE, POOR); DEGRADE_LINK reports FAIR with the session unchanged.

The node (:class:`MockKuka`) copies incoming payloads and their arrival times into queues from the zenoh
callbacks and does all decoding, simulation and publishing in its own loop thread, paced by
:class:`~hardware.loop_pacer.LoopPacer`. :func:`run_mock_kuka` is the process: session, KUKA, optional mock
ESU, clean shutdown on SIGINT/SIGTERM.
"""

from __future__ import annotations

import dataclasses
import gc
import logging
import math
import os
import queue
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import FrameType
from typing import Any

import numpy as np
import numpy.typing as npt
import zenoh

from hardware.arm import N_JOINTS, ConnectionQuality, SessionState
from hardware.errors import HardwareError
from hardware.lbr_codec import encode_lbr_state
from hardware.loop_pacer import LoopPacer, PacerStats
from hardware.robot_description import JOINT_NAMES, robot_spec
from hardware.ros_messages import MsgType, decode
from hardware.wire_keys import ProjectTopic, WireKeys
from hardware.zenoh_link import ZenohLink
from hardware.zenoh_session import ZenohEndpoints, open_session
from sim_mock.errors import SimError
from sim_mock.event_publisher import SimEventPublisher, declare_sim_event_publisher
from sim_mock.joint_state_encoder import JointStateEncoder
from sim_mock.mock_esu import MockEsu, MockEsuConfig
from sim_mock.mock_kuka_ranges import MOCK_KUKA_RANGES
from sim_mock.sim_wire import SimControlAction, SimEventKind, SimEventRecord
from sim_mock.value_checks import real_in

_log = logging.getLogger(__name__)

__all__ = [
    "DEFAULT_HOME",
    "MockKukaConfig",
    "MockKukaCore",
    "MockKuka",
    "MockKukaReport",
    "run_mock_kuka",
]

DEFAULT_HOME: tuple[float, ...] = (0.0, 0.7034, 0.0, -1.7907, 0.0, 0.6475, 0.0)
"""[rad] the built-in sim cell's ``robot.home_joints`` (runtime/cells/sim.yaml); the CLI passes the cell's."""

# Values of the remaining LBRState fields, as enumerated by KUKA's FRI client SDK (lbr-stack/fri):
_SAFETY_NORMAL_OPERATION = 0  # ESafetyState
_OPERATION_MODE_T1 = 0  # EOperationMode TEST_MODE_1
_DRIVE_ACTIVE = 2  # EDriveState: OFF 0, TRANSITIONING 1, ACTIVE 2
_CLIENT_COMMAND_POSITION = 1  # EClientCommandMode: NO_COMMAND_MODE 0, POSITION 1
_OVERLAY_JOINT = 1  # EOverlayType: NO_OVERLAY 0, JOINT 1, CARTESIAN 2
_CONTROL_POSITION = 0  # EControlMode: POSITION_CONTROL_MODE 0
_NO_EFFORT = np.zeros(N_JOINTS)


@dataclass(frozen=True)
class MockKukaConfig:
    """Parameters of the mock KUKA.

    Attributes:
        model: ``"med7"`` or ``"med14"`` (limits from ``hardware.robot_description``).
        namespace: robot namespace of the driver's keys.
        prefix: prefix of the project keys (sim control/events); None = the namespace.
        home: start and HOME joint positions [rad], 7 values within the position limits.
        rate_hz: simulation and state rate [Hz], in [100, 1000] (FRI send periods 1-10 ms);
            ``LBRState.sample_time`` = 1 / rate_hz.
        command_timeout: watchdog [s], in [0.005, 10].
        startup_delay: MONITORING_READY time before commanding starts (and after a REARM) [s], in [0, 10].
        commanding_wait: COMMANDING_WAIT time before COMMANDING_ACTIVE [s], in [0, 1].
        commanding: start commanding by itself after ``startup_delay`` (False: wait for a REARM).
        tracking_tau: time constant of the joint tracking lag [s], in [1e-4, 1].
        jump_tolerance_s: absolute time allowance of the velocity guard [s], in [0, 0.1].
        velocity_tolerance: relative allowance of the velocity guard [-], in [0, 1].
        spin_s: the loop pacer's spin time before each deadline [s].
    """

    model: str = "med7"
    namespace: str = "lbr"
    prefix: str | None = None
    home: tuple[float, ...] = DEFAULT_HOME
    rate_hz: float = 1000.0
    command_timeout: float = 0.1
    startup_delay: float = 0.3
    commanding_wait: float = 0.05
    commanding: bool = True
    tracking_tau: float = 0.01
    jump_tolerance_s: float = 0.003
    velocity_tolerance: float = 0.1
    spin_s: float = 0.0

    def __post_init__(self) -> None:
        try:
            spec = robot_spec(self.model)
        except HardwareError as e:
            raise SimError(str(e)) from e
        try:
            keys = WireKeys(self.namespace, self.prefix)
        except HardwareError as e:
            raise SimError(str(e)) from e
        object.__setattr__(self, "prefix", keys.prefix)
        try:
            home = tuple(float(x) for x in self.home)
        except Exception:  # not iterable, or not numbers
            home = ()
        if len(home) != N_JOINTS or not all(math.isfinite(x) for x in home):
            raise SimError(f"home must be 7 finite joint positions [rad], got {self.home!r}")
        for i, (x, lim) in enumerate(zip(home, spec.q_max, strict=True)):
            if abs(x) > lim:
                raise SimError(f"home {JOINT_NAMES[i]} = {x:.4f} rad outside [{-lim:.4f}, {lim:.4f}] rad")
        object.__setattr__(self, "home", home)
        ranges = {
            **MOCK_KUKA_RANGES,
            "startup_delay": (0.0, 10.0),
            "commanding_wait": (0.0, 1.0),
            "tracking_tau": (1e-4, 1.0),
            "jump_tolerance_s": (0.0, 0.1),
            "velocity_tolerance": (0.0, 1.0),
            "spin_s": (0.0, 0.01),
        }
        for name, (lo, hi) in ranges.items():
            object.__setattr__(self, name, real_in(f"mock KUKA {name}", getattr(self, name), lo, hi))
        if not isinstance(self.commanding, bool):
            raise SimError(f"mock KUKA commanding must be a bool, got {self.commanding!r}")
        if self.spin_s > 1.0 / self.rate_hz:
            raise SimError(f"spin_s {self.spin_s} s exceeds the period {1.0 / self.rate_hz} s")

    @property
    def keys(self) -> WireKeys:
        return WireKeys(self.namespace, self.prefix)


class MockKukaCore:
    """The mock arm's simulation, session state machine, command guard and watchdog (no I/O).

    Time is passed in by the caller [s, any monotonic clock]; ``t0`` is the start time.
    """

    def __init__(self, config: MockKukaConfig, t0: float) -> None:
        self.config = config
        spec = robot_spec(config.model)
        self.q_lower, self.q_upper = spec.q_limits
        self.v_max = np.asarray(spec.v_max, dtype=np.float64)
        self.home = np.asarray(config.home, dtype=np.float64)
        self.sample_time = 1.0 / config.rate_hz
        self.q = self.home.copy()
        self.qd = np.zeros(N_JOINTS)
        self.q_cmd = self.home.copy()
        self.session = SessionState.MONITORING_READY
        self.quality = ConnectionQuality.EXCELLENT
        self._t = t0
        self._armed = config.commanding
        self._ready_since = t0
        self._wait_since = t0
        self._last_cmd_arrival: float | None = None
        self.accepted = 0
        self.rejected = 0
        self.ignored = 0

    # -- session ---------------------------------------------------------------------------------------
    def _set_session(self, new_state: SessionState, why: str, events: list[SimEventRecord]) -> None:
        if new_state == self.session:
            return
        old = self.session
        self.session = new_state
        events.append(
            SimEventRecord(
                SimEventKind.SESSION_STATE, f"{old.name} -> {new_state.name}: {why}", float(new_state)
            )
        )

    def _hold_and_stop(self, t: float, why: str, events: list[SimEventRecord]) -> None:
        """Freeze at the measured position, end commanding."""
        self.q_cmd = self.q.copy()
        self._armed = False
        self._last_cmd_arrival = None
        self._ready_since = t
        self._set_session(SessionState.MONITORING_READY, why, events)

    # -- inputs ----------------------------------------------------------------------------------------
    def command(self, t_arrival: float, q: npt.ArrayLike) -> list[SimEventRecord]:
        """Apply one joint position command [rad], shape (7,), that arrived at ``t_arrival`` [s]."""
        events: list[SimEventRecord] = []
        if self.session != SessionState.COMMANDING_ACTIVE:
            self.ignored += 1
            return events
        qa = np.asarray(q, dtype=np.float64).reshape(-1)
        problem = self._guard(t_arrival, qa)
        if problem is not None:
            detail, value = problem
            self.rejected += 1
            events.append(SimEventRecord(SimEventKind.COMMAND_REJECTED, detail, value))
            self._hold_and_stop(t_arrival, "command rejected", events)
            return events
        self.q_cmd = qa.copy()
        self._last_cmd_arrival = t_arrival
        self.accepted += 1
        return events

    def _guard(self, t_arrival: float, qa: npt.NDArray[np.float64]) -> tuple[str, float] | None:
        """(detail, value) of the first violated check, or None when the command is acceptable."""
        if qa.shape != (N_JOINTS,):
            return f"command has {qa.size} joint values, expected 7", float(qa.size)
        for i in range(N_JOINTS):
            if not math.isfinite(qa[i]):
                return f"{JOINT_NAMES[i]}: non-finite command {qa[i]}", float(i)
        for i in range(N_JOINTS):
            lo, hi = self.q_lower[i], self.q_upper[i]
            if not lo <= qa[i] <= hi:
                return (
                    f"{JOINT_NAMES[i]}: command {qa[i]:.4f} rad outside position limits "
                    f"[{lo:.4f}, {hi:.4f}] rad",
                    float(qa[i]),
                )
        dt = 0.0 if self._last_cmd_arrival is None else max(t_arrival - self._last_cmd_arrival, 0.0)
        c = self.config
        allowed_time = dt * (1.0 + c.velocity_tolerance) + c.jump_tolerance_s
        step = np.abs(qa - self.q_cmd)
        for i in range(N_JOINTS):
            allowed = self.v_max[i] * allowed_time
            if step[i] > allowed:
                implied = step[i] / dt if dt > 0 else math.inf
                return (
                    f"{JOINT_NAMES[i]}: step {step[i]:.4f} rad in {dt:.4f} s implies {implied:.3f} rad/s, "
                    f"above the velocity limit {self.v_max[i]:.3f} rad/s (allowed step {allowed:.4f} rad "
                    f"with tolerance)",
                    float(step[i]),
                )
        return None

    def control(self, t: float, action: SimControlAction | str) -> list[SimEventRecord]:
        """Apply a ``SimControl`` action at time ``t`` [s]."""
        events: list[SimEventRecord] = []
        try:
            a = SimControlAction(action)
        except ValueError:
            events.append(
                SimEventRecord(
                    SimEventKind.CONTROL_REFUSED,
                    f"unknown sim control action {action!r}; valid: {[x.value for x in SimControlAction]}",
                )
            )
            return events
        if a == SimControlAction.REARM:
            self.quality = ConnectionQuality.EXCELLENT
            self._armed = True
            self._last_cmd_arrival = None
            self._ready_since = t
            self.q_cmd = self.q.copy()
            self._set_session(SessionState.MONITORING_READY, "rearm", events)
            events.append(
                SimEventRecord(SimEventKind.REARMED, "commanding restarts after the start-up delay")
            )
        elif a == SimControlAction.HOME:
            self.q = self.home.copy()
            self.qd[:] = 0.0
            self._hold_and_stop(t, "home", events)
            events.append(
                SimEventRecord(SimEventKind.HOMED, "arm placed at its home joints; rearm to command")
            )
        elif a == SimControlAction.DEGRADE_LINK:
            self.quality = ConnectionQuality.FAIR
            events.append(
                SimEventRecord(SimEventKind.LINK_DEGRADED, "connection quality FAIR; the session is unchanged")
            )
        else:
            self.q_cmd = self.q.copy()
            self._armed = False
            self._last_cmd_arrival = None
            self.quality = ConnectionQuality.POOR
            self._set_session(SessionState.IDLE, "simulated fault", events)
            events.append(SimEventRecord(SimEventKind.FAULT, "simulated robot-side fault; rearm to recover"))
        return events

    # -- time ------------------------------------------------------------------------------------------
    def step(self, t: float) -> list[SimEventRecord]:
        """Advance the simulation to time ``t`` [s]: session transitions, watchdog, tracking."""
        events: list[SimEventRecord] = []
        c = self.config
        if self.session == SessionState.MONITORING_READY and self._armed:
            if t - self._ready_since >= c.startup_delay:
                self._wait_since = t
                self._set_session(SessionState.COMMANDING_WAIT, "start-up delay over", events)
        if self.session == SessionState.COMMANDING_WAIT and t - self._wait_since >= c.commanding_wait:
            self.q_cmd = self.q.copy()
            self._last_cmd_arrival = None
            self._set_session(SessionState.COMMANDING_ACTIVE, "ready for commands", events)
        if (
            self.session == SessionState.COMMANDING_ACTIVE
            and self._last_cmd_arrival is not None
            and t - self._last_cmd_arrival > c.command_timeout
        ):
            silence = t - self._last_cmd_arrival
            events.append(
                SimEventRecord(
                    SimEventKind.WATCHDOG,
                    f"no command for {silence:.3f} s (timeout {c.command_timeout:.3f} s): holding",
                    silence,
                )
            )
            self._hold_and_stop(t, "command watchdog", events)
        dt = min(max(t - self._t, 0.0), 5.0 * self.sample_time)
        self._t = t
        if dt > 0.0:
            alpha = 1.0 - math.exp(-dt / c.tracking_tau)
            limit = self.v_max * dt
            dq = np.clip((self.q_cmd - self.q) * alpha, -limit, limit)
            self.q = np.clip(self.q + dq, self.q_lower, self.q_upper)
            self.qd = dq / dt
        return events

    @property
    def tracking_performance(self) -> float:
        return 1.0 if self.session == SessionState.COMMANDING_ACTIVE else 0.0


@dataclass(frozen=True)
class MockKukaReport:
    """What a mock KUKA run did.

    Attributes:
        pacer: loop timing statistics (None when no cycle ran).
        accepted, rejected, ignored: command counts.
        decode_errors: payloads that were not valid messages.
        duration: wall time of the run [s].
    """

    pacer: PacerStats | None
    accepted: int
    rejected: int
    ignored: int
    decode_errors: int
    duration: float


@dataclass
class _Inbox:
    commands: queue.SimpleQueue[tuple[float, bytes]] = field(default_factory=queue.SimpleQueue)
    controls: queue.SimpleQueue[tuple[float, bytes]] = field(default_factory=queue.SimpleQueue)


class MockKuka:
    """The mock KUKA zenoh node on an open session (the caller owns and closes the session).

    Args:
        session: open zenoh session.
        config: :class:`MockKukaConfig`.
        clock: monotonic time source [s] (arrival stamps, simulation, pacing).
    """

    def __init__(
        self, session: zenoh.Session, config: MockKukaConfig, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.session = session
        self.config = config
        self.keys = config.keys
        self._clock = clock
        self.core = MockKukaCore(config, clock())
        self.pacer = LoopPacer(config.rate_hz, spin_s=config.spin_s, clock=clock)
        self._inbox = _Inbox()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._link = ZenohLink("mock KUKA", None, session)
        self._state_pub: zenoh.Publisher | None = None
        self._joints_pub: zenoh.Publisher | None = None
        self._events: SimEventPublisher | None = None
        self._joint_states = JointStateEncoder(JOINT_NAMES)
        self.decode_errors = 0
        self.error: BaseException | None = None

    # -- callbacks: copy out, nothing else -------------------------------------------------------------
    def _on_command(self, sample: zenoh.Sample) -> None:
        self._inbox.commands.put((self._clock(), sample.payload.to_bytes()))

    def _on_control(self, sample: zenoh.Sample) -> None:
        self._inbox.controls.put((self._clock(), sample.payload.to_bytes()))

    # -- lifecycle -------------------------------------------------------------------------------------
    def start(self) -> None:
        """Declare publishers and subscribers and start the loop thread."""
        if self._thread is not None:
            return
        link = self._link
        try:
            drop = zenoh.CongestionControl.DROP
            self._state_pub = link.declare_publisher(
                self.keys.state, congestion_control=drop, express=True, priority=zenoh.Priority.REAL_TIME
            )
            self._joints_pub = link.declare_publisher(self.keys.joint_states, congestion_control=drop, express=True)
            events_pub = declare_sim_event_publisher(link, self.keys.project(ProjectTopic.SIM_EVENTS))
            link.declare_subscriber(self.keys.command, self._on_command)
            link.declare_subscriber(self.keys.project(ProjectTopic.SIM_CONTROL), self._on_control)
        except HardwareError as e:
            self._undeclare()
            raise SimError(f"mock KUKA: declaring its keys failed: {e}") from e
        self._events = SimEventPublisher(events_pub, "mock-kuka-events")  # the loop never waits for a put
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="mock-kuka", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the loop, publish a last IDLE state, undeclare. Never raises."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._thread = None
        try:
            self.core.session = SessionState.IDLE
            self._publish_state(time.time())
        except Exception:  # noqa: S110 - best effort on shutdown
            pass
        self._undeclare()

    def _undeclare(self) -> None:
        events, self._events = self._events, None
        if events is not None:
            events.close_and_report("mock KUKA")  # what the loop queued goes out first
        self._link.release()  # the session is adopted: only the entities go
        self._state_pub = self._joints_pub = None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def report(self, duration: float) -> MockKukaReport:
        stats = self.pacer.stats() if self.pacer.cycles else None
        c = self.core
        return MockKukaReport(stats, c.accepted, c.rejected, c.ignored, self.decode_errors, duration)

    # -- loop ------------------------------------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._publish_state(time.time())  # first state at once (also warms up the CDR code paths)
            self.pacer.start()
            while not self._stop.is_set():
                self.pacer.wait()
                self._cycle()
        except BaseException as e:  # a crashed mock must be visible: keep it for the runner
            self.error = e
            self._stop.set()

    def _cycle(self) -> None:
        events: list[SimEventRecord] = []
        core = self.core
        while True:
            try:
                t_ctl, raw = self._inbox.controls.get_nowait()
            except queue.Empty:
                break
            try:
                msg = decode(MsgType.SIM_CONTROL, raw)
            except HardwareError as e:
                self.decode_errors += 1
                events.append(SimEventRecord(SimEventKind.CONTROL_REFUSED, str(e)))
                continue
            events += core.control(t_ctl, str(msg.action))
        while True:
            try:
                t_arr, raw = self._inbox.commands.get_nowait()
            except queue.Empty:
                break
            try:
                cmd = decode(MsgType.LBR_JOINT_POSITION_COMMAND, raw)
            except HardwareError as e:
                self.decode_errors += 1
                if core.session == SessionState.COMMANDING_ACTIVE:
                    events.append(SimEventRecord(SimEventKind.COMMAND_REJECTED, f"undecodable command: {e}"))
                    core._hold_and_stop(t_arr, "undecodable command", events)
                continue
            events += core.command(t_arr, cmd.joint_position)
        events += core.step(self._clock())
        wall = time.time()
        self._publish_state(wall)
        sender = self._events  # read once: stop() may clear it meanwhile
        if events and sender is not None:
            sender.publish(wall, events)

    def _publish_state(self, wall: float) -> None:
        core = self.core
        state_pub, joints_pub = self._state_pub, self._joints_pub
        if state_pub is None or joints_pub is None:
            return
        sec = math.floor(wall)
        # the fixed-layout encoders (byte-identical to the generic ones, tested): the generic new + encode of
        # these two messages took most of the mock's CPU, which it shares with the runtime on a laptop
        state_pub.put(
            encode_lbr_state(
                sample_time=core.sample_time,
                modes=(
                    int(core.session),
                    int(core.quality),
                    _SAFETY_NORMAL_OPERATION,
                    _OPERATION_MODE_T1,
                    _DRIVE_ACTIVE,
                    _CLIENT_COMMAND_POSITION,
                    _OVERLAY_JOINT,
                    _CONTROL_POSITION,
                ),
                sec=sec,
                nanosec=min(int((wall - sec) * 1e9), 999_999_999),
                measured=core.q,
                ipo=core.q_cmd,
                tracking=core.tracking_performance,
            )
        )
        joints_pub.put(self._joint_states.encode(wall, core.q, core.qd, _NO_EFFORT))


def run_mock_kuka(
    config: MockKukaConfig,
    endpoints: ZenohEndpoints,
    esu: bool = True,
    duration_s: float = 0.0,
    stop_event: threading.Event | None = None,
    on_ready: Callable[[], None] | None = None,
    parent_pid: int | None = None,
    esu_command_timeout: float | None = None,
) -> MockKukaReport:
    """Run the mock KUKA process: open the session, start the node (and the mock ESU), wait, shut down.

    Args:
        config: the mock's parameters.
        endpoints: zenoh session of the mock (it listens; the runtime connects).
        esu: also run the mock electrosurgical unit on the same session.
        esu_command_timeout: the unit's watchdog [s] (None: :class:`~sim_mock.mock_esu.MockEsuConfig`'s).
        duration_s: stop after this long [s]; 0 = until SIGINT/SIGTERM or ``stop_event``.
        stop_event: set it to stop (from another thread).
        on_ready: called once everything is declared and running.
        parent_pid: stop when this process is no longer the parent (it died: a runtime that spawned its mock
            in a session of its own, so that the terminal's Ctrl-C reaches the runtime and not the arm, must
            not leave the mock running after a kill -9); None = run on.

    SIGINT and SIGTERM stop the run cleanly when called from the main thread. Raises ``SimError`` when the
    loop thread crashed.
    """
    if not (math.isfinite(duration_s) and duration_s >= 0.0):
        raise SimError(f"duration must be finite and >= 0 s (0 = forever), got {duration_s}")
    if parent_pid is not None and (isinstance(parent_pid, bool) or not isinstance(parent_pid, int) or parent_pid < 1):
        raise SimError(f"parent_pid must be a process id (int >= 1) or None, got {parent_pid!r}")
    stop = stop_event if stop_event is not None else threading.Event()
    previous: dict[signal.Signals, Any] = {}
    if threading.current_thread() is threading.main_thread():

        def _handler(signum: int, frame: FrameType | None) -> None:
            stop.set()

        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, _handler)
    try:
        session = open_session(endpoints)
    except HardwareError as e:
        for sig, h in previous.items():
            signal.signal(sig, h)
        raise SimError(f"mock KUKA cannot open its zenoh session: {e}") from e
    kuka = MockKuka(session, config)
    unit: MockEsu | None = None
    t_start = time.monotonic()
    try:
        kuka.start()
        if esu:
            esu_config = MockEsuConfig(model=config.model, namespace=config.namespace, prefix=config.prefix)
            if esu_command_timeout is not None:
                esu_config = dataclasses.replace(esu_config, command_timeout=esu_command_timeout)
            unit = MockEsu(session, esu_config)
            unit.start()
        gc.freeze()  # start-up objects out of the collector's way: shorter pauses in the 1 kHz loop
        if on_ready is not None:
            on_ready()
        deadline = t_start + duration_s if duration_s > 0 else math.inf
        while not stop.is_set() and kuka.running and (unit is None or unit.running):
            stop.wait(min(0.05, max(deadline - time.monotonic(), 0.0)))
            if time.monotonic() >= deadline:
                break
            if parent_pid is not None and os.getppid() != parent_pid:
                _log.warning("mock KUKA: parent process %d is gone: stopping", parent_pid)
                break
    finally:
        if unit is not None:
            unit.stop()
        kuka.stop()
        try:
            session.close()  # type: ignore[no-untyped-call]
        except Exception:  # noqa: S110
            pass
        for sig, h in previous.items():
            signal.signal(sig, h)
    for name, err in (("mock KUKA", kuka.error), ("mock ESU", unit.error if unit else None)):
        if err is not None:
            raise SimError(f"{name} loop crashed: {type(err).__name__}: {err}") from err
    return kuka.report(time.monotonic() - t_start)
