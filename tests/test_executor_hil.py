"""Hardware-in-the-loop: the executor's streaming loop against the mock KUKA process over real zenoh.

One mock KUKA subprocess (``cautery sim kuka`` on a free loopback port) serves the module; the sim cell is
opened on it with the real cell factory (``runtime.cell.open_cell``), so the arm link, the cautery lease,
the e-stop subscriber and the supervisor are the production ones. A second zenoh session (the conftest
``WireProbe``) watches the wire: joint commands, cautery commands, arm states; and it publishes the e-stop.
Zenoh peers do not forward between two peers that both only connect to a third, so the probe also listens
on its own port and the cell's session connects to the mock and to the probe. Before each test the mock is
put back at its home joints and re-armed.

Two pure tests come first (no mock): the safety limits built from the config, and a property of the
joint acceleration governor. Every other test is marked ``hil``.

Loaded machine (2 cores, load average 6-12 and CPU pressure ~98 % from other jobs while this was written):
whole processes were seen to stall for 0.1-1.4 s, and the timing watchdogs then stop the motions — correctly,
but that is not the feature under test. So, except where a test is about one of them, the tests run the cell
with the loosest timing the config allows: a 1 s arm-state timeout (default 0.05 s), 1000 tolerated
consecutive deadline misses (default 10), a 0.1 rad tracking bound (default 0.02), and the mock with a 2 s
command watchdog (default 0.1 s). On an idle machine the defaults hold (see benchmarks/executor_loop.py).
"""

from __future__ import annotations

import dataclasses
import math
import os
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.cpu_affinity import AffinityStatus
from hardware.cpu_latency import CPU_LATENCY_DEVICE, CPU_LATENCY_MAX_US, CpuLatencyStatus, cpu_latency_limit
from hardware.errors import HardwareError
from hardware.kinematics import RobotKinematics
from hardware.realtime import ZENOH_CALLBACK_THREAD, RealtimeStatus, io_threads
from hardware.ros_messages import MsgType, decode, header, new
from hardware.wire_keys import ProjectTopic
from hardware.zenoh_session import ZenohEndpoints
from runtime.cell import Cell, CellError, open_cell, wait_commandable
from runtime.cell_config import CellConfig, load_cell_config
from runtime.executor import ExecutorError, joint_speed_bound
from runtime.executor.executor import (
    ExecutionResult,
    ExecutionStatus,
    Executor,
    Frame,
    JointAccelerationGovernor,
    Phase,
)
from runtime.executor.safety_limits import safety_limits_from_config
from runtime.executor.streaming_loop import CycleRecord, FaultKind
from runtime.trial.terminal_hold_key import TerminalHoldKey
from safety import MotionState, Violation, ViolationKind, predicted_stop_distance
from safety.estop import EStopSource
from tests.conftest import MockKukaProcess, WireProbe, _spawn, fifo_permitted, free_port

hil = pytest.mark.hil

FAST = {
    "rate_hz": 200.0,
    "tool_speed": 0.08,
    "tool_speed_near_tissue": 0.02,
    "near_tissue_radius": 0.01,
    "tool_acceleration": 0.5,
    "tool_jerk": 5.0,
    "retract_height": 0.03,
    "max_deadline_misses": 1000,  # see LOADED_MACHINE
}
LOADED_MACHINE = {"state_timeout": 1.0, "max_tracking_error": 0.1}
HOME_TIP_TASK = np.array([0.0, -0.3, 0.05])  # the sim cell's home joints put the tip here (task frame)
TRIAL = np.array([[0.0, -0.31, 0.045], [0.004, -0.32, 0.035]])  # a short approach near the home tip


def config(probe: WireProbe, **sections: dict[str, Any]) -> CellConfig:
    """The sim cell on the mock's and the probe's endpoints, the test settings, ``sections`` patched in."""
    base: dict[str, dict[str, Any]] = {
        "zenoh": {"connect": [probe.mk.endpoint, probe.listen_endpoint]},
        "control": dict(FAST),
        "safety": dict(LOADED_MACHINE),
        "cut": {"duration": 1.0},
    }
    for key, patch in sections.items():
        base[key] = {**base.get(key, {}), **patch}
    return load_cell_config("sim").with_overrides(**base)


@pytest.fixture(scope="module")
def mock(tmp_path_factory: pytest.TempPathFactory) -> Iterator[MockKukaProcess]:
    mk = _spawn(("--command-timeout", "2.0"), tmp_path_factory.mktemp("executor_hil"), 30.0)
    yield mk
    mk.stop()


@pytest.fixture(scope="module")
def probe(mock: MockKukaProcess) -> Iterator[WireProbe]:
    listen = f"tcp/127.0.0.1:{free_port()}"
    target = SimpleNamespace(
        endpoint=mock.endpoint,
        keys=mock.keys,
        proc=mock.proc,
        endpoints=lambda: ZenohEndpoints(connect=(mock.endpoint,), listen=(listen,)),
    )
    p = WireProbe(target)  # type: ignore[arg-type]
    p.listen_endpoint = listen  # type: ignore[attr-defined]
    yield p
    p.close()


@pytest.fixture(scope="module")
def cell(probe: WireProbe) -> Iterator[Cell]:
    with open_cell(config(probe), spawn_mock=False) as c:
        yield c


@pytest.fixture
def home(cell: Cell, probe: WireProbe, mock: MockKukaProcess) -> Cell:
    """The mock at its home joints, commanding, nothing sent yet; the e-stop latch clear."""
    if mock.proc.poll() is None:
        os.kill(mock.proc.pid, signal.SIGCONT)  # in case a test left it stopped
    if cell.estop.is_triggered:
        cell.estop.reset("test setup")
    probe.drain_events()
    probe.control("home")
    probe.control("rearm")
    probe.wait_event("rearmed", timeout_s=5.0)
    wait_commandable(cell.arm, timeout_s=5.0)
    st = cell.arm.latest_state()
    assert st is not None and st.commandable
    np.testing.assert_allclose(st.q, cell.config.robot.home_joints, atol=1e-9)
    return cell


def executor(cell: Cell, cfg: CellConfig | None = None, **kw: Any) -> Executor:
    c = cfg if cfg is not None else cell.config
    return Executor(
        cell.arm, cell.cautery, cell.kinematics, cell.urdf, cell.frames.T_base_task, c, estop=cell.estop, **kw
    )


def drain(q: queue.Queue[tuple[float, bytes]]) -> list[tuple[float, bytes]]:
    out = []
    while True:
        try:
            out.append(q.get_nowait())
        except queue.Empty:
            return out


def commands(q: queue.Queue[tuple[float, bytes]]) -> tuple[np.ndarray, np.ndarray]:
    """(arrival times [s] shape (N,), joint commands [rad] shape (N, 7)) seen on the command key."""
    items = drain(q)
    t = np.array([a for a, _ in items])
    qs = np.array([decode(MsgType.LBR_JOINT_POSITION_COMMAND, b).joint_position for _, b in items])
    qs = qs.reshape(-1, 7)
    return t, qs


def after_energy(records: list[CycleRecord], delay_s: float, act: Callable[[], None]) -> threading.Thread:
    """A daemon thread (not started) that calls ``act`` once, ``delay_s`` [s] after the first cycle in
    ``records`` with the cautery on (it gives up after 20 s)."""

    def run() -> None:
        deadline = time.monotonic() + 20.0
        first_on = math.inf
        seen = 0
        while time.monotonic() < deadline:
            n = len(records)
            for rec in records[seen:n]:
                if rec.cautery_on and first_on == math.inf:
                    first_on = rec.time
            seen = n
            if time.monotonic() - first_on > delay_s:
                act()
                return
            time.sleep(0.005)

    return threading.Thread(target=run, daemon=True)


def why(result: Any, probe: WireProbe) -> str:
    """The result's message and what the mock said meanwhile (for failure messages)."""
    events = [f"{e.kind}: {e.detail}" for e in probe.drain_events()]
    return f"{result.status.value}: {result.message}; mock events: {events}"


