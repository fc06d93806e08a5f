"""Hardware-in-the-loop: ``cautery sim kuka`` as a separate process, driven over real zenoh on loopback.

The project's own arm and cautery links (``ZenohArm``, ``ZenohCautery``) talk to the mock exactly as they
would to lbr_fri_ros2_stack behind zenoh-bridge-ros2dds.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from hardware.arm import ArmState, SessionState
from hardware.cautery import CauteryMode
from hardware.errors import DeviceTimeoutError, HardwareError
from hardware.kinematics import RobotKinematics
from hardware.loop_pacer import LoopPacer
from hardware.robot_description import JOINT_NAMES, robot_spec
from hardware.ros_messages import MsgType, decode, encode, header, new
from hardware.wire_keys import ProjectTopic
from hardware.zenoh_arm import ZenohArm
from hardware.zenoh_cautery import ZenohCautery
from hardware.zenoh_session import ZenohEndpoints, open_session
from runtime.cell_config import load_cell_config
from sim_mock.mock_kuka import MockKukaConfig
from tests.conftest import MockKukaProcess, WireProbe, _spawn, free_port

pytestmark = pytest.mark.hil

T_FLANGE_TCP = np.eye(4)
T_FLANGE_TCP[2, 3] = 0.15  # the sim cell's nominal tool (runtime/cells/sim.yaml)

# The mock's command watchdog where a test is not about it (its default 0.1 s is tested by
# test_watchdog_stops_the_mock_and_it_holds): a stall of the shared 2-core CI machine between two commands
# of the test thread (100-300 ms seen) would otherwise end commanding mid-test.
RELAXED_COMMAND_TIMEOUT = 0.5
RELAXED = ("--command-timeout", str(RELAXED_COMMAND_TIMEOUT))


@pytest.fixture(scope="module")
def mock_kuka_module(tmp_path_factory: pytest.TempPathFactory) -> Iterator[MockKukaProcess]:
    """The module's shared mock (conftest's, used by test_bad_command_is_refused only) with the relaxed
    command watchdog: a stall between the valid commands and the bad one must not make the mock hold and
    ignore the bad one."""
    mk = _spawn(RELAXED, tmp_path_factory.mktemp("mock_kuka"), 30.0)
    yield mk
    mk.stop()


def wait_commandable(arm: ZenohArm, timeout_s: float = 5.0) -> ArmState:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        st = arm.wait_for_state(1.0)
        if st.commandable:
            return st
    raise AssertionError(f"arm not commandable within {timeout_s} s: {arm.latest_state()}")


def wait_session(arm: ZenohArm, session: SessionState, timeout_s: float) -> ArmState:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        st = arm.wait_for_state(1.0)
        if st.session_state == session:
            return st
    raise AssertionError(f"session not {session.name} within {timeout_s} s: {arm.latest_state()}")


def stream(arm: ZenohArm, trajectory: np.ndarray, rate_hz: float = 200.0) -> None:
    """Send each row of ``trajectory`` [rad], shape (N, 7), at ``rate_hz``."""
    pacer = LoopPacer(rate_hz, spin_s=0.0)
    for q in trajectory:
        pacer.wait()
        arm.send_joint_position(q)


def smooth_ramp(q0: np.ndarray, q1: np.ndarray, n: int) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)[:, None]
    return q0 + (q1 - q0) * (3 * s**2 - 2 * s**3)


def rearm(wire: WireProbe, arm: ZenohArm) -> ArmState:
    wire.control("rearm")
    return wait_commandable(arm)


# -- the arm link ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("mock_kuka", [RELAXED], indirect=True)  # see RELAXED_COMMAND_TIMEOUT
def test_small_joint_motion_is_tracked(mock_kuka: MockKukaProcess) -> None:
    """ZenohArm with its own session: a 0.05 rad motion over 0.5 s is tracked within 1 mrad."""
    with ZenohArm(endpoints=mock_kuka.endpoints(), connect_timeout_s=5.0) as arm:
        assert isinstance(arm, ZenohArm)
        st0 = wait_commandable(arm)
        assert st0.sample_time == pytest.approx(1e-3)
        q0 = st0.q.copy()
        np.testing.assert_allclose(q0, (0.0, 0.7034, 0.0, -1.7907, 0.0, 0.6475, 0.0), atol=1e-9)
        target = q0 + np.array([0.05, 0.0, 0.0, -0.04, 0.0, 0.03, 0.0])
        stream(arm, np.vstack([smooth_ramp(q0, target, 100), np.repeat(target[None], 60, axis=0)]))
        st = arm.wait_for_state(1.0)
        assert st.session_state == SessionState.COMMANDING_ACTIVE
        np.testing.assert_allclose(st.q_commanded, target, atol=1e-12)
        assert np.max(np.abs(st.q - target)) < 1e-3
        assert time.monotonic() - st.received < 0.1
        assert arm.decode_errors == 0


def test_joint_states_follow_the_arm(mock_kuka: MockKukaProcess, wire: WireProbe) -> None:
    """``<ns>/joint_states`` carries sensor_msgs/JointState A1..A7 equal to LBRState's measured joints."""
    js = wire.subscribe_raw(wire.keys.joint_states)
    arm = ZenohArm(session=wire.session, connect_timeout_s=5.0)
    arm.connect()
    try:
        st = arm.wait_for_state(1.0)
        _, raw = js.get(timeout=2.0)
        msg = decode(MsgType.JOINT_STATE, raw)
        assert tuple(msg.name) == JOINT_NAMES
        np.testing.assert_allclose(msg.position, st.q, atol=1e-6)
        assert len(msg.velocity) == 7
    finally:
        arm.disconnect()


