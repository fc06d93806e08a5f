"""Mock KUKA and mock ESU logic without I/O (time passed in): session states, guard, watchdog, tracking."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.arm import ConnectionQuality, SessionState
from hardware.cautery import CauteryMode
from hardware.kinematics import RobotKinematics
from hardware.robot_description import robot_spec
from sim_mock.errors import SimError
from sim_mock.mock_esu import EsuCore, MockEsuConfig, pose_to_matrix
from sim_mock.mock_kuka import DEFAULT_HOME, MockKukaConfig, MockKukaCore
from sim_mock.sim_wire import SimEventKind

DT = 1e-3
SPEC = robot_spec("med7")
V_MAX = np.asarray(SPEC.v_max)


def active_core(**kw: object) -> tuple[MockKukaCore, float]:
    """A core that reached COMMANDING_ACTIVE; returns it and the current time."""
    core = MockKukaCore(MockKukaConfig(**kw), 0.0)  # type: ignore[arg-type]
    t = 0.0
    for _ in range(1000):
        t += DT
        core.step(t)
        if core.session == SessionState.COMMANDING_ACTIVE:
            return core, t
    raise AssertionError("never became active")


def kinds(events: list) -> list[SimEventKind]:  # type: ignore[type-arg]
    return [e.kind for e in events]


def test_start_up_sequence() -> None:
    core = MockKukaCore(MockKukaConfig(startup_delay=0.3, commanding_wait=0.05), 0.0)
    assert core.session == SessionState.MONITORING_READY and core.quality == ConnectionQuality.EXCELLENT
    np.testing.assert_array_equal(core.q, DEFAULT_HOME)
    seen = []
    t = 0.0
    while core.session != SessionState.COMMANDING_ACTIVE:
        t += DT
        seen += core.step(t)
    assert t == pytest.approx(0.35, abs=2 * DT)
    assert [e.detail.split(":")[0] for e in seen] == [
        "MONITORING_READY -> COMMANDING_WAIT",
        "COMMANDING_WAIT -> COMMANDING_ACTIVE",
    ]


def test_no_commanding_waits_for_rearm() -> None:
    core = MockKukaCore(MockKukaConfig(commanding=False), 0.0)
    for i in range(1, 1000):
        core.step(i * DT)
    assert core.session == SessionState.MONITORING_READY
    assert core.command(1.0, DEFAULT_HOME) == [] and core.ignored == 1
    assert SimEventKind.REARMED in kinds(core.control(1.0, "rearm"))
    for i in range(1, 400):
        core.step(1.0 + i * DT)
    assert core.session == SessionState.COMMANDING_ACTIVE


def test_tracking_reaches_the_command_without_exceeding_velocity_limits() -> None:
    core, t = active_core()
    target = core.q + np.array([0.3, -0.3, 0.2, 0.2, -0.2, 0.1, 0.1])
    peak = np.zeros(7)
    # a slow stream of commands (within the guard) towards a far target
    q_cmd = core.q.copy()
    for _ in range(2000):
        t += DT
        q_cmd = q_cmd + np.clip(target - q_cmd, -0.5 * V_MAX * DT, 0.5 * V_MAX * DT)
        assert core.command(t, q_cmd) == []
        core.step(t)
        peak = np.maximum(peak, np.abs(core.qd))
    assert np.all(peak <= V_MAX + 1e-12)
    np.testing.assert_allclose(core.q, target, atol=1e-6)
    assert core.accepted == 2000 and core.rejected == 0


def test_tracking_rate_limit_on_a_single_big_step() -> None:
    """A step accepted inside the tolerance is still approached no faster than v_max."""
    core, t = active_core(jump_tolerance_s=0.1)
    target = core.q + 0.1
    core.command(t, target)
    q_prev = core.q.copy()
    for _ in range(50):
        t += DT
        core.step(t)
        assert np.all(np.abs(core.q - q_prev) <= V_MAX * DT + 1e-12)
        q_prev = core.q.copy()


@pytest.mark.parametrize(
    ("joint", "offset", "match"),
    [(1, "limit", "position limits"), (0, 0.1, "velocity limit"), (5, math.nan, "non-finite")],
)
def test_guard_rejects_and_holds(joint: int, offset: object, match: str) -> None:
    core, t = active_core()
    core.command(t, core.q)
    q0 = core.q.copy()
    bad = q0.copy()
    bad[joint] = SPEC.q_max[joint] + 1e-3 if offset == "limit" else q0[joint] + float(offset)  # type: ignore[arg-type]
    events = core.command(t + 0.005, bad)
    assert kinds(events)[0] == SimEventKind.COMMAND_REJECTED
    assert f"A{joint + 1}" in events[0].detail and match in events[0].detail
    assert core.session == SessionState.MONITORING_READY and core.rejected == 1
    for i in range(200):
        core.step(t + 0.005 + i * DT)
    np.testing.assert_allclose(core.q, q0, atol=1e-12)
    assert core.session == SessionState.MONITORING_READY  # not re-armed by itself


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 6), st.floats(0.0, 0.05), st.floats(0.0005, 0.02))
def test_guard_velocity_rule(joint: int, step: float, dt: float) -> None:
    """Accepted iff step <= v_max·(dt·1.1 + 3 ms) (the documented tolerance)."""
    core, t = active_core()
    core.command(t, core.q)
    q = core.q.copy()
    q[joint] += step
    events = core.command(t + dt, q)
    allowed = V_MAX[joint] * (dt * 1.1 + 0.003)
    if step > allowed * (1 + 1e-9):
        assert kinds(events) == [SimEventKind.COMMAND_REJECTED, SimEventKind.SESSION_STATE]
    elif step < allowed * (1 - 1e-9):
        assert events == [] and core.session == SessionState.COMMANDING_ACTIVE


def test_watchdog_after_first_command_only() -> None:
    core, t = active_core(command_timeout=0.1)
    for _ in range(500):  # no command yet: no watchdog
        t += DT
        assert SimEventKind.WATCHDOG not in kinds(core.step(t))
    core.command(t, core.q)
    t_cmd = t
    fired = None
    for _ in range(300):
        t += DT
        if SimEventKind.WATCHDOG in kinds(core.step(t)):
            fired = t
            break
    assert fired is not None and fired - t_cmd == pytest.approx(0.1, abs=2 * DT)
    assert core.session == SessionState.MONITORING_READY


def test_home_and_fault() -> None:
    core, t = active_core()
    core.q = core.q + 0.05
    assert SimEventKind.HOMED in kinds(core.control(t, "home"))
    np.testing.assert_array_equal(core.q, DEFAULT_HOME)
    assert core.session == SessionState.MONITORING_READY
    assert SimEventKind.FAULT in kinds(core.control(t, "fault"))
    assert core.session == SessionState.IDLE and core.quality == ConnectionQuality.POOR
    assert kinds(core.control(t, "explode")) == [SimEventKind.CONTROL_REFUSED]
    core.control(t, "rearm")
    assert core.quality == ConnectionQuality.EXCELLENT and core.session == SessionState.MONITORING_READY


def test_a_degraded_link_reports_fair_and_leaves_the_session_alone() -> None:
    core, t = active_core()
    assert kinds(core.control(t, "degrade_link")) == [SimEventKind.LINK_DEGRADED]
    assert core.quality == ConnectionQuality.FAIR and core.session == SessionState.COMMANDING_ACTIVE
    core.control(t, "rearm")
    assert core.quality == ConnectionQuality.EXCELLENT


def test_config_validation() -> None:
    with pytest.raises(SimError, match="rate_hz"):
        MockKukaConfig(rate_hz=5000.0)
    with pytest.raises(SimError, match="A2"):
        MockKukaConfig(home=(0.0, 2.5, 0.0, 0.0, 0.0, 0.0, 0.0))
    with pytest.raises(SimError, match="valid models"):
        MockKukaConfig(model="med3")
    with pytest.raises(SimError, match="namespace"):
        MockKukaConfig(namespace="lbr/*")


# -- mock ESU ------------------------------------------------------------------------------------------
def test_esu_output_and_watchdog_latch() -> None:
    esu = EsuCore(MockEsuConfig())  # its watchdog: 0.25 s, the runtime's cautery lease
    assert kinds(esu.command(0.0, True, "cut")) == [SimEventKind.ESU_OUTPUT]
    assert esu.enabled and esu.mode == CauteryMode.CUT
    assert esu.step(0.24) == []
    ev = esu.step(0.26)
    assert SimEventKind.ESU_WATCHDOG in kinds(ev) and not esu.enabled and esu.fault.startswith("watchdog")
    esu.command(0.6, True, "cut")
    assert not esu.enabled  # latched
    esu.command(0.7, False, "off")
    assert esu.fault == ""
    esu.command(0.8, True, "coag")
    assert esu.enabled and esu.mode == CauteryMode.COAG


def test_esu_refuses_bad_mode_and_simulated_fault() -> None:
    esu = EsuCore(MockEsuConfig())
    assert SimEventKind.ESU_COMMAND_REFUSED in kinds(esu.command(0.0, True, "blend"))
    assert not esu.enabled
    esu.command(0.1, True, "cut")
    esu.control("fault")
    assert not esu.enabled and esu.fault == "simulated fault"
    esu.command(0.2, False, "off")
    esu.command(0.3, True, "cut")
    assert not esu.enabled  # only a rearm clears a simulated fault
    esu.control("rearm")
    esu.command(0.4, True, "cut")
    assert esu.enabled


def test_esu_cut_from_kinematics() -> None:
    T = np.eye(4)
    T[2, 3] = 0.15
    q = np.asarray(DEFAULT_HOME)
    tip = RobotKinematics("med7", T).tcp_position(q)
    esu = EsuCore(MockEsuConfig())
    esu.set_truth(tip, T, radius=0.003, dwell=0.2)
    t = 0.0
    for _ in range(30):  # not energised
        t += 0.01
        assert esu.observe(t, q) == []
    esu.command(t, True, "cut")
    events = []
    for _ in range(30):
        t += 0.01
        esu.command(t, True, "cut")
        events += esu.observe(t, q)
    assert kinds(events) == [SimEventKind.CUT_REGISTERED]
    assert esu.cut_state is not None and esu.cut_state.distance < 1e-9


def test_pose_to_matrix() -> None:
    s = math.sqrt(0.5)
    T = pose_to_matrix([0.1, 0.2, 0.3], [0.0, 0.0, s, s])  # 90° about z
    np.testing.assert_allclose(T[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [0.1, 0.2, 0.3])
    with pytest.raises(SimError, match="unit norm"):
        pose_to_matrix([0, 0, 0], [0, 0, 0, 2.0])


def test_esu_says_why_a_burst_did_not_cut() -> None:
    """Output off after an energised burst that did not cut → one CUT_MISSED event whose detail says what the
    burst had (time within the radius against the dwell, closest distance); none after a burst that cut,
    nor without a truth."""
    T = np.eye(4)
    T[2, 3] = 0.15
    q = np.asarray(DEFAULT_HOME)
    tip = RobotKinematics("med7", T).tcp_position(q)
    esu = EsuCore(MockEsuConfig())
    assert kinds(esu.command(0.0, True, "cut") + esu.command(0.1, False, "off")) == [
        SimEventKind.ESU_OUTPUT,
        SimEventKind.ESU_OUTPUT,
    ]  # no truth: nothing to say about a cut
    esu.set_truth(tip + np.array([0.004, 0.0, 0.0]), T, radius=0.005, dwell=0.5)
    t = 1.0
    events = esu.command(t, True, "cut")
    for _ in range(30):  # 0.29 s energised within 5 mm: short of the 0.5 s dwell
        events += esu.observe(t, q)
        t += 0.01
    events += esu.command(t, False, "off")
    assert kinds(events) == [SimEventKind.ESU_OUTPUT, SimEventKind.ESU_OUTPUT, SimEventKind.CUT_MISSED]
    missed = events[-1]
    assert missed.value == pytest.approx(0.29)
    assert "within 5.0 mm for 0.290 s (a cut needs 0.500 s)" in missed.detail
    assert "closest 4.00 mm" in missed.detail
    events = esu.command(t + 0.1, True, "cut")
    for _ in range(60):  # 0.59 s: cuts
        t += 0.01
        events += esu.observe(t + 0.1, q)
    events += esu.command(t + 0.2, False, "off")
    assert kinds(events) == [SimEventKind.ESU_OUTPUT, SimEventKind.CUT_REGISTERED, SimEventKind.ESU_OUTPUT]


def _esu_at_tip(radius: float = 0.005, dwell: float = 0.5) -> tuple[EsuCore, np.ndarray]:
    T = np.eye(4)
    T[2, 3] = 0.15
    q = np.asarray(DEFAULT_HOME)
    esu = EsuCore(MockEsuConfig())
    esu.set_truth(RobotKinematics("med7", T).tcp_position(q), T, radius=radius, dwell=dwell)
    return esu, q


def test_one_cut_missed_per_burst_even_without_a_tip_sample_in_it() -> None:
    """A burst with tip samples that did not cut → one CUT_MISSED; an on/off with no tip sample in between is
    a burst nobody saw: nothing to report (not the previous burst's figures again)."""
    esu, q = _esu_at_tip()
    t = 0.0
    events = esu.command(t, True, "cut")
    for _ in range(20):
        t += 0.01
        events += esu.observe(t, q)
    events += esu.command(t, False, "off")
    assert kinds(events).count(SimEventKind.CUT_MISSED) == 1
    events = esu.command(t + 0.01, True, "cut") + esu.command(t + 0.02, False, "off")
    assert kinds(events) == [SimEventKind.ESU_OUTPUT, SimEventKind.ESU_OUTPUT]


def test_an_off_between_two_samples_ends_the_burst_and_its_dwell() -> None:
    """Output off and on again within one cycle (no unenergised tip sample sees it): the dwell still resets
    — two bursts of 0.3 s do not make a 0.5 s cut — and each is reported on its own."""
    esu, q = _esu_at_tip(dwell=0.5)
    t = 0.0
    events = esu.command(t, True, "cut")
    for _ in range(31):
        events += esu.observe(t, q)
        t += 0.01
    events += esu.command(t, False, "off") + esu.command(t, True, "cut")
    for _ in range(31):
        events += esu.observe(t, q)
        t += 0.01
    events += esu.command(t, False, "off")
    assert SimEventKind.CUT_REGISTERED not in kinds(events)
    missed = [e for e in events if e.kind is SimEventKind.CUT_MISSED]
    assert [round(e.value, 3) for e in missed] == [0.3, 0.3]


@pytest.mark.parametrize("how", ["watchdog", "fault"])
def test_an_output_the_unit_itself_switches_off_reports_the_missed_cut(how: str) -> None:
    esu, q = _esu_at_tip(dwell=5.0)
    t = 0.0
    events = esu.command(t, True, "cut")
    for _ in range(10):
        t += 0.01
        events += esu.observe(t, q)
    events += esu.step(t + 1.0) if how == "watchdog" else esu.control("fault")
    assert not esu.enabled
    missed = [e for e in events if e.kind is SimEventKind.CUT_MISSED]
    assert len(missed) == 1 and missed[0].value == pytest.approx(0.09), kinds(events)
