"""Mock electrosurgical unit (ESU): serves the cautery wire and decides, with the cut physics, when a cut
happens.

Wire: subscribes ``<prefix>/cautery/command`` (``CauteryCommand``), ``<prefix>/sim/truth`` (``SimTruth``),
``<prefix>/sim/control`` (``SimControl``) and ``<ns>/state`` (``LBRState``); publishes
``<prefix>/cautery/status`` (``CauteryStatus``, at ``status_rate_hz`` and at once on every change) and
``<prefix>/sim/events``.

Behaviour (:class:`EsuCore`, pure):

* Output on while the latest command says ``enable`` with mode ``cut``/``coag``; off otherwise.
* Watchdog: output on and no command for ``command_timeout`` (0.25 s: the runtime's cautery lease, so a runtime
  that dies while energising leaves the output on no longer than a stalled one would) → off, latched with the fault
  ``"watchdog: ..."`` until a disable command (or a REARM) arrives; enable commands are refused meanwhile.
* ``SimControl`` FAULT → off with fault ``"simulated fault"`` until REARM.
* Cut: with a ``SimTruth`` received, the tip (forward kinematics of the measured joints with the truth's
  flange→tcp, via ``hardware.kinematics.RobotKinematics``) feeds a :class:`~sim_mock.cut_physics.CutTracker`
  with the truth's radius and dwell; once it registers, one ``cut_registered`` event is published. When the
  output goes off after an energised burst that did not cut, one ``cut_missed`` event says why (time within
  the radius against the dwell, closest distance, longest gap between tip samples).

Sim events are queued by the loop and published in order from their own thread with ``BLOCK`` congestion
control (:mod:`sim_mock.event_publisher`): never dropped at the sender, never waited for by the loop.

Runs in the mock KUKA's process, on its session (``cautery sim kuka``; ``--no-esu`` skips it).
"""

from __future__ import annotations

import math
import queue
import threading
import time
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import zenoh

from hardware.cautery import CauteryMode, CauteryState
from hardware.cautery_codec import encode_cautery_status
from hardware.errors import HardwareError
from hardware.kinematics import RobotKinematics
from hardware.loop_pacer import LoopPacer
from hardware.ros_messages import MsgType, decode
from hardware.wire_keys import ProjectTopic, WireKeys
from hardware.zenoh_link import ZenohLink
from sim_mock.cut_physics import CutState, CutTracker, DwellMode
from sim_mock.errors import SimError
from sim_mock.event_publisher import SimEventPublisher, declare_sim_event_publisher
from sim_mock.mock_kuka_ranges import MOCK_ESU_COMMAND_TIMEOUT, MOCK_ESU_RANGES
from sim_mock.sim_wire import SimControlAction, SimEventKind, SimEventRecord
from sim_mock.value_checks import real_in

__all__ = ["MockEsuConfig", "EsuCore", "MockEsu", "pose_to_matrix"]

_SIM_FAULT = "simulated fault"


@dataclass(frozen=True)
class MockEsuConfig:
    """Parameters of the mock ESU.

    Attributes:
        model: arm model for the tip kinematics.
        namespace: robot namespace (state key); prefix: project keys (None = namespace).
        rate_hz: loop rate [Hz], in [10, 500].
        status_rate_hz: periodic status rate [Hz], in (0, rate_hz].
        command_timeout: watchdog [s], in [0.05, 5]; default 0.25 s, the runtime's lease
            (:class:`hardware.zenoh_cautery.ZenohCautery` ``lease_s``).
        dwell_mode: how the cut dwell adds up (:class:`~sim_mock.cut_physics.DwellMode`).
    """

    model: str = "med7"
    namespace: str = "lbr"
    prefix: str | None = None
    rate_hz: float = 100.0
    status_rate_hz: float = 50.0
    command_timeout: float = MOCK_ESU_COMMAND_TIMEOUT
    dwell_mode: DwellMode = DwellMode.PER_BURST

    def __post_init__(self) -> None:
        try:
            keys = WireKeys(self.namespace, self.prefix)
        except HardwareError as e:
            raise SimError(str(e)) from e
        object.__setattr__(self, "prefix", keys.prefix)
        rate = real_in("mock ESU rate_hz", self.rate_hz, 10.0, 500.0, "Hz")
        status = real_in("mock ESU status_rate_hz", self.status_rate_hz, 0.0, rate, "Hz")
        if status == 0.0:
            raise SimError(f"mock ESU status_rate_hz must lie in (0, {rate}] Hz, got {self.status_rate_hz}")
        timeout = real_in("mock ESU command_timeout", self.command_timeout, *MOCK_ESU_RANGES["command_timeout"], "s")
        for name, v in (("rate_hz", rate), ("status_rate_hz", status), ("command_timeout", timeout)):
            object.__setattr__(self, name, v)
        try:
            object.__setattr__(self, "dwell_mode", DwellMode(self.dwell_mode))
        except ValueError:
            raise SimError(
                f"dwell_mode {self.dwell_mode!r} invalid; valid: {[m.value for m in DwellMode]}"
            ) from None

    @property
    def keys(self) -> WireKeys:
        return WireKeys(self.namespace, self.prefix)