def test_watchdog_stops_the_mock_and_it_holds(mock_kuka: MockKukaProcess, wire: WireProbe) -> None:
    """Commands stop mid-motion → after the 0.1 s timeout the session leaves COMMANDING_ACTIVE; q is still."""
    arm = ZenohArm(session=wire.session, connect_timeout_s=5.0)
    arm.connect()
    try:
        q0 = wait_commandable(arm).q.copy()
        target = q0 + np.array([0.08, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        stream(arm, smooth_ramp(q0, target, 120)[:60])  # stop half-way, while moving
        t_stop = time.monotonic()
        ev = wire.wait_event("watchdog", timeout_s=2.0)
        assert ev.value >= 0.1
        st = wait_session(arm, SessionState.MONITORING_READY, 1.0)
        assert st.received - t_stop < 0.5
        held = arm.wait_for_state(1.0).q.copy()
        assert 0.0 < held[0] - q0[0] < 0.08  # stopped somewhere along the way
        samples = []
        for _ in range(3):
            time.sleep(0.1)
            samples.append(arm.wait_for_state(1.0).q.copy())
        assert max(float(np.max(np.abs(s - held))) for s in samples) < 1e-9
        # commands outside COMMANDING_ACTIVE are ignored: the arm stays
        stream(arm, np.repeat((held + 0.002)[None], 20, axis=0))
        assert float(np.max(np.abs(arm.wait_for_state(1.0).q - held))) < 1e-9
        assert arm.latest_state().session_state == SessionState.MONITORING_READY  # type: ignore[union-attr]
        # a rearm (and only a rearm) gives commanding back
        st = rearm(wire, arm)
        np.testing.assert_allclose(st.q, held, atol=1e-9)
    finally:
        arm.disconnect()


@pytest.mark.parametrize(
    ("name", "change", "expect"),
    [
        ("position limit", (1, "limit+0.05"), "position limits"),
        ("jump", (0, 1.0), "velocity limit"),  # a jump after any pause the relaxed watchdog allows (below)
        ("non-finite", (3, math.nan), "non-finite"),
    ],
)
def test_bad_command_is_refused(
    mock_kuka_module: MockKukaProcess,
    wire_module: WireProbe,
    name: str,
    change: tuple[int, object],
    expect: str,
) -> None:
    """Bad commands (out of limits, jump, NaN) are refused: the event names the joint; commanding ends."""
    wire = wire_module
    arm = ZenohArm(session=wire.session, connect_timeout_s=5.0)
    arm.connect()
    try:
        st = arm.wait_for_state(1.0)
        if not st.commandable:
            st = rearm(wire, arm)
        wire.drain_events()
        q0 = st.q.copy()
        stream(arm, np.repeat(q0[None], 10, axis=0))  # a valid command first: the guard compares to it
        joint, value = change
        bad = q0.copy()
        limit = robot_spec("med7").q_max[joint]
        bad[joint] = limit + 0.05 if value == "limit+0.05" else q0[joint] + float(value)  # type: ignore[arg-type]
        if name == "jump":  # above the step the guard allows after the longest pause before the watchdog holds
            c = MockKukaConfig()
            allowed = robot_spec("med7").v_max[joint] * (
                RELAXED_COMMAND_TIMEOUT * (1.0 + c.velocity_tolerance) + c.jump_tolerance_s
            )
            assert float(value) > allowed, (value, allowed)  # type: ignore[arg-type]
        if math.isnan(bad[joint]):
            raw = encode(
                MsgType.LBR_JOINT_POSITION_COMMAND,
                new(MsgType.LBR_JOINT_POSITION_COMMAND, joint_position=bad),
            )
            wire.session.put(wire.keys.command, raw)  # ZenohArm itself refuses to send NaN
        else:
            arm.send_joint_position(bad)
        ev = wire.wait_event("command_rejected", timeout_s=2.0)
        assert JOINT_NAMES[joint] in ev.detail and expect in ev.detail, ev.detail
        after = wait_session(arm, SessionState.MONITORING_READY, 1.0)
        time.sleep(0.1)
        after = arm.wait_for_state(1.0)
        assert float(np.max(np.abs(after.q - q0))) < 1e-6, f"{name}: the arm moved"
        np.testing.assert_allclose(after.q_commanded, after.q, atol=1e-6)
        # following good commands are not accepted until a rearm
        arm.send_joint_position(q0)
        assert arm.wait_for_state(1.0).session_state != SessionState.COMMANDING_ACTIVE
    finally:
        arm.disconnect()


def test_arm_connect_times_out_without_a_mock() -> None:
    arm = ZenohArm(endpoints=ZenohEndpoints(connect=(f"tcp/127.0.0.1:{free_port()}",)), connect_timeout_s=0.3)
    with pytest.raises(DeviceTimeoutError, match="no valid state"):
        arm.connect()
    assert not arm.is_connected


# -- the cautery link and the mock ESU ------------------------------------------------------------------
def test_cautery_enable_disable_round_trip(mock_kuka: MockKukaProcess, wire: WireProbe) -> None:
    """enable → the unit reports CUT on, and stays on past its 0.5 s watchdog while the lease is renewed."""
    # a 1 s lease, not 0.25 s: a stall of the shared CI machine in a sleep here is not what this test is about
    # (the lease has its own tests below); the renewals run past the lease, so they must extend it
    unit = ZenohCautery(session=wire.session, lease_s=1.0)
    unit.connect()
    try:
        st = unit.wait_for_state(1.0)
        assert not st.enabled and st.mode == CauteryMode.OFF and st.fault == ""
        unit.enable(CauteryMode.CUT)
        deadline = time.monotonic() + 1.0
        while not unit.state().enabled and time.monotonic() < deadline:
            unit.wait_for_state(0.5)
        assert unit.state().enabled and unit.state().mode == CauteryMode.CUT
        t_end = time.monotonic() + 1.3  # past the unit's 0.5 s watchdog and the 1 s lease
        while time.monotonic() < t_end:  # the control loop renews the lease every cycle
            unit.enable(CauteryMode.CUT)
            time.sleep(0.01)
        st = unit.wait_for_state(0.5)
        assert st.enabled, f"keep-alive failed: {st}"
        unit.disable()
        deadline = time.monotonic() + 0.5
        while unit.state().enabled and time.monotonic() < deadline:
            unit.wait_for_state(0.5)
        assert not unit.state().enabled and unit.state().mode == CauteryMode.OFF
        unit.enable(CauteryMode.COAG)
        time.sleep(0.2)
        assert unit.wait_for_state(0.5).mode == CauteryMode.COAG
    finally:
        unit.disconnect()  # disables first
    st_q = wire.subscribe_raw(wire.keys.project(ProjectTopic.CAUTERY_STATUS))
    _, raw = st_q.get(timeout=1.0)
    assert not decode(MsgType.CAUTERY_STATUS, raw).enabled


def test_cautery_lease_expires_when_not_renewed(mock_kuka: MockKukaProcess, wire: WireProbe) -> None:
    """A stalled control loop (no enable renewal) turns the electrode off after the lease, not the ESU's 0.5 s."""
    unit = ZenohCautery(session=wire.session, lease_s=0.2)
    unit.connect()
    try:
        unit.wait_for_state(1.0)
        unit.enable(CauteryMode.CUT)
        t0 = time.monotonic()
        while not unit.state().enabled and time.monotonic() - t0 < 1.0:
            unit.wait_for_state(0.5)
        assert unit.state().enabled
        while unit.state().enabled and time.monotonic() - t0 < 2.0:
            unit.wait_for_state(0.5)
        off_after = time.monotonic() - t0
        assert not unit.state().enabled and unit.state().fault == ""  # off by request, not by the ESU watchdog
        assert 0.15 <= off_after < 0.45, off_after
    finally:
        unit.disconnect()


def test_lease_renewals_publish_nothing_from_the_callers_thread(
    mock_kuka: MockKukaProcess, wire: WireProbe, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The control loop renews the lease every cycle: the renewals only extend it (no I/O in the loop's
    thread); the keep-alive thread repeats the command on the wire, and the unit stays on past its watchdog."""
    commands = wire.subscribe_raw(wire.keys.project(ProjectTopic.CAUTERY_COMMAND))
    publishers: list[str] = []
    publish = ZenohCautery._publish_current

    def recorded(self: ZenohCautery, wait: bool, repeat: bool = False) -> None:
        publishers.append(threading.current_thread().name)
        publish(self, wait, repeat)

    monkeypatch.setattr(ZenohCautery, "_publish_current", recorded)
    # a 1 s lease, not 0.25 s: a stall of the shared CI machine in the renewal loop is not what this test is
    # about (the lease has its own tests); the loop runs past the lease, so the renewals must extend it
    unit = ZenohCautery(session=wire.session, keepalive_s=0.1, lease_s=1.0)
    unit.connect()
    try:
        unit.wait_for_state(1.0)
        while not commands.empty():
            commands.get()
        publishers.clear()
        me = threading.current_thread().name
        t0 = time.monotonic()
        unit.enable(CauteryMode.CUT)  # the edge: published at once, from this thread
        assert publishers.count(me) == 1
        while time.monotonic() - t0 < 1.3:  # past the unit's 0.5 s watchdog and the 1 s lease
            unit.enable(CauteryMode.CUT)
            time.sleep(0.001)
        st = unit.wait_for_state(0.5)
        assert st.enabled and st.mode == CauteryMode.CUT and st.fault == "", st
        assert publishers.count(me) == 1, publishers  # the renewals published nothing themselves
        others = [n for n in publishers if n != me]
        assert len(others) >= 7 and set(others) == {"cautery-keepalive"}, publishers
        arrivals = []
        while not commands.empty():
            t, raw = commands.get()
            if decode(MsgType.CAUTERY_COMMAND, raw).enable:
                arrivals.append(t)
        gaps = np.diff(arrivals)
        # repeated every keepalive_s (~13 in 1.3 s), each gap under the 0.5 s watchdog; the gap's margin above
        # 0.1 s is scheduling only (a stall of the shared CI machine delays a repeat by 100-300 ms)
        assert len(arrivals) >= 8 and gaps.max() < 0.45, gaps
    finally:
        unit.disconnect()


def test_a_failed_repeat_is_reported_by_the_next_renewal() -> None:
    """The keep-alive's repeat fails (here: its session closed under it): the next renewal raises naming it,
    after requesting the output off — the control loop faults instead of renewing a lease nobody repeats."""
    session = open_session(ZenohEndpoints(listen=(f"tcp/127.0.0.1:{free_port()}",)))
    unit = ZenohCautery(session=session, keepalive_s=0.1, lease_s=1.0)
    unit.connect()
    try:
        unit.enable(CauteryMode.CUT)
        session.close()  # type: ignore[no-untyped-call]
        deadline = time.monotonic() + 2.0
        with pytest.raises(HardwareError, match="not being repeated: its last publish failed: ZError"):
            while time.monotonic() < deadline:
                unit.enable(CauteryMode.CUT)
                time.sleep(0.005)
    finally:
        unit.disconnect()


@pytest.mark.parametrize(
    ("keepalive", "why"),
    [
        (lambda self, stop: None, "the keep-alive thread has ended"),
        (lambda self, stop: stop.wait(), "nothing published for"),  # alive, stalled: publishes nothing
    ],
    ids=["ended", "stalled"],
)
def test_a_renewal_refuses_when_the_keep_alive_is_not_repeating(
    mock_kuka: MockKukaProcess, wire: WireProbe, monkeypatch: pytest.MonkeyPatch, keepalive: Any, why: str
) -> None:
    """The loop renews, but nobody repeats the command (the keep-alive thread ended or stalled): within
    stall_bound_s a renewal requests off and raises, instead of the unit's watchdog ending the cut unseen."""
    commands = wire.subscribe_raw(wire.keys.project(ProjectTopic.CAUTERY_COMMAND))
    monkeypatch.setattr(ZenohCautery, "_keepalive", keepalive)
    unit = ZenohCautery(session=wire.session, keepalive_s=0.1, lease_s=1.0)
    assert unit.stall_bound_s == pytest.approx(0.2)
    unit.connect()
    try:
        unit.enable(CauteryMode.CUT)
        t0 = time.monotonic()
        with pytest.raises(HardwareError, match=f"not being repeated: {why}"):
            while time.monotonic() - t0 < 2.0:
                unit.enable(CauteryMode.CUT)
                time.sleep(0.001)
        assert time.monotonic() - t0 < 0.2 + 0.1  # stall_bound_s, and a margin for this machine
        time.sleep(0.1)
        last = None
        while not commands.empty():
            last = decode(MsgType.CAUTERY_COMMAND, commands.get()[1])
        assert last is not None and not last.enable  # it requested off before raising
    finally:
        unit.disconnect()


def test_renewals_and_the_off_never_wait_for_a_put_in_flight(
    mock_kuka: MockKukaProcess, wire: WireProbe, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The keep-alive's publish takes 60 ms (a congested link: here its encode is slowed): the control loop's
    renewals never wait for it, nor does its off, which the keep-alive publishes right after its own put."""
    from hardware import zenoh_cautery

    commands = wire.subscribe_raw(wire.keys.project(ProjectTopic.CAUTERY_COMMAND))
    fast_encode = zenoh_cautery.encode
    in_flight = threading.Event()

    def slow_encode(*args: Any) -> bytes:
        if threading.current_thread().name == "cautery-keepalive":
            in_flight.set()
            time.sleep(0.06)
            in_flight.clear()
        return fast_encode(*args)

    monkeypatch.setattr(zenoh_cautery, "encode", slow_encode)
    unit = ZenohCautery(session=wire.session, keepalive_s=0.1, lease_s=1.0)
    unit.connect()
    try:
        unit.enable(CauteryMode.CUT)
        longest = 0.0
        overlapped = 0
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.6:
            busy = in_flight.is_set()
            t = time.perf_counter()
            unit.enable(CauteryMode.CUT)
            longest = max(longest, time.perf_counter() - t)
            overlapped += busy
            time.sleep(0.001)
        assert overlapped > 10, "no renewal overlapped a put in flight"
        assert longest < 0.02, longest  # a renewal waited for the put (60 ms) — it must not
        assert in_flight.wait(1.0)  # the keep-alive is inside its put now
        t = time.perf_counter()
        unit.disable()
        assert time.perf_counter() - t < 0.02  # nor does the off
        # the holder sends the off after its own (older) on: each of the two takes a slow (60 ms) encode, so
        # wait for it on the wire (reading right after the first put raced the second encode)
        deadline = time.monotonic() + 1.0
        last_on, off_after = -1, None
        while off_after is None and time.monotonic() < deadline:
            try:
                m = decode(MsgType.CAUTERY_COMMAND, commands.get(timeout=0.05)[1])
            except queue.Empty:
                continue
            if m.enable:
                last_on = max(last_on, m.seq)
            elif m.seq > last_on >= 0:
                off_after = m
        assert off_after is not None, "no off after the last on within 1 s of disable()"
        time.sleep(0.2)
        while not commands.empty():  # and no on after it
            assert not decode(MsgType.CAUTERY_COMMAND, commands.get()[1]).enable
    finally:
        unit.disconnect()


def test_a_lease_that_ran_out_stays_out_until_disable(mock_kuka: MockKukaProcess, wire: WireProbe) -> None:
    """The caller stalls past the lease: the keep-alive turns the output off, and the caller's next enable is
    refused (it would re-energise after a stall unseen); after an explicit disable a new enable works."""
    unit = ZenohCautery(session=wire.session, keepalive_s=0.05, lease_s=0.1)
    unit.connect()
    try:
        unit.enable(CauteryMode.CUT)
        time.sleep(0.3)  # the stall
        with pytest.raises(HardwareError, match=r"the lease ran out .* the caller stalled"):
            unit.enable(CauteryMode.CUT)
        with pytest.raises(HardwareError, match="the lease ran out"):  # and stays out
            unit.enable(CauteryMode.COAG)
        unit.disable()
        unit.enable(CauteryMode.CUT)
        unit.enable(CauteryMode.CUT)  # a renewal within the lease
    finally:
        unit.disconnect()


@pytest.mark.parametrize("mock_kuka", [("--esu-command-timeout", "0.25")], indirect=True)
def test_the_units_default_watchdog_ends_an_orphaned_enable_within_the_runtimes_lease(
    mock_kuka: MockKukaProcess, wire: WireProbe
) -> None:
    """A runtime killed while it energises (kill -9: no off, no keep-alive) leaves one enable command behind:
    the unit's own watchdog — 0.25 s by default, the runtime's lease — turns the output off (it was 0.5 s:
    helper-60 measured the electrode on for 0.4 s after a kill mid-cut, the lease promising 0.25 s)."""
    import inspect

    from sim_mock.mock_esu import MockEsuConfig

    lease = inspect.signature(ZenohCautery).parameters["lease_s"].default
    assert MockEsuConfig().command_timeout <= lease == 0.25
    assert load_cell_config("sim").sim.mock_esu_command_timeout == MockEsuConfig().command_timeout  # type: ignore[union-attr]
    key = wire.keys.project(ProjectTopic.CAUTERY_COMMAND)
    msg = new(MsgType.CAUTERY_COMMAND, header=header(time.time()), enable=True, mode="cut", seq=1)
    wire.publish(key, MsgType.CAUTERY_COMMAND, msg)  # once: the process that sent it is gone
    t0 = time.monotonic()
    ev = wire.wait_event("esu_watchdog", timeout_s=2.0)
    # the silence the unit measured when it switched off: its 0.25 s, not the old 0.5 s (the margin is the
    # shared CI machine's: the unit's 100 Hz loop may run late)
    assert 0.25 <= ev.value < 0.5, ev
    assert time.monotonic() - t0 < 1.0


def test_esu_watchdog_switches_off_and_latches(mock_kuka: MockKukaProcess, wire: WireProbe) -> None:
    status = wire.subscribe_raw(wire.keys.project(ProjectTopic.CAUTERY_STATUS))
    key = wire.keys.project(ProjectTopic.CAUTERY_COMMAND)

    def command(enable: bool, mode: str) -> None:
        msg = new(MsgType.CAUTERY_COMMAND, header=header(time.time()), enable=enable, mode=mode, seq=1)
        wire.publish(key, MsgType.CAUTERY_COMMAND, msg)

    command(True, "cut")  # once, no keep-alive
    t0 = time.monotonic()
    ev = wire.wait_event("esu_watchdog", timeout_s=2.0)
    assert 0.5 <= ev.value < 1.0
    assert 0.45 <= time.monotonic() - t0 < 1.5
    while not status.empty():
        status.get_nowait()
    _, raw = status.get(timeout=1.0)
    last = decode(MsgType.CAUTERY_STATUS, raw)
    assert not last.enabled and last.fault.startswith("watchdog")
    command(True, "cut")  # refused while latched
    time.sleep(0.1)
    _, raw = status.get(timeout=1.0)
    while not status.empty():
        _, raw = status.get_nowait()
    assert not decode(MsgType.CAUTERY_STATUS, raw).enabled
    command(False, "off")  # an explicit disable clears the latch
    time.sleep(0.1)
    while not status.empty():
        _, raw = status.get_nowait()
    assert decode(MsgType.CAUTERY_STATUS, raw).fault == ""


def test_cut_registered_when_energised_tip_dwells_at_the_attachment(
    mock_kuka: MockKukaProcess, wire: WireProbe
) -> None:
    arm = ZenohArm(session=wire.session, connect_timeout_s=5.0)
    # a 1 s lease, not 0.25 s: a stall of the shared CI machine between two renewals below is not what this
    # test is about (the lease has its own tests); it also keeps the first enable on for the whole 0.6 s
    unit = ZenohCautery(session=wire.session, lease_s=1.0)
    arm.connect()
    unit.connect()
    try:
        q = arm.wait_for_state(1.0).q
        tip = RobotKinematics("med7", T_FLANGE_TCP).tcp_position(q)
        # attachment 5 cm away: energy alone does not cut
        wire.truth(tip + np.array([0.05, 0.0, 0.0]), T_FLANGE_TCP, radius=0.003, dwell=0.3)
        wire.wait_event("truth", timeout_s=2.0)
        unit.enable(CauteryMode.CUT)
        time.sleep(0.6)
        unit.disable()
        events = wire.drain_events(0.3)
        assert not [e for e in events if e.kind == "cut_registered"]
        missed = [e for e in events if e.kind == "cut_missed"]  # and the unit says why, over the wire
        assert len(missed) == 1, [e.kind for e in events]
        assert "within 3.0 mm for 0.000 s (a cut needs 0.300 s)" in missed[0].detail, missed[0].detail
        assert "closest 50.00 mm" in missed[0].detail and missed[0].value == 0.0
        # attachment at the tip: dwelling energised for 0.3 s cuts
        wire.truth(tip, T_FLANGE_TCP, radius=0.003, dwell=0.3)
        wire.wait_event("truth", timeout_s=2.0)
        time.sleep(0.1)
        assert not [e for e in wire.drain_events() if e.kind == "cut_registered"]  # not without energy
        t_on = time.monotonic()
        seen: list = []
        while not seen and time.monotonic() - t_on < 2.0:
            unit.enable(CauteryMode.CUT)  # renew the lease like the control loop does
            seen = [e for e in wire.drain_events(0.02) if e.kind == "cut_registered"]
        assert seen, "no cut registered within 2 s"
        ev = seen[0]
        assert ev.value >= 0.3
        assert time.monotonic() - t_on >= 0.3
    finally:
        unit.disconnect()
        arm.disconnect()


@pytest.mark.parametrize("mock_kuka", [("--no-commanding", "--no-esu", "--rate", "500")], indirect=True)
def test_no_commanding_option_waits_for_rearm(mock_kuka: MockKukaProcess, wire: WireProbe) -> None:
    """``--no-commanding``: stays MONITORING_READY (commands ignored) until a rearm; ``--rate``; no ESU."""
    status = wire.subscribe_raw(wire.keys.project(ProjectTopic.CAUTERY_STATUS))
    arm = ZenohArm(session=wire.session, connect_timeout_s=5.0)
    arm.connect()
    try:
        st = arm.wait_for_state(1.0)
        assert st.sample_time == pytest.approx(2e-3)
        q0 = st.q.copy()
        time.sleep(0.6)  # longer than the start-up delay
        stream(arm, np.repeat((q0 + 0.003)[None], 20, axis=0))
        st = arm.wait_for_state(1.0)
        assert st.session_state == SessionState.MONITORING_READY
        assert float(np.max(np.abs(st.q - q0))) < 1e-12
        rearm(wire, arm)
        assert status.empty()  # --no-esu: nobody publishes cautery status
    finally:
        arm.disconnect()


def test_a_refused_sim_truth_fails_the_cell_at_once_with_the_mocks_reason(
    mock_kuka: MockKukaProcess, wire: WireProbe
) -> None:
    """The mock unit answers a truth it cannot use with ``truth_refused``: the sim cell must not open, and must
    say the mock's reason at once — not wait out the timeout and blame a missing mock."""
    from types import SimpleNamespace

    from runtime.cell import MOCK_ACK_TIMEOUT_S, CellError, _publish_truth

    bad = SimpleNamespace(
        attachment_base=np.array([math.nan, 0.0, 0.3]), frames=SimpleNamespace(T_flange_tcp=T_FLANGE_TCP)
    )
    t0 = time.monotonic()
    with pytest.raises(CellError, match="refused the sim truth") as e:
        _publish_truth(wire.session, wire.keys, bad, 7, mock_kuka.endpoint)
    assert time.monotonic() - t0 < MOCK_ACK_TIMEOUT_S  # answered, not timed out
    assert "attachment" in str(e.value) and "finite" in str(e.value)
    # and a good truth is still acknowledged afterwards (the mock kept running)
    good = SimpleNamespace(attachment_base=np.array([0.5, 0.0, 0.3]), frames=SimpleNamespace(T_flange_tcp=T_FLANGE_TCP))
    _publish_truth(wire.session, wire.keys, good, 7, mock_kuka.endpoint)


def test_the_mocks_sim_events_are_not_dropped_at_the_sender() -> None:
    """The trial's verdict waits for ``cut_registered`` and a sim cell's opening for ``truth``: both mocks
    publish their sim events from a sender thread on a BLOCK publisher (a DROP publisher gives up after the
    session's 100 µs of a full queue); the state stream stays DROP (latest wins). A check of the configuration:
    a congested queue is not produced here (the sender's behaviour is in test_sim_event_publisher.py)."""
    import zenoh

    from sim_mock.mock_esu import MockEsu, MockEsuConfig
    from sim_mock.mock_kuka import MockKuka, MockKukaConfig

    session = open_session(ZenohEndpoints(listen=(f"tcp/127.0.0.1:{free_port()}",)))
    kuka = MockKuka(session, MockKukaConfig())
    unit = MockEsu(session, MockEsuConfig())
    try:
        kuka.start()
        unit.start()
        block, drop = zenoh.CongestionControl.BLOCK, zenoh.CongestionControl.DROP
        for node in (kuka, unit):
            assert node._events is not None
            assert node._events.sink.congestion_control == block  # type: ignore[attr-defined]
        assert kuka._state_pub is not None and kuka._state_pub.congestion_control == drop
    finally:
        unit.stop()
        kuka.stop()
        session.close()  # type: ignore[no-untyped-call]


def test_a_mock_on_a_taken_endpoint_says_what_holds_it() -> None:
    """Another listener on the endpoint: the mock says so and what to do first (it printed zenoh's text alone,
    with its source paths), then zenoh's text (which a spawning cell reads); exit 1."""
    import socket
    import subprocess

    from tests.conftest import CAUTERY

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        endpoint = f"tcp/127.0.0.1:{taken.getsockname()[1]}"
        p = subprocess.run(
            [CAUTERY, "sim", "kuka", "--listen", endpoint, "--duration", "1"],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    assert p.returncode == 1, p.stderr
    lines = p.stderr.strip().splitlines()
    assert lines[0] == (
        f"mock KUKA failed: something already listens on {endpoint} — another mock (`cautery sim kuka`) or a "
        "bridge? Stop it, or give another endpoint with --listen"
    ), p.stderr
    assert "Address already in use" in lines[1], p.stderr