def tip_kinematics(cell: Cell) -> RobotKinematics:
    """The test's own kinematics (hardware package) with the cell's tool."""
    return RobotKinematics(cell.config.robot.model, cell.frames.T_flange_tcp)


def measured_tip(cell: Cell, kin: RobotKinematics) -> np.ndarray:
    st = cell.arm.latest_state()
    assert st is not None
    return kin.tcp_position(np.array(st.q))


def wait_at_rest(cell: Cell, timeout_s: float = 2.0) -> np.ndarray:
    """Measured joints once two states 50 ms apart agree within 1e-6 rad."""
    deadline = time.monotonic() + timeout_s
    st = cell.arm.latest_state()
    assert st is not None
    q_prev = np.array(st.q)
    while time.monotonic() < deadline:
        time.sleep(0.05)
        st = cell.arm.latest_state()
        assert st is not None
        q = np.array(st.q)
        if np.max(np.abs(q - q_prev)) < 1e-6:
            return q
        q_prev = q
    raise AssertionError("the arm did not come to rest")


# ------------------------------------------------------------------------------------------------- pure
def test_safety_limits_follow_the_cell_config() -> None:
    cfg = load_cell_config("sim")
    kin = RobotKinematics("med7", np.diag([1.0, 1.0, 1.0, 1.0]))
    T = np.array([[0.0, -1.0, 0.0, 0.2], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    lim = safety_limits_from_config(cfg.safety, kin.urdf, T)
    s = cfg.safety
    np.testing.assert_allclose(lim.joints.lower, kin.q_lower + math.radians(s.joint_margin_deg))
    np.testing.assert_allclose(lim.joints.upper, kin.q_upper - math.radians(s.joint_margin_deg))
    np.testing.assert_allclose(lim.joints.v_max, kin.v_max * s.joint_velocity_scale)
    assert np.all(lim.joints.a_max == s.joint_acceleration) and np.all(lim.joints.j_max == s.stop_jerk)
    assert np.all(lim.joints.max_step == s.max_step)
    assert (lim.max_tool_speed, lim.min_manipulability, lim.state_timeout) == (
        s.max_tool_speed, s.min_manipulability, s.state_timeout
    )
    assert lim.max_tracking_error == s.max_tracking_error
    assert lim.cautery_max_distance == s.cautery_max_distance
    # the box is configured in the task frame: its corners (just inside / just outside) map through T
    lo, hi = np.array(s.workspace_min), np.array(s.workspace_max)
    to_base = lambda p: T[:3, :3] @ p + T[:3, 3]  # noqa: E731
    for corner in (lo, hi, np.array([lo[0], hi[1], lo[2]])):
        inward = corner + 1e-6 * np.sign((lo + hi) / 2 - corner)
        outward = corner - 1e-3 * np.sign((lo + hi) / 2 - corner)
        assert lim.workspace.contains(to_base(inward)) and not lim.workspace.contains(to_base(outward))
    with pytest.raises(ExecutorError, match="T_base_task"):
        safety_limits_from_config(s, kin.urdf, np.diag([1.0, 1.0, -1.0, 1.0]))


@settings(max_examples=60, deadline=None)
@given(
    a_max=st.floats(0.5, 5.0),
    steps=st.lists(
        st.lists(st.floats(-0.02, 0.02, allow_nan=False), min_size=7, max_size=7), min_size=2, max_size=40
    ),
)
def test_property_governor_bounds_every_second_difference(a_max: float, steps: list[list[float]]) -> None:
    """Whatever the wanted setpoints, consecutive governed ones differ in velocity by at most a_max·dt."""
    dt = 0.005
    gov = JointAccelerationGovernor(a_max, dt)
    q = np.zeros(7)
    history = [q.copy()]
    for step in steps:
        wanted = q + np.array(step)
        q_new = gov(q, wanted)
        if len(history) >= 2:
            v_prev = (history[-1] - history[-2]) / dt
        else:
            v_prev = np.zeros(7)
        dv = (q_new - q) / dt - v_prev
        assert np.all(np.abs(dv) <= a_max * dt * (1 + 1e-9) + 1e-12)
        if np.all(np.abs((wanted - q) / dt - v_prev) <= a_max * dt):
            np.testing.assert_array_equal(q_new, wanted)  # within the bound: untouched
        history.append(q_new)
        q = q_new
    # a setpoint the governor did not produce restarts from rest
    q_other = q + 1e-3
    out = gov(q_other, q_other + 1.0)
    assert np.all(np.abs((out - q_other) / dt) <= a_max * dt * (1 + 1e-9))


# ------------------------------------------------------------------------------------------------ reach
@hil
def test_reaches_a_set_of_waypoints_within_1mm(home: Cell, probe: WireProbe) -> None:
    cell = home
    kin = tip_kinematics(cell)
    cmd_q = probe.subscribe_raw(probe.keys.command)
    targets = [(0.03, -0.33, 0.07), (-0.04, -0.37, 0.045), (0.01, -0.34, 0.06)]
    sent = 0
    with executor(cell) as ex:
        for i, p in enumerate(targets):
            r = ex.move_to(p, Frame.TASK)
            assert r.status is ExecutionStatus.DONE, why(r, probe)
            # the first motion is built by the loop (it was not streaming yet); the next ones before submit,
            # from the setpoint the loop holds, and the loop runs them as built (it still held that setpoint)
            assert ex.prebuilt_taken is (None if i == 0 else True)
            target_base = cell.frames.task_to_base(np.array(p))
            err = float(np.linalg.norm(measured_tip(cell, kin) - target_base))
            assert err < 1e-3, f"task target {p}: measured tip {err * 1e3:.3f} mm away"
            assert r.final_tip_error < 1e-3 and r.ok
            assert r.preflight is not None and r.preflight.ok
            sent += r.setpoints_sent
        # a base-frame target, through an intermediate point (passed within the blend radius)
        base_target = np.array([0.52, 0.03, 0.06])
        r = ex.move_to([[0.55, 0.0, 0.08], base_target], Frame.BASE)
        assert r.status is ExecutionStatus.DONE, why(r, probe)
        assert float(np.linalg.norm(measured_tip(cell, kin) - base_target)) < 1e-3
        sent += r.setpoints_sent
        assert not ex.events, ex.events
    # read once the loop thread has ended: while it runs, each call sees the cycles done by then
    timing = ex.loop.timing()
    wakes, periods = ex.loop.wake_times(), ex.loop.period_times()
    gil_waits = ex.loop.gil_wait_times()  # the pacer's ring, one entry per cycle like the loop's own
    t, qs = commands(cmd_q)
    # they went over the wire (DROP congestion control may lose a few)
    assert len(qs) >= 0.98 * sent > 0, f"{len(qs)} of {sent} setpoints seen on the wire; {timing.summary()}"
    assert timing.cycles > 0 and timing.compute_p50 > 0.0
    # each cycle's wake on the system-wide monotonic clock, its period ending there (the benchmark matches
    # them against another process's stalls)
    assert wakes.size == periods.size == gil_waits.size == min(timing.cycles, ex.loop.settings.history)
    assert np.all(gil_waits >= 0.0) and timing.gil_wait_max == float(gil_waits.max())
    assert np.all(np.diff(wakes) > 0.0) and wakes[-1] <= time.monotonic()
    np.testing.assert_allclose(np.diff(wakes), periods[1:], rtol=0.0, atol=1e-9)


@hil
def test_a_first_motion_that_starts_long_after_the_last_state_read_is_not_stopped_as_stale(
    home: Cell, probe: WireProbe, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The arm link reads its state from a ring and stamps it with its previous read (a lower bound of the
    arrival): after a pause in reading longer than the watchdog's timeout — here a dry run of 0.3 s between
    the executor's last read and the loop's first cycle, as a trial's 14-waypoint approach takes — the first
    cycle must still see a fresh state (the loop waits for one before its first cycle), not stop on a stale one.
    With a tight state timeout (0.2 s), not the loaded-machine 1 s of the other tests: still shorter than the
    0.3 s pause, so without that wait the first cycle's state is stale and the motion stops; not the sim cell's
    0.1 s, which a stall of the shared CI machine (100-300 ms) during the rest of the move would trip."""
    cell = home
    cfg = config(probe, safety={"state_timeout": 0.2})
    slow_preflight = Executor._preflight

    def preflight(self: Executor, *args: Any, **kwargs: Any) -> Any:
        time.sleep(0.3)  # nothing reads the arm's state meanwhile (longer than the 0.2 s timeout)
        return slow_preflight(self, *args, **kwargs)

    monkeypatch.setattr(Executor, "_preflight", preflight)
    with executor(cell, cfg) as ex:
        r = ex.move_to((0.01, -0.31, 0.05), Frame.TASK)
    assert r.status is ExecutionStatus.DONE, why(r, probe)
    assert not ex.events, ex.events


@hil
def test_a_second_motion_call_while_one_runs_is_refused_and_the_first_completes(home: Cell, probe: WireProbe) -> None:
    # the first source of a chain is built on the executor's drive in the caller's thread: two callers at once
    # would share it with the loop, so the second is refused before anything is built or sent
    with executor(home) as ex:
        assert ex.move_to((0.0, -0.35, 0.06), Frame.TASK).status is ExecutionStatus.DONE  # the loop streams
        results: list[ExecutionResult] = []
        t = threading.Thread(target=lambda: results.append(ex.move_to((0.03, -0.36, 0.06), Frame.TASK)))
        t.start()
        deadline = time.monotonic() + 5.0
        while not ex.loop.busy and time.monotonic() < deadline:  # the first call's chain is running
            time.sleep(0.001)
        assert ex.loop.busy
        sent = ex.loop.sent
        second = ex.move_to((-0.03, -0.36, 0.06), Frame.TASK)
        assert second.status is ExecutionStatus.REFUSED and "another motion call" in second.message
        assert second.setpoints_sent == 0
        t.join(timeout=30.0)
        assert results and results[0].status is ExecutionStatus.DONE, why(results[0], probe)
        assert ex.loop.sent > sent and ex.prebuilt_taken is True


@hil
def test_the_cyclic_gc_is_off_while_the_loop_streams_a_motion(home: Cell, probe: WireProbe) -> None:
    import gc

    cycles: list[tuple[str, bool]] = []  # (running source's label, collector enabled) per cycle
    with executor(home, on_cycle=lambda rec: cycles.append((rec.label, gc.isenabled()))) as ex:
        assert gc.isenabled()
        r = ex.move_to((0.02, -0.34, 0.06), Frame.TASK)
        assert r.status is ExecutionStatus.DONE, why(r, probe)
        assert gc.isenabled()  # restored after the motion
        assert gc.get_freeze_count() > 0  # the heap stays frozen while the thread streams the hold
        full: list[float] = []  # a full collection now would stall the hold stream

        def on_gc(phase: str, info: dict[str, int]) -> None:
            if phase == "start" and info["generation"] == 2:
                full.append(time.monotonic())

        gc.callbacks.append(on_gc)
        try:
            r2 = ex.move_to((-0.02, -0.36, 0.06), Frame.TASK)  # a second motion: the thread streams already
        finally:
            gc.callbacks.remove(on_gc)
        assert r2.status is ExecutionStatus.DONE, why(r2, probe)
        assert full == [], f"{len(full)} full collections ran while the control thread streamed"
    assert gc.get_freeze_count() == 0  # released once the thread has ended
    moving = [on for label, on in cycles if label == Phase.MOVE.value]
    assert len(moving) >= 0.9 * (r.setpoints_sent + r2.setpoints_sent) > 0
    assert not any(moving), f"{sum(moving)} motion cycles ran with the GC enabled (a pass could stall them)"


@hil
def test_the_control_thread_alone_runs_at_the_configured_realtime_priority(home: Cell, probe: WireProbe) -> None:
    policies: list[tuple[int, int]] = []  # (policy, priority) the kernel reports for the loop thread, per cycle
    main_before = os.sched_getscheduler(0)

    def on_cycle(rec: CycleRecord) -> None:
        policies.append((os.sched_getscheduler(0), os.sched_getparam(0).sched_priority))

    def kernel_says(tid: int) -> tuple[int, int] | None:
        """(policy without the reset-on-fork flag, priority) of thread ``tid``; None once it has ended."""
        try:
            policy = os.sched_getscheduler(tid) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
            return policy, os.sched_getparam(tid).sched_priority
        except ProcessLookupError:
            return None

    control = {"realtime_priority": 45, "io_thread_priority": 44}
    io_before = {tid: kernel_says(tid) for tid in io_threads()}
    with executor(home, config(probe, control=control), on_cycle=on_cycle) as ex:
        r = ex.move_to((0.01, -0.31, 0.05), Frame.TASK)
        assert r.status is ExecutionStatus.DONE, why(r, probe)
        sched = ex.loop.scheduling
        assert r.timing.scheduling == sched.summary()
        io = ex.loop.io_threads
        while_streaming = {} if io is None else {tid: kernel_says(tid) for tid in io.raised}
        io_line = r.timing.io_scheduling
    assert policies
    assert sched.status is (RealtimeStatus.APPLIED if fifo_permitted() else RealtimeStatus.NOT_PERMITTED), sched
    if sched.status is RealtimeStatus.APPLIED:
        assert set(policies) == {(os.SCHED_FIFO, 45)}
        # the cell's I/O threads (the arm state's callback thread, the cautery keep-alive) ran at 44 meanwhile
        assert io is not None and not io.refused, io
        assert io_line == io.summary()
        names = set(io.raised.values())
        assert any(n.endswith(ZENOH_CALLBACK_THREAD) for n in names) and any(n.startswith("rx-") for n in names)
        assert "cautery-keepalive" in names  # holds the lock the loop takes to renew the cautery's lease
        assert {v for v in while_streaming.values() if v is not None} == {(os.SCHED_FIFO, 44)}
        for tid, was in io.previous.items():  # and are back at their own policy once the loop has ended
            now = kernel_says(tid)
            assert now is None or now == was == io_before.get(tid, was), (tid, now, was)
    else:  # refused by this machine: the loop ran anyway, at the default policy, and says why
        assert sched.status is RealtimeStatus.NOT_PERMITTED and sched.detail
        assert {p for p, _ in policies} == {main_before}
        assert io is None  # never I/O threads above a default-policy loop
    assert os.sched_getscheduler(0) == main_before  # only the control thread and the I/O threads are raised


@hil
def test_a_loop_without_realtime_priority_leaves_the_io_threads_alone(home: Cell, probe: WireProbe) -> None:
    with executor(home, config(probe, control={"realtime_priority": None})) as ex:
        r = ex.move_to((0.01, -0.31, 0.05), Frame.TASK)
        assert r.status is ExecutionStatus.DONE, why(r, probe)
        found = io_threads()
        during = {tid: os.sched_getscheduler(tid) for tid in found}
        assert ex.loop.io_threads is None and "not real-time" in r.timing.io_scheduling
    assert "cautery-keepalive" in found.values()
    assert during and set(during.values()) == {os.SCHED_OTHER}


@hil
def test_the_control_thread_alone_runs_on_the_configured_cpu(home: Cell, probe: WireProbe) -> None:
    seen: list[frozenset[int]] = []  # the CPUs the kernel lets the loop thread run on, per cycle
    main_before = os.sched_getaffinity(0)

    def on_cycle(rec: CycleRecord) -> None:
        if len(seen) < 50:
            seen.append(frozenset(os.sched_getaffinity(0)))

    last = max(main_before)
    with executor(home, config(probe, control={"cpu": "last"}), on_cycle=on_cycle) as ex:
        r = ex.move_to((0.01, -0.31, 0.05), Frame.TASK)
        assert r.status is ExecutionStatus.DONE, why(r, probe)
        pinned = ex.loop.cpu_affinity
        loop_tid = next(t.native_id for t in threading.enumerate() if t.name == "cautery-control-loop")
        others = {}  # every other thread of this process, zenoh's among them: none inherited the pin
        for task in os.listdir("/proc/self/task"):
            if int(task) != loop_tid:
                try:
                    others[int(task)] = frozenset(os.sched_getaffinity(int(task)))
                except ProcessLookupError:  # ended meanwhile
                    pass
        assert r.timing.cpu_affinity == pinned.summary()
    assert len(seen) == 50
    if len(main_before) >= 2:
        assert pinned.status is AffinityStatus.APPLIED and pinned.cpu == last
        assert set(seen) == {frozenset({last})}
    else:  # one CPU: nothing to keep apart, the thread is left where it is
        assert pinned.status is AffinityStatus.NOT_REQUESTED and set(seen) == {frozenset(main_before)}
    assert os.sched_getaffinity(0) == main_before  # only the control thread is pinned
    assert others and set(others.values()) == {frozenset(main_before)}, others


@hil
def test_a_control_cpu_the_kernel_refuses_is_reported_and_the_loop_runs_anyway(
    home: Cell, probe: WireProbe, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level("WARNING", logger="runtime.executor.streaming_loop"):
        with executor(home, config(probe, control={"cpu": 4095})) as ex:  # no such CPU here
            r = ex.move_to((0.01, -0.31, 0.05), Frame.TASK)
            assert r.status is ExecutionStatus.DONE, why(r, probe)
            refused = ex.loop.cpu_affinity
    assert refused.status is AffinityStatus.UNAVAILABLE and "CPU 4095 unavailable" in r.timing.cpu_affinity
    assert any("CPU 4095 unavailable" in rec.getMessage() for rec in caplog.records), caplog.text


@hil
def test_the_loop_holds_the_cpu_wake_up_latency_while_it_streams_and_releases_it_at_close(
    home: Cell, probe: WireProbe
) -> None:
    limits: list[int | None] = []  # the kernel's limit in force, read from the loop thread in its first cycles
    before = cpu_latency_limit()

    def on_cycle(rec: CycleRecord) -> None:
        if len(limits) < 20:
            limits.append(cpu_latency_limit())

    # 37 µs: not a limit anything else here asks for, and one that text instead of binary would misstate (0x37)
    with executor(home, config(probe, control={"cpu_latency_us": 37}), on_cycle=on_cycle) as ex:
        r = ex.move_to((0.01, -0.31, 0.05), Frame.TASK)
        assert r.status is ExecutionStatus.DONE, why(r, probe)
        held = ex.loop.cpu_latency
        assert r.timing.cpu_latency == held.summary()
    assert len(limits) == 20
    if os.access(CPU_LATENCY_DEVICE, os.W_OK):
        assert held.status is CpuLatencyStatus.APPLIED and held.limit_us == 37
        assert all(x is not None and x <= 37 for x in limits), limits  # ours, or a lower one of another process
        if before == CPU_LATENCY_MAX_US:  # no other process held a limit: ours was the one in force
            assert set(limits) == {37}
            assert cpu_latency_limit() == CPU_LATENCY_MAX_US  # and it was released once the loop had ended
    else:  # refused by this machine: the loop ran anyway, and says why
        assert held.status in (CpuLatencyStatus.NOT_PERMITTED, CpuLatencyStatus.UNSUPPORTED) and held.detail


@hil
@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")  # the loop thread's end
def test_an_exception_escaping_the_cycle_mid_cut_turns_the_cautery_off_at_once(home: Cell, probe: WireProbe) -> None:
    """The arm link raises while the electrode is energised (outside the cycle's own handlers): the loop
    thread ends, and requests the cautery off before it does — not only when the unit's lease runs out."""
    cell = home
    records: list[CycleRecord] = []
    caut_q = probe.subscribe_raw(probe.keys.project(ProjectTopic.CAUTERY_COMMAND))
    boom = threading.Event()
    raised_at: list[float] = []

    class BreakingArm:
        def __getattr__(self, name: str) -> Any:
            return getattr(cell.arm, name)

        def latest_state(self) -> Any:
            if boom.is_set() and threading.current_thread().name == "cautery-control-loop":
                raised_at.append(time.monotonic())
                raise RuntimeError("arm link driver crashed (test)")
            return cell.arm.latest_state()

    def break_when_energised() -> None:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            on = [rec.time for rec in list(records) if rec.cautery_on]
            if on and time.monotonic() - on[0] > 0.3:
                boom.set()
                return
            time.sleep(0.005)

    cfg = config(probe, cut={"duration": 2.0})
    th = threading.Thread(target=break_when_energised, daemon=True)
    arm = BreakingArm()
    interval = sys.getswitchinterval()
    with Executor(
        arm,  # type: ignore[arg-type]
        cell.cautery, cell.kinematics, cell.urdf, cell.frames.T_base_task, cfg,
        estop=cell.estop, operator_enable=lambda: True, on_cycle=records.append,
    ) as ex:
        th.start()
        r = ex.execute(TRIAL)
        th.join(5.0)
        assert raised_at, "the test never saw the cautery on"
        assert r.status is ExecutionStatus.FAULT, why(r, probe)
        assert "stopped before the motion completed" in r.message
        assert not ex.loop.cautery_on
        assert sys.getswitchinterval() == interval  # the dying thread put the process's interval back
        time.sleep(0.1)
        caut = [(t, decode(MsgType.CAUTERY_COMMAND, b).enable) for t, b in drain(caut_q)]
    on = [t for t, en in caut if en and t < raised_at[0]]
    off = [t for t, en in caut if not en and t >= raised_at[0]]
    assert on, "energy was on before the exception"
    # well within the lease (0.25 s): the dying loop thread's own off, not the keep-alive's lease expiry
    assert off and off[0] - raised_at[0] < 0.1, (off[:1], raised_at[0])


class HookedArm:
    """The cell's arm with what these tests need around it: sends that raise (1-based call numbers in
    ``fail``), a hook after each send that went out (``after(call)``), a lag added to the measured joints
    [rad] shape (7,); every send that went out is kept (``sent``) and every call counted (``calls``)."""

    def __init__(self, cell: Cell, fail: set[int] | None = None, after: Callable[[int], None] | None = None):
        self.cell, self.fail, self.after = cell, fail or set(), after
        self.calls = 0
        self.sent: list[np.ndarray] = []
        self.lag = np.zeros(7)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.cell.arm, name)

    def latest_state(self) -> Any:
        st = self.cell.arm.latest_state()
        return st if st is None or not self.lag.any() else dataclasses.replace(st, q=st.q + self.lag)

    def send_joint_position(self, q: np.ndarray) -> None:
        self.calls += 1
        if self.calls in self.fail:
            raise HardwareError("ZenohArm: publishing the command failed (test)")
        self.cell.arm.send_joint_position(q)
        self.sent.append(np.array(q))
        if self.after is not None:
            self.after(self.calls)


def hooked_executor(cell: Cell, probe: WireProbe, arm: HookedArm) -> Executor:
    """An executor of the test config streaming through ``arm``, no operator enable."""
    return Executor(
        arm,  # type: ignore[arg-type]
        cell.cautery, cell.kinematics, cell.urdf, cell.frames.T_base_task, config(probe),
        estop=cell.estop, operator_enable=lambda: False,
    )  # fmt: skip


@hil
def test_the_stop_after_a_failed_send_continues_from_what_the_arm_was_sent(home: Cell, probe: WireProbe) -> None:
    """The arm link raises on one send mid-approach. The stop that follows starts from the last setpoint that
    went out — the stream the arm receives stays within the acceleration limit across the failure. (Started
    from the setpoint that failed, the stop's first row would sit two steps from the arm's last command: for
    one period the arm would be asked for twice its velocity.)"""
    fail_at = 120  # 0.6 s into the approach at 200 Hz: the joints are moving
    arm = HookedArm(home, fail={fail_at})
    with hooked_executor(home, probe, arm) as ex:
        r = ex.move_to((0.05, -0.42, 0.06), Frame.TASK)
        dt, a_max = ex.dt, ex.supervisor.limits.joints.a_max
    assert r.status is ExecutionStatus.FAULT, why(r, probe)
    assert "publishing the command failed" in r.message
    assert arm.calls > fail_at + 3 and r.stop is not None and r.stop.rows > 3  # the stop went out after it
    q = np.array(arm.sent)
    qd = np.diff(q, axis=0) / dt
    k = fail_at - 1  # the first row of the stop is sent[k]: between sent[k-1] and it, one period
    assert np.abs(qd[k - 2]).max() > 0.02, "the arm was not moving when the send failed"
    qdd = np.diff(qd, axis=0) / dt
    assert np.all(np.abs(qdd) <= a_max * (1 + 1e-6) + 1e-9), (np.abs(qdd).max(axis=0), a_max)


def _sent_within_limits(sent: list[np.ndarray], dt: float, a_max: np.ndarray) -> None:
    """The stream the arm received: moving at some point, every second difference within ``a_max``."""
    q = np.array(sent)
    qd = np.diff(q, axis=0) / dt
    assert np.abs(qd).max() > 0.02, "the arm was never moving"
    qdd = np.diff(qd, axis=0) / dt
    assert np.all(np.abs(qdd) <= a_max * (1 + 1e-6) + 1e-9), (np.abs(qdd).max(axis=0), a_max)


@hil
@pytest.mark.parametrize("cause", ["abort", "failed send"])
def test_a_stop_whose_first_row_cannot_be_sent_ends_the_stream(home: Cell, probe: WireProbe, cause: str) -> None:
    """A fault mid-approach (an abort, or a send that raised) and then the stop's first row cannot be sent
    either: the loop stops sending (the arm's command watchdog stops the arm) and keeps the fault. It planned
    the stop again from the row the arm never got and sent the next one in the same cycle — two steps from the
    arm's last command (twice the velocity for one period) — or, the second send raising inside the fault
    path, its thread died with the loop left busy."""
    at = 120  # 0.6 s into the approach at 200 Hz: the joints are moving
    ex_ref: list[Executor] = []

    def abort_at(call: int) -> None:
        if cause == "abort" and call == at:
            ex_ref[0].abort("operator abort (test)")  # the next cycle's fault path: the stop's first row

    arm = HookedArm(home, fail={at + 1} if cause == "abort" else {at, at + 1}, after=abort_at)
    with hooked_executor(home, probe, arm) as ex:
        ex_ref.append(ex)
        r = ex.move_to((0.05, -0.42, 0.06), Frame.TASK)
        dt, a_max = ex.dt, ex.supervisor.limits.joints.a_max
        assert isinstance(ex.loop.exit_error, HardwareError), ex.loop.exit_error
        assert not ex.loop.cautery_on
        with pytest.raises(ExecutorError, match=r"has stopped sending .*nothing to reset — open a new one"):
            ex.reset("operator (test)")  # at once: it waited its whole timeout for a stop that cannot end
    assert r.status in (ExecutionStatus.FAULT, ExecutionStatus.ABORTED), why(r, probe)
    assert r.fault is not None
    assert arm.calls == at + 1, arm.calls  # nothing was sent, or tried, after the stop's row that failed
    _sent_within_limits(arm.sent, dt, a_max)


@hil
def test_a_supervisor_tripped_from_another_thread_gets_a_jerk_limited_stop(home: Cell, probe: WireProbe) -> None:
    """``SetpointSupervisor.trip`` from outside the loop mid-approach: the loop runs its fault path on the
    next cycle — the fault kept, a stop planned and streamed within the acceleration limit. It held at the last
    setpoint at once (a velocity step: 0.6 rad/s to 0 in one period), with no fault and no stop recorded."""
    at = 120
    tripped = threading.Event()
    ex_ref: list[Executor] = []
    arm = HookedArm(home, after=lambda call: tripped.set() if call == at else None)

    def trip() -> None:
        if tripped.wait(20.0):
            v = Violation(ViolationKind.INTERLOCK, 1.0, 0.0, None, "found by another thread (test)")
            ex_ref[0].supervisor.trip(v, time.monotonic())

    th = threading.Thread(target=trip, daemon=True)
    with hooked_executor(home, probe, arm) as ex:
        ex_ref.append(ex)
        th.start()
        r = ex.move_to((0.05, -0.42, 0.06), Frame.TASK)
        th.join(5.0)
        dt, a_max = ex.dt, ex.supervisor.limits.joints.a_max
    assert tripped.is_set()
    assert r.status is ExecutionStatus.STOPPED_SAFETY, why(r, probe)
    assert r.fault is not None and r.fault.kind is FaultKind.SAFETY
    assert r.fault.violations[0].message == "found by another thread (test)"
    assert r.stop is not None and r.stop.rows > 3 and np.abs(r.stop.qd_start).max() > 0.02
    assert arm.calls > at + r.stop.rows - 2  # the stop's rows went out
    _sent_within_limits(arm.sent, dt, a_max)


@hil
def test_after_a_reset_the_loop_streams_its_hold_not_the_measured_joints(home: Cell, probe: WireProbe) -> None:
    """An abort mid-approach, the stop held; the measured joints now lag the hold by more than a step (within
    the tracking bound). After the operator's reset the loop streams the hold position — the arm's last
    command — and nothing faults; it streamed the measured joints (a jump of the gap in one period)."""
    ex_ref: list[Executor] = []
    arm = HookedArm(home, after=lambda call: ex_ref[0].abort("operator abort (test)") if call == 120 else None)
    with hooked_executor(home, probe, arm) as ex:
        ex_ref.append(ex)
        r = ex.move_to((0.05, -0.42, 0.06), Frame.TASK)
        assert r.status is ExecutionStatus.ABORTED, why(r, probe)
        hold = ex.supervisor.hold_position
        assert hold is not None and ex.loop.running
        bound = ex.supervisor.limits.max_tracking_error
        arm.lag[1] = 1.5 * bound  # not where it was held: refused, nothing reset (it reset, then faulted at once)
        time.sleep(0.05)
        with pytest.raises(ExecutorError, match=r"reset refused: joint 1 is measured .* from the hold position"):
            ex.reset("operator: resumed (test)")
        assert ex.supervisor.mode.value == "hold" and ex.loop.fault is not None
        arm.lag[1] = 3.0 * float(ex.supervisor.limits.joints.max_step[1])
        assert arm.lag[1] < bound
        time.sleep(0.05)
        ex.reset("operator: resumed (test)")
        n = len(arm.sent)
        time.sleep(0.2)
        assert ex.loop.fault is None, ex.loop.fault
        after = np.array(arm.sent[n:])
        assert len(after) > 10
        np.testing.assert_allclose(after, np.broadcast_to(hold, after.shape), atol=1e-12)
        arm.lag[:] = 0.0


# ----------------------------------------------------------------------------------------------- e-stop
@hil
def test_estop_mid_cut_cautery_off_within_one_cycle_and_arm_stops_within_its_stopping_distance(
    home: Cell, probe: WireProbe
) -> None:
    cell = home
    cfg = config(probe, cut={"duration": 2.0, "amplitude": 0.006})
    records: list[CycleRecord] = []
    caut_q = probe.subscribe_raw(probe.keys.project(ProjectTopic.CAUTERY_COMMAND))
    published: list[float] = []

    def estop() -> None:
        msg = new(MsgType.ESTOP, header=header(time.time()), source="operator", reason="test e-stop")
        published.append(time.monotonic())
        probe.publish(probe.keys.project(ProjectTopic.ESTOP), MsgType.ESTOP, msg)

    th = after_energy(records, 0.6, estop)  # mid-cut, the tip moving left/right
    # when the latch became visible: its listeners run right after it is set, and its record's time is read
    # before that (the triggering thread — zenoh's, below the loop's priority — can lose the interpreter lock
    # in between, and a cycle that began in that gap cannot have seen it)
    visible: list[float] = []
    cell.estop.add_listener(lambda rec: visible.append(time.monotonic()))
    with executor(cell, cfg, operator_enable=lambda: True, on_cycle=records.append) as ex:
        th.start()
        r = ex.execute(TRIAL)
        th.join(5.0)
        assert published, "the test never saw the cautery on"
        assert r.status is ExecutionStatus.ESTOP, why(r, probe)
        assert r.phase_reached is Phase.CUT
        assert r.fault is not None and r.fault.kind is FaultKind.ESTOP
        assert r.fault.message.startswith("estop: e-stop from zenoh: ") and "estop: estop" not in r.message, r.message
        ev = [e for e in r.events if e.violation.kind is ViolationKind.ESTOP]
        assert ev and ev[0].violation.value == 1.0 and ev[0].violation.bound == 0.0 and ev[0].phase == "cut"
        # cautery off within one cycle: the first cycle that began after the latch has energy off
        latch = cell.estop.record
        assert latch is not None and visible and visible[0] >= latch.time
        before = [rec for rec in records if rec.time < latch.time]
        gap = [rec for rec in records if latch.time <= rec.time < visible[0]]  # began before it could be seen
        after = [rec for rec in records if rec.time >= visible[0]]
        assert any(rec.cautery_on for rec in before[-3:]), "energy was on when the e-stop arrived"
        assert len(gap) <= 1, [(rec.label, rec.cautery_on, rec.compute) for rec in gap]
        first_stop = gap[0] if gap and gap[0].label == "stop" else after[0]
        assert not first_stop.cautery_on and first_stop.label == "stop"
        assert first_stop.time - latch.time <= 2.5 / cfg.control.rate_hz + 0.02  # within one cycle of being seen
        assert all(not rec.cautery_on for rec in after)
        # ... and on the wire: an off command well within the ESU lease (0.25 s)
        caut = [(t, decode(MsgType.CAUTERY_COMMAND, b).enable) for t, b in drain(caut_q)]
        off = [t for t, en in caut if not en and t >= published[0]]
        assert off and off[0] - published[0] < 0.1
        assert all(not en for t, en in caut if t > off[0])
        # the arm stopped within its jerk-limited stopping distance (from the last accepted state)
        stop = r.stop
        assert stop is not None
        predicted = predicted_stop_distance(
            MotionState(stop.q_start, stop.qd_start, stop.qdd_start), ex.limits.joints
        )
        assert np.max(np.abs(stop.qd_start)) > 1e-3, "the arm was not moving: nothing to stop"
        q_rest = wait_at_rest(cell)
        travelled = q_rest - stop.q_start
        assert np.all(np.abs(travelled) <= np.abs(predicted) + 1e-4), (travelled, predicted)
        np.testing.assert_allclose(stop.planned_distance, predicted, atol=1e-6)
        last = ex.loop.last_sent
        assert last is not None
        np.testing.assert_allclose(q_rest, last, atol=1e-5)  # at rest on the hold position
    assert r.cautery_on_time > 0.5


@hil
def test_a_link_that_degrades_mid_cut_turns_the_cautery_off_and_stops(home: Cell, probe: WireProbe) -> None:
    """The arm reports connection quality FAIR while its session is still COMMANDING_ACTIVE (a link degrading
    before the controller leaves commanding): the supervisor stops on the quality itself, cautery off first."""
    cell = home
    cfg = config(probe, cut={"duration": 2.0, "amplitude": 0.006})
    records: list[CycleRecord] = []
    sent: list[float] = []

    def degrade() -> None:
        sent.append(time.monotonic())
        probe.control("degrade_link")

    th = after_energy(records, 0.4, degrade)
    with executor(cell, cfg, operator_enable=lambda: True, on_cycle=records.append) as ex:
        th.start()
        r = ex.execute(TRIAL)
        th.join(5.0)
    assert sent, "the test never saw the cautery on"
    assert r.status is ExecutionStatus.STOPPED_SAFETY, why(r, probe)
    assert r.phase_reached is Phase.CUT
    assert r.fault is not None and r.fault.kind is FaultKind.SAFETY
    v = r.fault.violations[0]
    assert v.kind is ViolationKind.CONNECTION_QUALITY and (v.value, v.bound) == (1.0, 2.0), r.fault.violations
    assert {x.kind for x in r.fault.violations} <= {ViolationKind.CONNECTION_QUALITY}  # the session was unchanged
    assert r.fault.time - sent[0] < 0.2  # within a few cycles of the state that said so
    after = [rec for rec in records if rec.time >= r.fault.time]
    assert after and all(not rec.cautery_on for rec in after)
    assert r.stop is not None and r.stop.rows >= 1
    assert 0.3 < r.cautery_on_time < 2.0


# ------------------------------------------------------------------------------------------ abort, reset
@hil
def test_abort_from_another_thread_stops_safely_and_a_reset_resumes(home: Cell, probe: WireProbe) -> None:
    cell = home
    kin = tip_kinematics(cell)
    cmd_q = probe.subscribe_raw(probe.keys.command)
    with executor(cell) as ex:

        def abort_mid_motion() -> None:
            # 300 setpoints (≈ 0.3 s) into the motion, however long the set-up took on a loaded machine
            for _ in range(300):
                cmd_q.get(timeout=30.0)
            ex.abort("operator pressed Ctrl-C")

        aborter = threading.Thread(target=abort_mid_motion, daemon=True)
        aborter.start()
        r = ex.move_to((0.05, -0.42, 0.06), Frame.TASK)
        aborter.join(timeout=5.0)
        assert r.status is ExecutionStatus.ABORTED, why(r, probe)
        assert r.fault is not None and r.fault.kind is FaultKind.ABORT
        assert r.fault.message == "abort: operator pressed Ctrl-C", r.fault.message  # the kind named once
        assert r.stop is not None and np.max(np.abs(r.stop.qd_start)) > 1e-3  # stopped from motion
        q_rest = wait_at_rest(cell)
        assert np.all(np.abs(q_rest - r.stop.q_start) <= np.abs(r.stop.planned_distance) + 1e-4)
        refused = ex.move_to((0.0, -0.33, 0.06), Frame.TASK)
        assert refused.status is ExecutionStatus.REFUSED and refused.setpoints_sent == 0  # until a reset
        ex.reset("test: operator acknowledged the abort")
        r2 = ex.move_to((0.0, -0.33, 0.06), Frame.TASK)
        assert r2.status is ExecutionStatus.DONE, why(r2, probe)
        target = cell.frames.task_to_base(np.array([0.0, -0.33, 0.06]))
        assert np.linalg.norm(measured_tip(cell, kin) - target) < 1e-3


def test_abort_before_the_first_setpoint_ends_promptly_with_nothing_sent(home: Cell, probe: WireProbe) -> None:
    """Ctrl-C can land between the plan's confirmation and the loop's first cycle: the loop then trips with
    no setpoint ever accepted (no hold position). It must settle and report the abort — not wait forever
    (a regression: its settle clock restarted every cycle while the hold position was unknown)."""
    cell = home
    cmd_q = probe.subscribe_raw(probe.keys.command)
    with executor(cell) as ex:
        ex.abort("operator pressed Ctrl-C before the motion")
        t0 = time.monotonic()
        r = ex.move_to((0.05, -0.42, 0.06), Frame.TASK, timeout=30.0)
        took = time.monotonic() - t0
        assert r.status is ExecutionStatus.ABORTED, why(r, probe)
        assert r.setpoints_sent == 0 and ex.loop.sent == 0
        assert not ex.loop.busy
        assert took < 5.0, f"the abort took {took:.1f} s to settle"
    time.sleep(0.3)
    assert drain(cmd_q) == [], "commands reached the wire after an abort"


@hil
def test_a_timeout_shorter_than_the_motion_is_refused_before_anything_is_sent(home: Cell, probe: WireProbe) -> None:
    """``cautery move --timeout 0.01`` started the motion and stopped it part way ("did not complete within
    0.0 s"); the dry run knows how long it takes, so such a motion is not started."""
    cell = home
    cmd_q = probe.subscribe_raw(probe.keys.command)
    with executor(cell) as ex:
        r = ex.move_to((0.05, -0.42, 0.06), Frame.TASK, timeout=0.01)
        assert r.status is ExecutionStatus.REFUSED and r.setpoints_sent == 0 and ex.loop.sent == 0, why(r, probe)
        assert "longer than the timeout 0.01 s: it would be stopped part way" in r.message
    time.sleep(0.3)
    assert drain(cmd_q) == [], "commands reached the wire"


# ------------------------------------------------------------------------------------------- stale state
@hil
def test_arm_state_stops_arriving_stops_the_motion(
    home: Cell, probe: WireProbe, mock: MockKukaProcess
) -> None:
    cell = home
    stopped_at: list[float] = []

    box: dict[str, Executor] = {}

    def freeze_mock() -> None:  # mid-motion: once 50 setpoints have gone out (not after a fixed delay: on a
        deadline = time.monotonic() + 20.0  # loaded machine the motion may not have started by then)
        while time.monotonic() < deadline and box["ex"].loop.sent < 50:
            time.sleep(0.002)
        stopped_at.append(time.monotonic())
        os.kill(mock.proc.pid, signal.SIGSTOP)

    # the state watchdog is the safeguard under test: a tracking-error bound loose enough not to fire first
    # (the commanded joints run away from the frozen measured ones), a state timeout near the default
    cfg = config(probe, safety={"state_timeout": 0.2, "max_tracking_error": 0.5})
    th = threading.Thread(target=freeze_mock, daemon=True)
    try:
        with executor(cell, cfg) as ex:
            box["ex"] = ex
            th.start()
            r = ex.move_to((0.05, -0.42, 0.06), Frame.TASK)
            th.join(2.0)
    finally:
        os.kill(mock.proc.pid, signal.SIGCONT)
    assert stopped_at, "the mock was never frozen"
    assert r.status is ExecutionStatus.STOPPED_SAFETY, why(r, probe)
    assert r.fault is not None and r.fault.kind is FaultKind.SAFETY
    v = r.fault.violations[0]
    assert v.kind is ViolationKind.STALE_STATE
    timeout = cfg.safety.state_timeout
    assert v.bound == timeout and v.value > timeout
    assert r.fault.time - stopped_at[0] < timeout + 0.15  # by the watchdog, not at the end of the motion
    assert r.stop is not None and r.stop.rows >= 1  # the jerk-limited stop ran (open loop: no state)
    assert r.cautery_on_time == 0.0


@hil
def test_an_arm_that_sends_no_state_while_awaited_is_a_cell_error(home: Cell, mock: MockKukaProcess) -> None:
    """Preflight waits for a commandable arm: an arm that stops publishing then is refused as the cell's error
    (a trial reports it as a preflight refusal, not as an internal fault)."""
    os.kill(mock.proc.pid, signal.SIGSTOP)
    try:
        with pytest.raises(CellError, match="no state within 0.3 s"):
            wait_commandable(home.arm, timeout_s=0.3)
    finally:
        os.kill(mock.proc.pid, signal.SIGCONT)


# ---------------------------------------------------------------------------------------- bad waypoints
@hil
@pytest.mark.parametrize(
    ("case", "target", "sections", "kinds"),
    [
        ("workspace", (0.0, -0.30, 0.30), {}, {ViolationKind.WORKSPACE}),
        # (a box whose floor is below this target: the joint limits are what refuses it)
        ("joint limit", (0.0, -0.21, 0.01), {"safety": {"workspace_min": (-0.15, -0.6, 0.0)}},
         {ViolationKind.JOINT_POSITION, ViolationKind.STOP_DISTANCE}),  # fmt: skip
        ("below the table", (0.0, -0.40, 0.0), {}, {ViolationKind.WORKSPACE}),
        # a reference faster than the supervisor's limit: a cell file is refused for it (control.tool_speed above
        # safety.max_tool_speed / 1.2), so the speed is set past the file's validation — the reference's own
        # limit misconfigured or wrong, which the independent supervisor must still catch
        ("speed", (0.0, -0.45, 0.05), {"unchecked control": {"tool_speed": 0.2}}, {ViolationKind.TOOL_SPEED}),
    ],
)
def test_bad_waypoint_is_refused_before_anything_is_sent(
    home: Cell,
    probe: WireProbe,
    case: str,
    target: tuple[float, float, float],
    sections: dict[str, Any],
    kinds: set[ViolationKind],
) -> None:
    cell = home
    cmd_q = probe.subscribe_raw(probe.keys.command)
    sections = dict(sections)  # (the parameter is shared between runs)
    unchecked = sections.pop("unchecked control", None)
    cfg = config(probe, **sections)
    if unchecked is not None:
        cfg = cfg.model_copy(update={"control": cfg.control.model_copy(update=unchecked)})  # not validated
        assert cfg.control.tool_speed > cfg.safety.max_tool_speed
    with executor(cell, cfg) as ex:
        r = ex.move_to(target, Frame.TASK)
        assert r.status is ExecutionStatus.REFUSED, f"{case}: {r.status} {r.message}"
        assert r.setpoints_sent == 0 and ex.loop.sent == 0
        found = {e.violation.kind for e in r.events}
        assert found & kinds, f"{case}: events {found}"
        for e in r.events:
            assert math.isfinite(e.violation.value) and math.isfinite(e.violation.bound)
        if case == "joint limit":
            assert all(e.violation.index == 3 for e in r.events)  # A4, the elbow
        if case == "speed":
            assert r.events[0].violation.value > r.events[0].violation.bound == cfg.safety.max_tool_speed
        # the same target in a trial is refused too
        r2 = ex.execute([target])
        assert r2.status is ExecutionStatus.REFUSED and r2.setpoints_sent == 0
    time.sleep(0.3)
    assert drain(cmd_q) == [], f"{case}: commands reached the wire"


@hil
def test_joint_limit_without_the_dry_run_is_stopped_by_the_live_supervisor(
    home: Cell, probe: WireProbe
) -> None:
    cell = home
    cmd_q = probe.subscribe_raw(probe.keys.command)
    cfg = config(probe, safety={"workspace_min": (-0.15, -0.6, 0.0)})  # a floor below the target: the joints refuse
    with executor(cell, cfg, preflight=False) as ex:
        r = ex.move_to((0.0, -0.21, 0.01), Frame.TASK)
        lower, upper = ex.limits.joints.lower, ex.limits.joints.upper
    assert r.status is ExecutionStatus.STOPPED_SAFETY, why(r, probe)
    assert r.fault is not None
    kinds = {v.kind for v in r.fault.violations}
    assert kinds & {ViolationKind.JOINT_POSITION, ViolationKind.STOP_DISTANCE}, why(r, probe)
    time.sleep(0.2)
    _, qs = commands(cmd_q)
    assert len(qs) > 10  # it did move ...
    assert np.all(qs >= lower) and np.all(qs <= upper)  # ... but never beyond the margin-shrunk limits
    assert np.min(qs[:, 3]) < lower[3] + 0.02  # and it got close to the elbow's limit


# ------------------------------------------------------------------------------------------ singularity
@hil
def test_path_through_the_stretched_elbow_has_no_joint_velocity_spike(home: Cell, probe: WireProbe) -> None:
    """Out along base x to 3 mm beyond reach (the elbow straightens: manipulability → 0) and back, with the
    singularity check switched off so that only the damping, the velocity scaling and the acceleration
    governor stand between the path and a spike."""
    cell = home
    cfg = config(
        probe,
        safety={"min_manipulability": 0.0, "workspace_min": (-0.15, -0.65, 0.0)},
        # no slow zone: the path runs out through its own end point and back (a loop back over the target,
        # slow by the reference's rule), and this test is about the singularity at full speed
        control={"tool_speed": 0.06, "near_tissue_radius": 0.0},
    )
    cmd_q = probe.subscribe_raw(probe.keys.command)
    kin = tip_kinematics(cell)
    records: list[CycleRecord] = []
    with executor(cell, cfg, on_cycle=records.append) as ex:
        r = ex.move_to([[0.803, 0.0, 0.05], [0.74, 0.0, 0.05]], Frame.BASE)
        dt = ex.dt
        bound = joint_speed_bound(cell.kinematics, dt, cfg.safety)
        governor = ex.governor_acceleration
    assert r.status is ExecutionStatus.DONE, why(r, probe)
    assert r.final_tip_error < 1e-3
    assert not [e for e in r.events if e.action.value != "report"], r.events
    sent = np.array([rec.q_sent for rec in records if rec.q_sent is not None])
    w = np.array([kin.manipulability(q) for q in sent[::2]])
    assert w.min() < 0.005, f"the path never came near the singularity (min w = {w.min():.4f})"
    qd = np.diff(sent, axis=0) / dt
    qdd = np.diff(qd, axis=0) / dt
    assert np.all(np.abs(qd) <= bound * (1 + 1e-6)), np.abs(qd).max(axis=0) / bound
    assert np.abs(qdd).max() <= governor * (1 + 1e-6) + 1e-6, np.abs(qdd).max()
    # what reached the wire is that stream, in order (a few may be dropped: DROP congestion control)
    time.sleep(0.2)
    _, wire = commands(cmd_q)
    assert len(wire) >= 0.98 * len(sent)
    j = 0
    for q in wire:
        while j < len(sent) and not np.array_equal(sent[j], q):
            j += 1
        assert j < len(sent), "a command on the wire that the loop did not send"
        j += 1


# ---------------------------------------------------------------------------------------------- cautery
def _cut_window(records: list[CycleRecord]) -> tuple[float, float]:
    cut = [rec.time for rec in records if rec.label == "cut"]
    assert cut, "no cut cycles"
    return cut[0], cut[-1]


@hil
def test_cautery_energy_only_in_the_cut_and_only_near_the_target(home: Cell, probe: WireProbe) -> None:
    """A cut stroke of ±15 mm with energy allowed within 10 mm: the interlock must switch the energy off as
    the tip swings beyond 10 mm (and keep it off: the operator would have to re-press the enable)."""
    cell = home
    cfg = config(probe, cut={"duration": 1.5})
    # past the file's own check (a stroke beyond the energy distance is refused at load): the interlock must
    # still hold on its own
    cfg = cfg.model_copy(update={"cut": cfg.cut.model_copy(update={"amplitude": 0.015})})
    kin = tip_kinematics(cell)
    records: list[CycleRecord] = []
    caut_q = probe.subscribe_raw(probe.keys.project(ProjectTopic.CAUTERY_COMMAND))
    state_q = probe.subscribe_raw(probe.keys.state)
    with executor(cell, cfg, operator_enable=lambda: True, on_cycle=records.append) as ex:
        r = ex.execute(TRIAL)
    assert r.status is ExecutionStatus.DONE, why(r, probe)
    assert [m.phase for m in r.motions] == [Phase.APPROACH, Phase.CUT, Phase.RETRACT, Phase.RETRACT]
    assert r.motions[0].final_tip_error < 1e-3  # the approach reached the last waypoint
    centre = cell.frames.task_to_base(TRIAL[-1])
    t0, t1 = _cut_window(records)
    # in the loop: energy only in cut cycles, only with the commanded tip near the target
    for rec in records:
        if rec.cautery_on:
            assert rec.label == "cut"
            assert rec.q_sent is not None
            assert np.linalg.norm(kin.tcp_position(rec.q_sent) - centre) <= cfg.safety.cautery_max_distance
    # on the wire: every enable=True command arrives during the cut, with the measured tip near the target
    time.sleep(0.3)
    caut = [(t, decode(MsgType.CAUTERY_COMMAND, b)) for t, b in drain(caut_q)]
    states = [(t, np.array(decode(MsgType.LBR_STATE, b).measured_joint_position)) for t, b in drain(state_q)]
    st_t = np.array([t for t, _ in states])
    enables = [t for t, m in caut if m.enable]
    assert enables, "the cautery was never energised"
    for t in enables:
        assert t0 - 0.01 <= t <= t1 + 0.05, (t - t0, t1 - t0)
        i = int(np.searchsorted(st_t, t)) - 1
        tip = kin.tcp_position(states[max(i, 0)][1])
        assert np.linalg.norm(tip - centre) <= cfg.safety.cautery_max_distance + 1e-3
    assert not caut[-1][1].enable
    # the stroke did go beyond the allowed distance, and energy was cut for it
    far = max(np.linalg.norm(kin.tcp_position(q) - centre) for t, q in states if t0 <= t <= t1)
    assert far > cfg.safety.cautery_max_distance + 2e-3
    assert 0.05 < r.cautery_on_time < cfg.cut.duration - 0.3


@hil
def test_no_energy_without_the_operator_enable(home: Cell, probe: WireProbe) -> None:
    cell = home
    cfg = config(probe, cut={"duration": 0.5})
    caut_q = probe.subscribe_raw(probe.keys.project(ProjectTopic.CAUTERY_COMMAND))
    with executor(cell, cfg, operator_enable=lambda: False) as ex:
        r = ex.execute(TRIAL)
    assert r.status is ExecutionStatus.DONE, why(r, probe)
    time.sleep(0.2)
    caut = [decode(MsgType.CAUTERY_COMMAND, b) for _, b in drain(caut_q)]
    assert caut and not any(m.enable for m in caut)
    assert r.cautery_on_time == 0.0


@hil
def test_the_energy_follows_a_key_held_on_a_terminal(home: Cell, probe: WireProbe) -> None:
    """The terminal's dead-man switch end to end: SPACE held on a real pseudo-terminal partway through the cut
    energises the electrode only while it repeats; after letting go the energy is off within the key's repeat
    gap (0.15 s, plus the reader's latency) for the rest of the cut, and never on before the key went down."""
    cell = home
    cfg = config(probe, cut={"duration": 2.0})
    master, slave = os.openpty()
    key = TerminalHoldKey(fd=slave)
    records: list[CycleRecord] = []
    span: dict[str, float] = {}

    def operator() -> None:  # holds SPACE (auto-repeat every 20 ms) for 0.8 s, once the cut has begun
        while not any(rec.label == "cut" for rec in records[-50:]):
            time.sleep(0.005)
        time.sleep(0.3)
        span["down"] = time.monotonic()
        while time.monotonic() - span["down"] < 0.8:
            os.write(master, b" ")
            time.sleep(0.02)
        span["up"] = time.monotonic()

    caut_q = probe.subscribe_raw(probe.keys.project(ProjectTopic.CAUTERY_COMMAND))
    hand = threading.Thread(target=operator, daemon=True)
    try:
        key.start()
        hand.start()
        with executor(cell, cfg, operator_enable=key.held, on_cycle=records.append) as ex:
            r = ex.execute(TRIAL)
        hand.join(timeout=5.0)
    finally:
        key.stop()
        os.close(master)
        os.close(slave)
    assert r.status is ExecutionStatus.DONE, why(r, probe)
    assert "down" in span and "up" in span, "the cut ended before the operator let go"
    t0, t1 = _cut_window(records)
    assert span["up"] + 0.5 < t1, "the cut must go on after the key is let go"
    on = [rec.time for rec in records if rec.cautery_on]
    assert on, "holding SPACE never energised the electrode"
    assert min(on) >= span["down"], "energy before the key went down"
    assert max(on) <= span["up"] + 0.35, (max(on) - span["up"])
    assert 0.1 < r.cautery_on_time <= span["up"] - span["down"] + 0.35
    time.sleep(0.2)
    caut = [decode(MsgType.CAUTERY_COMMAND, b) for _, b in drain(caut_q)]
    assert any(m.enable for m in caut) and not caut[-1].enable


@hil
def test_the_cells_estop_latches_first_and_goes_out_with_block_congestion_control(home: Cell) -> None:
    """trigger_estop: the local latch, then the wire message with BLOCK (a congested link waits instead of
    dropping it after DROP_WAIT_US) and real-time priority — what the cell's own subscriber and every other
    node receive."""
    got: queue.Queue[tuple[Any, Any, Any]] = queue.Queue()
    sub = home.session.declare_subscriber(
        home.keys.project(ProjectTopic.ESTOP),
        lambda s: got.put((decode(MsgType.ESTOP, bytes(s.payload.to_bytes())), s.congestion_control, s.priority)),
    )
    try:
        home.trigger_estop(EStopSource.CLI, "test: wire e-stop")
        assert home.estop.is_triggered
        msg, congestion, priority = got.get(timeout=3.0)
        assert msg.reason == "test: wire e-stop" and msg.source == EStopSource.CLI.value
        assert congestion == zenoh.CongestionControl.BLOCK and priority == zenoh.Priority.REAL_TIME
    finally:
        sub.undeclare()
        time.sleep(0.05)
        home.estop.reset("test teardown")