def pose_to_matrix(position: npt.ArrayLike, quat_xyzw: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Homogeneous matrix [m] (4, 4) of a position [m] (3,) and a unit quaternion (x, y, z, w), shape (4,)."""
    try:
        p = np.asarray(position, dtype=np.float64)
        qv = np.asarray(quat_xyzw, dtype=np.float64)
    except Exception as e:  # TypeError, ValueError, OverflowError
        raise SimError(
            f"pose needs numbers: position (3,) [m], quaternion (4,), got {position!r}, {quat_xyzw!r}"
        ) from e
    if p.shape != (3,) or qv.shape != (4,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(qv))):
        raise SimError(
            f"pose needs a finite position (3,) and quaternion (4,), got {p.tolist()}, {qv.tolist()}"
        )
    with np.errstate(over="ignore"):  # a huge component overflows to inf: refused just below
        n = float(np.linalg.norm(qv))
    if abs(n - 1.0) > 1e-6:
        raise SimError(f"quaternion must have unit norm (tolerance 1e-6), got norm {n:.9f}")
    x, y, z, w = qv / n
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = p
    return T


class EsuCore:
    """Output logic, watchdog, faults and cut tracking of the mock ESU (no I/O; time passed in [s])."""

    def __init__(self, config: MockEsuConfig) -> None:
        self.config = config
        self.enabled = False
        self.mode = CauteryMode.OFF
        self.fault = ""
        self._last_cmd: float | None = None
        self._kin: RobotKinematics | None = None
        self._tracker: CutTracker | None = None
        self.attachment: npt.NDArray[np.float64] | None = None
        self.cut_reported = False

    def _set_output(self, on: bool, mode: CauteryMode, why: str, events: list[SimEventRecord]) -> None:
        if (on, mode) == (self.enabled, self.mode):
            return
        was_on = self.enabled
        self.enabled, self.mode = on, mode
        events.append(
            SimEventRecord(
                SimEventKind.ESU_OUTPUT,
                f"output {'on' if on else 'off'} ({mode.value}): {why}",
                1.0 if on else 0.0,
            )
        )
        tr = self._tracker
        if was_on and not on and tr is not None:
            b = tr.end_burst()  # the burst ends with the output, seen by a tip sample or not
            if b is not None and not tr.state.cut:  # say why it did not cut: "no" alone helps nobody
                events.append(
                    SimEventRecord(
                        SimEventKind.CUT_MISSED,
                        f"no cut: {b.describe(tr.radius, tr.dwell, tr.max_gap)}",
                        b.inside_time,
                    )
                )

    def command(self, t: float, enable: bool, mode: str) -> list[SimEventRecord]:
        """Apply a ``CauteryCommand`` received at ``t`` [s]."""
        events: list[SimEventRecord] = []
        self._last_cmd = t
        if not enable:
            if self.fault and self.fault != _SIM_FAULT:
                self.fault = ""  # a watchdog latch is cleared by an explicit disable
            self._set_output(False, CauteryMode.OFF, "disable command", events)
            return events
        try:
            m = CauteryMode(mode)
        except ValueError:
            m = CauteryMode.OFF
        if m == CauteryMode.OFF:
            self._set_output(False, CauteryMode.OFF, "refused enable", events)
            events.append(
                SimEventRecord(
                    SimEventKind.ESU_COMMAND_REFUSED,
                    f"enable with mode {mode!r} refused; valid: ['cut', 'coag']",
                )
            )
            return events
        if self.fault:
            if self.enabled:
                self._set_output(False, CauteryMode.OFF, f"fault: {self.fault}", events)
            return events
        self._set_output(True, m, "enable command", events)
        return events

    def control(self, action: SimControlAction | str) -> list[SimEventRecord]:
        events: list[SimEventRecord] = []
        try:
            a = SimControlAction(action)
        except ValueError:
            return events  # the mock KUKA reports unknown actions
        if a == SimControlAction.FAULT:
            self.fault = _SIM_FAULT
            self._set_output(False, CauteryMode.OFF, _SIM_FAULT, events)
        elif a == SimControlAction.REARM:
            self.fault = ""
        return events

    def step(self, t: float) -> list[SimEventRecord]:
        """Watchdog at time ``t`` [s]."""
        events: list[SimEventRecord] = []
        c = self.config
        if self.enabled and (self._last_cmd is None or t - self._last_cmd > c.command_timeout):
            silence = math.inf if self._last_cmd is None else t - self._last_cmd
            self.fault = f"watchdog: no command for {silence:.3f} s (timeout {c.command_timeout:.3f} s)"
            self._set_output(False, CauteryMode.OFF, self.fault, events)
            events.append(SimEventRecord(SimEventKind.ESU_WATCHDOG, self.fault, silence))
        return events

    def set_truth(
        self, attachment: npt.ArrayLike, T_flange_tcp: npt.NDArray[np.float64], radius: float, dwell: float
    ) -> list[SimEventRecord]:
        """New ground truth: attachment in the base frame [m] (3,), tool tip in the flange [m] (4, 4)."""
        try:
            kin = RobotKinematics(self.config.model, T_flange_tcp)
        except HardwareError as e:
            raise SimError(f"sim truth: flange_tcp refused: {e}") from e
        self._tracker = CutTracker(attachment, radius, dwell, self.config.dwell_mode)
        self._kin = kin
        self.attachment = self._tracker.attachment
        self.cut_reported = False
        a = self.attachment
        return [
            SimEventRecord(
                SimEventKind.TRUTH,
                f"attachment ({a[0]:.4f}, {a[1]:.4f}, {a[2]:.4f}) m, radius {radius:.4f} m, "
                f"dwell {dwell:.3f} s",
                radius,
            )
        ]

    def observe(self, t: float, q: npt.ArrayLike) -> list[SimEventRecord]:
        """Feed the measured joints [rad] (7,) at ``t`` [s] to the cut tracker."""
        events: list[SimEventRecord] = []
        if self._tracker is None or self._kin is None:
            return events
        tip = self._kin.tcp_position(np.asarray(q, dtype=np.float64))
        st = self._tracker.update(t, tip, self.enabled)
        if st.cut and not self.cut_reported:
            self.cut_reported = True
            events.append(
                SimEventRecord(
                    SimEventKind.CUT_REGISTERED,
                    f"tip energised within {self._tracker.radius * 1e3:.1f} mm of the attachment for "
                    f"{st.dwell:.3f} s (dwell {self._tracker.dwell:.3f} s, {self._tracker.mode.value})",
                    st.dwell,
                )
            )
        return events

    @property
    def cut_state(self) -> CutState | None:
        return None if self._tracker is None else self._tracker.state


class MockEsu:
    """The mock ESU zenoh node on an open session (the caller owns the session)."""

    def __init__(self, session: zenoh.Session, config: MockEsuConfig) -> None:
        self.session = session
        self.config = config
        self.keys = config.keys
        self.core = EsuCore(config)
        self._commands: queue.SimpleQueue[tuple[float, bytes]] = queue.SimpleQueue()
        self._truths: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self._controls: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self._state_lock = threading.Lock()
        self._latest_state: bytes | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._link = ZenohLink("mock ESU", None, session)
        self._status_pub: zenoh.Publisher | None = None
        self._events: SimEventPublisher | None = None
        self.decode_errors = 0
        self.error: BaseException | None = None

    # -- callbacks: copy out only ----------------------------------------------------------------------
    def _on_command(self, sample: zenoh.Sample) -> None:
        self._commands.put((time.monotonic(), sample.payload.to_bytes()))

    def _on_truth(self, sample: zenoh.Sample) -> None:
        self._truths.put(sample.payload.to_bytes())

    def _on_control(self, sample: zenoh.Sample) -> None:
        self._controls.put(sample.payload.to_bytes())

    def _on_state(self, sample: zenoh.Sample) -> None:
        raw = sample.payload.to_bytes()
        with self._state_lock:
            self._latest_state = raw

    # -- lifecycle -------------------------------------------------------------------------------------
    def start(self) -> None:
        if self._thread is not None:
            return
        k, link = self.keys, self._link
        try:
            self._status_pub = link.declare_publisher(
                k.project(ProjectTopic.CAUTERY_STATUS), priority=zenoh.Priority.REAL_TIME
            )
            events_pub = declare_sim_event_publisher(link, k.project(ProjectTopic.SIM_EVENTS))
            link.declare_subscriber(k.project(ProjectTopic.CAUTERY_COMMAND), self._on_command)
            link.declare_subscriber(k.project(ProjectTopic.SIM_TRUTH), self._on_truth)
            link.declare_subscriber(k.project(ProjectTopic.SIM_CONTROL), self._on_control)
            link.declare_subscriber(k.state, self._on_state)
        except HardwareError as e:
            self._undeclare()
            raise SimError(f"mock ESU: declaring its keys failed: {e}") from e
        self._events = SimEventPublisher(events_pub, "mock-esu-events")  # the loop (its watchdog) never waits
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="mock-esu", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Output off, last status, undeclare. Never raises."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._thread = None
        try:
            self.core.enabled, self.core.mode = False, CauteryMode.OFF
            self._publish_status(time.time())
        except Exception:  # noqa: S110
            pass
        self._undeclare()

    def _undeclare(self) -> None:
        events, self._events = self._events, None
        if events is not None:
            events.close_and_report("mock ESU")  # what the loop queued goes out first
        self._link.release()  # the session is adopted: only the entities go
        self._status_pub = None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    # -- loop ------------------------------------------------------------------------------------------
    def _run(self) -> None:
        try:
            pacer = LoopPacer(self.config.rate_hz, spin_s=0.0, clock=time.monotonic)
            every = max(1, round(self.config.rate_hz / self.config.status_rate_hz))
            pacer.start()
            while not self._stop.is_set():
                timing = pacer.wait()
                self._cycle(publish_periodic=timing.index % every == 0)
        except BaseException as e:
            self.error = e
            self._stop.set()
            # fail closed: a dead unit delivers no energy (and says so if it still can)
            self.core.enabled, self.core.mode = False, CauteryMode.OFF
            self.core.fault = f"mock ESU loop crashed: {type(e).__name__}"
            try:
                self._publish_status(time.time())
            except Exception:  # noqa: S110 - best effort; the runtime's lease and the keys going quiet cover it
                pass

    def _cycle(self, publish_periodic: bool) -> None:
        core = self.core
        events: list[SimEventRecord] = []
        before = (core.enabled, core.mode, core.fault)
        while True:
            try:
                raw_ctl = self._controls.get_nowait()
            except queue.Empty:
                break
            try:
                events += core.control(str(decode(MsgType.SIM_CONTROL, raw_ctl).action))
            except HardwareError:
                self.decode_errors += 1
        while True:
            try:
                raw_truth = self._truths.get_nowait()
            except queue.Empty:
                break
            try:
                m = decode(MsgType.SIM_TRUTH, raw_truth)
                a = m.attachment_base
                p, o = m.flange_tcp.position, m.flange_tcp.orientation
                T = pose_to_matrix([p.x, p.y, p.z], [o.x, o.y, o.z, o.w])
                events += core.set_truth([a.x, a.y, a.z], T, float(m.cut_radius), float(m.cut_dwell))
            except (HardwareError, SimError) as e:
                self.decode_errors += 1
                events.append(SimEventRecord(SimEventKind.TRUTH_REFUSED, f"sim truth refused: {e}"))
        while True:
            try:
                t_cmd, raw_cmd = self._commands.get_nowait()
            except queue.Empty:
                break
            try:
                c = decode(MsgType.CAUTERY_COMMAND, raw_cmd)
            except HardwareError as e:
                self.decode_errors += 1
                events.append(SimEventRecord(SimEventKind.ESU_COMMAND_REFUSED, str(e)))
                continue
            events += core.command(t_cmd, bool(c.enable), str(c.mode))
        now = time.monotonic()
        events += core.step(now)
        with self._state_lock:
            raw_state = self._latest_state
            self._latest_state = None
        if raw_state is not None:
            try:
                st = decode(MsgType.LBR_STATE, raw_state)
                events += core.observe(now, np.asarray(st.measured_joint_position, dtype=np.float64))
            except (HardwareError, SimError):  # undecodable, or joints the kinematics / tracker refuse (NaN)
                self.decode_errors += 1
        wall = time.time()
        if publish_periodic or before != (core.enabled, core.mode, core.fault):
            self._publish_status(wall)
        sender = self._events  # read once: stop() may clear it meanwhile
        if events and sender is not None:
            sender.publish(wall, events)

    def _publish_status(self, wall: float) -> None:
        pub = self._status_pub
        if pub is None:
            return
        c = self.core
        pub.put(encode_cautery_status(CauteryState(c.enabled, c.mode, time.monotonic(), c.fault), wall))
