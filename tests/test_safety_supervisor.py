"""The setpoint supervisor on the real Med 7 URDF.

The central property (Hypothesis): for random setpoint streams — random walks in acceleration with
occasional jumps, NaNs, stale or non-commanding arm states, tracking errors, e-stops, clock faults and,
after a violation, rows of the planned stop — the supervisor NEVER returns ok for a setpoint that an
independent brute-force reference (below: per-joint loops, the hardware package's own kinematics, ruckig's
trajectory extrema for the stop) finds violating, and it rejects only setpoints the reference (with bounds
tightened by 1e-6) also finds violating. Mode transitions are mirrored by the reference: a violation
latches STOPPING, then HOLD, with no way back but reset().
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest
import ruckig
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from hardware.kinematics import RobotKinematics
from hardware.robot_description import urdf
from safety import (
    COMMANDING_ACTIVE,
    CONNECTION_GOOD,
    ArmSnapshot,
    EStopLatch,
    EStopSource,
    SafetyAction,
    SafetyError,
    SafetyEvent,
    SafetyLimits,
    SetpointSupervisor,
    SupervisorMode,
    Violation,
    ViolationKind,
    WorkspaceBox,
    joint_limits_from_urdf,
    plan_joint_stop,
)

N = 7
DT = 0.005
T_FLANGE_TCP = np.eye(4)
T_FLANGE_TCP[:3, 3] = [0.0, 0.0, 0.15]
URDF = urdf("med7", T_FLANGE_TCP)
KIN = RobotKinematics("med7", T_FLANGE_TCP)  # the reference's kinematics (hardware package, not safety's)
HOME = np.array([0.0, 0.7034, 0.0, -1.7907, 0.0, 0.6475, 0.0])
JL = joint_limits_from_urdf(URDF, margin=math.radians(5.0), velocity_scale=0.5, a_max=5.0, max_step=0.005)
STOP_SHRINK = 1e-6
GRACE = 0.1
TOL = 1e-7


def _task_frame() -> np.ndarray:
    """An oriented task frame centred near the home tip (rotated 30° about z, like a calibrated one)."""
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = KIN.tcp_position(HOME)
    return T


T_BASE_TASK = _task_frame()
TIGHT_BOX = WorkspaceBox.from_corners([-0.06, -0.06, -0.04], [0.06, 0.06, 0.06], T_BASE_TASK)
HUGE_BOX = WorkspaceBox.from_corners([-3.0, -3.0, -3.0], [3.0, 3.0, 3.0])


def safety_limits(box: WorkspaceBox = TIGHT_BOX) -> SafetyLimits:
    return SafetyLimits(
        joints=JL,
        workspace=box,
        max_tool_speed=0.1,
        min_manipulability=0.02,
        state_timeout=0.05,
        max_tracking_error=0.02,
        cautery_max_distance=0.01,
    )


def make_supervisor(box: WorkspaceBox = TIGHT_BOX, **kw: object) -> SetpointSupervisor:
    return SetpointSupervisor(URDF, safety_limits(box), dt=DT, **kw)  # type: ignore[arg-type]


# ============================================================================ the independent reference
def ruckig_trajectory(v: np.ndarray, a: np.ndarray) -> ruckig.Trajectory:
    inp = ruckig.InputParameter(N)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.synchronization = ruckig.Synchronization.No
    inp.current_position = [0.0] * N
    inp.current_velocity = v.tolist()
    inp.current_acceleration = a.tolist()
    inp.target_velocity = [0.0] * N
    inp.target_acceleration = [0.0] * N
    inp.max_velocity = [1e3] * N
    inp.max_acceleration = (JL.a_max * (1 - STOP_SHRINK)).tolist()
    inp.max_jerk = JL.j_max.tolist()
    traj = ruckig.Trajectory(N)
    res = ruckig.Ruckig(N).calculate(inp, traj)
    assert res in (ruckig.Result.Working, ruckig.Result.Finished), res
    return traj


def ruckig_peak_speed(traj: ruckig.Trajectory) -> np.ndarray:
    """Peak |velocity| per joint: samples, then bisection on every sign change of the acceleration."""
    ts = np.linspace(0.0, traj.duration, 61)
    states = [traj.at_time(t) for t in ts]
    vel = np.array([s[1] for s in states])
    acc = np.array([s[2] for s in states])
    peak = np.abs(vel).max(axis=0)
    for j in range(N):
        for k in np.flatnonzero(np.sign(acc[:-1, j]) * np.sign(acc[1:, j]) < 0):
            lo, hi = ts[k], ts[k + 1]
            for _ in range(50):
                mid = 0.5 * (lo + hi)
                if np.sign(traj.at_time(mid)[2][j]) == np.sign(acc[k, j]):
                    lo = mid
                else:
                    hi = mid
            peak[j] = max(peak[j], abs(traj.at_time(0.5 * (lo + hi))[1][j]))
    return peak


@dataclass
class Reference:
    """The spec, written out naively. ``tighten`` > 0 makes every bound stricter by that fraction (to test
    that rejections are real), < 0 looser (to absorb rounding between two kinematics implementations)."""

    limits: SafetyLimits
    estop: EStopLatch
    mode: SupervisorMode = SupervisorMode.RUNNING
    hist: list[np.ndarray] = field(default_factory=list)  # accepted (or seeded) setpoints, newest last
    commanded: bool = False
    last_now: float | None = None
    stop_lo: np.ndarray | None = None
    stop_hi: np.ndarray | None = None
    deadline: float = math.nan
    stop_checks: int = 0  # setpoints checked since STOPPING began
    max_stop_checks: int = 0
    hold: np.ndarray | None = None

    def motion_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """(velocity, acceleration) at the newest accepted setpoint, the stop-start convention."""
        q1, q2, q3 = self.hist[-1], self.hist[-2], self.hist[-3]
        a = (q1 - 2.0 * q2 + q3) / (DT * DT)
        return (q1 - q2) / DT + 0.5 * DT * a, a

    def arm_bad(self, now: float, arm: ArmSnapshot, k: float = 1.0) -> set[str]:
        """What is wrong with the clock, the arm state and the e-stop."""
        lim = self.limits
        qm = arm.q_measured
        bad: set[str] = set()
        if not (qm.shape == (N,) and all(math.isfinite(x) for x in qm)):
            bad.add("measured")
        if not math.isfinite(now) or (self.last_now is not None and now < self.last_now):
            bad.add("clock")
        age = now - arm.received
        if not (-1e-3 <= age <= lim.state_timeout * k):
            bad.add("stale")
        if arm.session_state not in lim.commandable_states:
            bad.add("session")
        if arm.connection_quality < lim.min_connection_quality:
            bad.add("quality")
        if self.estop.is_triggered:
            bad.add("estop")
        return bad

    def seed(self, arm: ArmSnapshot, now: float) -> None:
        """Before the first check's verdict: the measured joints, at rest, are the history — only when the
        clock and the arm state pass every check (a stale or non-commanding state seeds nothing)."""
        if self.mode is SupervisorMode.RUNNING and not self.hist and not (self.arm_bad(now, arm) - {"estop"}):
            self.hist = [arm.q_measured.copy()] * 3

    def violations(self, q: object, now: float, arm: ArmSnapshot, tighten: float) -> set[str]:
        lim, jl = self.limits, self.limits.joints
        k = 1.0 - tighten
        out: set[str] = set()
        running = self.mode is SupervisorMode.RUNNING
        qa = np.asarray(q, dtype=float)
        q_ok = qa.shape == (N,) and all(math.isfinite(x) for x in qa)
        if not q_ok:
            out.add("setpoint")
        qm = arm.q_measured
        meas_ok = qm.shape == (N,) and all(math.isfinite(x) for x in qm)
        arm_bad = self.arm_bad(now, arm, k)
        if running:
            out |= arm_bad
        if self.mode is SupervisorMode.HOLD:
            # the hold position is streamed only to an arm known to be there: fresh, commanding, tracking it
            out |= arm_bad - {"estop"}
            if meas_ok and self.hold is not None and any(
                abs(self.hold[i] - qm[i]) > lim.max_tracking_error * k for i in range(N)
            ):
                out.add("tracking")
            if q_ok and (self.hold is None or any(abs(qa[i] - self.hold[i]) > TOL * k for i in range(N))):
                out.add("hold")
            return out
        if not q_ok or not self.hist:
            if not self.hist:
                out.add("no history")
            return out
        q1, q2 = self.hist[-1], self.hist[-2]
        span = jl.upper - jl.lower
        for i in range(N):
            if not (jl.lower[i] + tighten * span[i] <= qa[i] <= jl.upper[i] - tighten * span[i]):
                out.add("position")
            if not abs((qa[i] - q1[i]) / DT) <= jl.v_max[i] * k:
                out.add("velocity")
            if not abs((qa[i] - 2.0 * q1[i] + q2[i]) / (DT * DT)) <= jl.a_max[i] * k:
                out.add("acceleration")
            if not abs(qa[i] - q1[i]) <= jl.max_step[i] * k:
                out.add("step")
        a_fd = (qa - 2.0 * q1 + q2) / (DT * DT)
        v_est = (qa - q1) / DT + 0.5 * DT * a_fd
        if running:
            if self.commanded and meas_ok and any(abs(q1[i] - qm[i]) > lim.max_tracking_error * k for i in range(N)):
                out.add("tracking")
            if "acceleration" not in out:  # ruckig's own brake pre-phase is not needed for accepted states
                traj = ruckig_trajectory(v_est, a_fd)
                ex = traj.position_extrema
                v_lim = np.minimum(jl.v_max, jl.max_step / DT)
                peak = ruckig_peak_speed(traj)
                for i in range(N):
                    if not (
                        jl.lower[i] + tighten * span[i]
                        <= qa[i] + ex[i].min
                        <= qa[i] + ex[i].max
                        <= jl.upper[i] - tighten * span[i]
                    ):
                        out.add("stop distance")
                    if not peak[i] <= v_lim[i] * k:
                        out.add("stop velocity")
        else:
            assert self.stop_lo is not None and self.stop_hi is not None
            for i in range(N):
                if not (self.stop_lo[i] - TOL * k <= qa[i] <= self.stop_hi[i] + TOL * k):
                    out.add("stop envelope")
            # late by the clock AND by the number of setpoints (±1 for rounding between the two durations)
            n_allowed = self.max_stop_checks + (1 if tighten < 0 else -1 if tighten > 0 else 0)
            if not now <= self.deadline - tighten and self.stop_checks + 1 > n_allowed:
                out.add("stop timeout")
        if running:
            tip = KIN.tcp_position(qa)
            tip_prev = KIN.tcp_position(q1)
            T_box_base = np.linalg.inv(lim.workspace.T_base_box)
            p_box = T_box_base[:3, :3] @ tip + T_box_base[:3, 3]
            if any(abs(p_box[i]) > lim.workspace.half_extents[i] * k for i in range(3)):
                out.add("workspace")
            if np.linalg.norm(tip - tip_prev) / DT > lim.max_tool_speed * k:
                out.add("tool speed")
            if KIN.manipulability(qa) < lim.min_manipulability * (1.0 + tighten):
                out.add("singularity")
        return out

    def advance(self, q: object, now: float, arm: ArmSnapshot, ok: bool) -> None:
        """Apply the spec's state machine to the supervisor's decision."""
        if math.isfinite(now) and (self.last_now is None or now >= self.last_now):
            self.last_now = now
        if self.mode is SupervisorMode.STOPPING:
            self.stop_checks += 1
        if ok:
            qa = np.asarray(q, dtype=float).copy()
            if self.mode is SupervisorMode.HOLD:
                return
            at_rest = bool(self.hist) and np.array_equal(qa, self.hist[-1])
            self.hist = (self.hist + [qa])[-3:]
            self.commanded = True
            if self.mode is SupervisorMode.STOPPING and at_rest:
                self.enter_hold()
        elif self.mode is SupervisorMode.RUNNING:
            self.enter_stopping(now)
        elif self.mode is SupervisorMode.STOPPING:
            self.enter_hold()

    def enter_stopping(self, now: float) -> None:
        if not self.hist:
            self.enter_hold()
            return
        v, a = self.motion_estimate()
        traj = ruckig_trajectory(v, a)
        ex = traj.position_extrema
        q1 = self.hist[-1]
        self.stop_lo = q1 + np.array([e.min for e in ex])
        self.stop_hi = q1 + np.array([e.max for e in ex])
        self.deadline = now + traj.duration + GRACE + DT
        self.stop_checks = 0
        self.max_stop_checks = math.ceil((traj.duration + GRACE) / DT) + 1
        self.mode = SupervisorMode.STOPPING

    def enter_hold(self) -> None:
        self.mode = SupervisorMode.HOLD
        self.hold = self.hist[-1].copy() if self.hist else None


# ============================================================================ the stream
def _unit(i: int, sign: float) -> np.ndarray:
    u = np.zeros(N)
    u[i] = sign
    return u


# name: (start joints, direction the motion is biased towards — a limit, a singularity, or none)
STARTS: dict[str, tuple[np.ndarray, np.ndarray]] = {
    "home": (HOME, np.zeros(N)),
    "home, drifting": (HOME, np.array([0.6, -0.3, 0.5, 0.4, -0.2, 0.3, 0.1])),
    "near A2 upper limit": (np.r_[0.0, JL.upper[1] - 0.02, 0.0, -1.0, 0.0, 0.5, 0.0], _unit(1, 1.0)),
    "near A4 lower limit": (np.r_[0.3, 0.5, 0.0, JL.lower[3] + 0.02, 0.0, 0.4, 0.0], _unit(3, -1.0)),
    "approaching singular (A4 → 0)": (np.r_[0.0, 0.3, 0.0, -0.68, 0.0, 0.3, 0.0], _unit(3, 1.0)),
}
FAULTS = ["jump", "nan", "stale", "session", "quality", "tracking", "estop", "repeat", "clock", "nan measured", "trip"]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    start_name=st.sampled_from(sorted(STARTS)),
    box=st.sampled_from([TIGHT_BOX, HUGE_BOX]),
    seed=st.integers(0, 2**32 - 1),
    a_scale=st.sampled_from([0.3, 1.0, 1.05]),
    p_fault=st.sampled_from([0.0, 0.02, 0.1, 0.3]),
    steps=st.integers(5, 80),
)
def test_supervisor_never_passes_a_violating_setpoint(
    start_name: str, box: WorkspaceBox, seed: int, a_scale: float, p_fault: float, steps: int
) -> None:
    rng = np.random.default_rng(seed)
    estop = EStopLatch()
    events: list[SafetyEvent] = []
    sup = make_supervisor(box, estop=estop, on_event=events.append)
    ref = Reference(safety_limits(box), estop)
    now = 1000.0
    start, bias = STARTS[start_name]
    if not bias.any():
        bias = rng.uniform(-0.3, 0.3, N)
    stop_rows: list[np.ndarray] = []
    accepted = 0
    for _ in range(steps):
        kind = str(rng.choice(FAULTS)) if rng.random() < p_fault else "walk"
        if ref.mode is SupervisorMode.STOPPING and stop_rows and rng.random() < 0.8:
            kind = "stop row"
        hist = ref.hist if ref.hist else [start, start]
        q1, q2 = hist[-1], hist[-2]
        measured = q2.copy()
        received = now - 0.001
        session = COMMANDING_ACTIVE
        quality = int(rng.choice([2, 3]))  # GOOD, EXCELLENT
        # random walk in acceleration, biased, with velocity damping (time constant 0.2 s)
        v_fd = (q1 - q2) / DT
        a = JL.a_max * a_scale * np.clip(bias + rng.uniform(-0.5, 0.5, N) - v_fd / (0.2 * JL.a_max), -1.0, 1.0)
        q: object = 2.0 * q1 - q2 + a * DT * DT
        if kind == "jump":
            q = q1 + rng.normal(0.0, rng.choice([1e-4, 1e-3, 1e-2]), N)
        elif kind == "nan":
            qq = np.array(q, dtype=float)
            qq[rng.integers(N)] = rng.choice([math.nan, math.inf, -math.inf])
            q = qq
        elif kind == "stale":
            received = now - rng.uniform(0.03, 0.2)
        elif kind == "session":
            session = int(rng.choice([0, 1, 2, 3, 5]))
        elif kind == "quality":
            quality = int(rng.choice([0, 1]))  # POOR, FAIR
        elif kind == "tracking":
            measured = q1 + rng.uniform(-0.03, 0.03, N)
        elif kind == "estop":
            estop.trigger(EStopSource.ZENOH, "test")
        elif kind == "repeat":
            q = q1.copy()
        elif kind == "clock":
            now -= rng.uniform(0.0, 0.02)
        elif kind == "nan measured":
            measured[rng.integers(N)] = math.nan
        elif kind == "stop row":
            q = stop_rows.pop(0)
        elif kind == "trip":
            sup.trip(Violation(ViolationKind.DEADLINE, 11.0, 10.0, None, "test trip"), now)
            if ref.mode is SupervisorMode.RUNNING:
                ref.enter_stopping(now)
        arm = ArmSnapshot(measured, session, received, connection_quality=quality)
        mode_before = ref.mode
        ref.seed(arm, now)
        loose = ref.violations(q, now, arm, tighten=-1e-12)
        tight = ref.violations(q, now, arm, tighten=1e-6)
        verdict = sup.check(q, now, arm)
        found = sorted({v.kind.value for v in verdict.violations})
        event(f"{mode_before.value}: {kind} -> {'ok' if verdict.ok else 'rejected'}")
        if not verdict.ok and mode_before is SupervisorMode.RUNNING:
            event(f"running rejection: {found}")
        if verdict.ok:
            assert not loose, f"{kind}: supervisor passed a setpoint the reference rejects: {loose}"
            accepted += 1
            assert verdict.q is not None
            if mode_before is not SupervisorMode.HOLD:
                assert np.array_equal(verdict.q, np.asarray(q, dtype=float))
        else:
            assert verdict.q is None
            assert tight, f"{kind}: supervisor rejected a valid setpoint: {verdict.violations}"
        ref.advance(q, now, arm, verdict.ok)
        assert sup.mode is ref.mode, (kind, sup.mode, ref.mode)
        if mode_before is SupervisorMode.RUNNING and ref.mode is SupervisorMode.STOPPING:
            s = sup.stop_start()
            assert s is not None
            v_ref, a_ref = ref.motion_estimate()
            assert np.allclose(s.qd, v_ref, atol=1e-9) and np.allclose(s.qdd, a_ref, atol=1e-6)
            stop = plan_joint_stop(s.q, s.qd, s.qdd, JL, DT)
            stop_rows = [row for row in stop.positions]
        if mode_before is not SupervisorMode.RUNNING:
            assert sup.mode is not SupervisorMode.RUNNING  # latched
        now += DT
    event(f"final mode {ref.mode.value}")
    event(f"accepted {min(accepted // 20 * 20, 60)}+")
    # every rejection and every newly reported violation left an event with value and bound
    assert all(isinstance(ev.violation.value, float) for ev in events)
    if ref.mode is not SupervisorMode.RUNNING:
        assert any(ev.action in (SafetyAction.STOP, SafetyAction.HOLD) for ev in events)


# ============================================================================ a valid stop is accepted
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    steps=st.integers(1, 120),
    a_frac=st.floats(0.05, 1.0),
    trigger=st.sampled_from(["nan setpoint", "jump", "trip", "estop", "stale"]),
    start=st.sampled_from(["home", "near A2 upper limit"]),
    dt=st.sampled_from([0.001, 0.005]),
)
def test_stopping_accepts_the_planned_stop(
    seed: int, steps: int, a_frac: float, trigger: str, start: str, dt: float
) -> None:
    rng = np.random.default_rng(seed)
    estop = EStopLatch()
    sup = SetpointSupervisor(URDF, safety_limits(HUGE_BOX), dt=dt, estop=estop)
    q1 = q2 = STARTS[start][0].copy()
    now = 50.0
    a = np.zeros(N)
    for _ in range(steps):  # a smooth random motion: the acceleration itself wanders (bounded jerk)
        a = np.clip(a + rng.normal(0.0, 0.5, N), -a_frac * JL.a_max, a_frac * JL.a_max)
        q = 2.0 * q1 - q2 + a * dt * dt
        verdict = sup.check(q, now, ArmSnapshot(q2, COMMANDING_ACTIVE, now, connection_quality=CONNECTION_GOOD))
        now += dt
        if not verdict.ok:
            break
        q1, q2 = q, q1
    if sup.mode is SupervisorMode.RUNNING:
        arm = ArmSnapshot(q2, COMMANDING_ACTIVE, now, connection_quality=CONNECTION_GOOD)
        if trigger == "nan setpoint":
            verdict = sup.check(np.full(N, math.nan), now, arm)
        elif trigger == "jump":
            verdict = sup.check(q1 + 0.05, now, arm)
        elif trigger == "trip":
            sup.trip(Violation(ViolationKind.INTERLOCK, 1.0, 0.0), now)
        elif trigger == "estop":
            estop.trigger(EStopSource.CLI, "operator pressed stop")
            verdict = sup.check(2.0 * q1 - q2, now, arm)
        else:
            snap = ArmSnapshot(q2, COMMANDING_ACTIVE, now - 1.0, connection_quality=CONNECTION_GOOD)
            verdict = sup.check(2.0 * q1 - q2, now, snap)
        now += dt
    assert sup.mode is SupervisorMode.STOPPING
    s = sup.stop_start()
    assert s is not None and np.array_equal(s.q, sup.last_accepted)
    stop = plan_joint_stop(s.q, s.qd, s.qdd, JL, dt)
    meas = s.q
    for row in stop.positions:
        verdict = sup.check(row, now, ArmSnapshot(meas, COMMANDING_ACTIVE, now, connection_quality=CONNECTION_GOOD))
        assert verdict.ok, (row, verdict.violations)
        assert not any(v.kind is ViolationKind.STOP_ENVELOPE for v in verdict.violations)
        meas = row
        now += dt
    event(f"stop rows {min(len(stop.positions) // 20 * 20, 100)}+")
    snap = ArmSnapshot(meas, COMMANDING_ACTIVE, now, connection_quality=CONNECTION_GOOD)
    verdict = sup.check(stop.positions[-1], now, snap)
    assert verdict.ok and sup.mode is SupervisorMode.HOLD
    assert np.array_equal(sup.hold_position, stop.positions[-1])


# ============================================================================ single behaviours
def smooth_run(sup: SetpointSupervisor, n_steps: int, amp: float = 0.05, t0: float = 10.0) -> tuple[float, np.ndarray]:
    """A smooth cosine ramp on several joints, every setpoint must pass. Returns (now, last q)."""
    d = np.array([1.0, 0.5, 0.0, 0.3, 0.0, 0.2, 0.1])
    now, meas = t0, HOME.copy()
    q = HOME.copy()
    for k in range(n_steps):
        q = HOME + amp * (1.0 - math.cos(2 * math.pi * 0.5 * (k + 1) * DT)) * d
        v = sup.check(q, now, ArmSnapshot(meas, COMMANDING_ACTIVE, now - 0.002, connection_quality=CONNECTION_GOOD))
        assert v.ok and v.violations == () and v.cautery_allowed, v.violations
        meas = q
        now += DT
    return now, q


def test_smooth_motion_passes_and_counts() -> None:
    sup = make_supervisor()
    smooth_run(sup, 200)
    assert sup.mode is SupervisorMode.RUNNING and sup.accepted_count == 200 and sup.events() == ()


@pytest.mark.parametrize(
    "make_bad, kind",
    [
        (lambda q, d: q + d * 0.003, ViolationKind.JOINT_ACCELERATION),
        (lambda q, d: q + np.r_[0.02, 0, 0, 0, 0, 0, 0], ViolationKind.STEP),
        (lambda q, d: np.r_[q[:6], math.nan], ViolationKind.NON_FINITE),
        (lambda q, d: q[:6], ViolationKind.INVALID_INPUT),
        (lambda q, d: "not a setpoint", ViolationKind.INVALID_INPUT),
    ],
)
def test_each_fault_latches_stopping(make_bad: object, kind: ViolationKind) -> None:
    events: list[SafetyEvent] = []
    sup = make_supervisor(on_event=events.append)
    now, q = smooth_run(sup, 50)
    d = np.array([1.0, 0.5, 0.0, 0.3, 0.0, 0.2, 0.1])
    snap = ArmSnapshot(q, COMMANDING_ACTIVE, now, connection_quality=CONNECTION_GOOD)
    v = sup.check(make_bad(q, d), now, snap)  # type: ignore[operator]
    assert not v.ok and v.q is None and kind in {x.kind for x in v.violations}
    assert sup.mode is SupervisorMode.STOPPING and not v.cautery_allowed
    assert events and events[0].action is SafetyAction.STOP and events[0].mode is SupervisorMode.RUNNING
    # a perfectly ordinary next setpoint is not "forgiven": it must be part of a stop
    snap = ArmSnapshot(q, COMMANDING_ACTIVE, now + DT, connection_quality=CONNECTION_GOOD)
    v2 = sup.check(q + (q - HOME) * 0.0 + 1e-4, now + DT, snap)
    assert not v2.ok and sup.mode is SupervisorMode.HOLD


@pytest.mark.parametrize(
    "arm_change, kind",
    [
        (dict(received_offset=-0.2), ViolationKind.STALE_STATE),
        (dict(received_offset=+0.01), ViolationKind.STALE_STATE),
        (dict(session=3), ViolationKind.SESSION_STATE),
        (dict(quality=1), ViolationKind.CONNECTION_QUALITY),
        (dict(meas_offset=0.05), ViolationKind.TRACKING_ERROR),
        (dict(meas_nan=True), ViolationKind.NON_FINITE),
    ],
)
def test_arm_faults_reject_in_running_and_only_report_while_stopping(arm_change: dict, kind: ViolationKind) -> None:
    sup = make_supervisor()
    now, q = smooth_run(sup, 30)

    def arm(meas: np.ndarray, t: float) -> ArmSnapshot:
        m = meas + arm_change.get("meas_offset", 0.0)
        if arm_change.get("meas_nan"):
            m = m.copy()
            m[2] = math.nan
        return ArmSnapshot(
            m,
            arm_change.get("session", COMMANDING_ACTIVE),
            t + arm_change.get("received_offset", 0.0),
            connection_quality=arm_change.get("quality", CONNECTION_GOOD),
        )

    v = sup.check(q, now, arm(q, now))  # a repeat of the last setpoint: fine in itself
    assert not v.ok and kind in {x.kind for x in v.violations}
    assert sup.mode is SupervisorMode.STOPPING
    s = sup.stop_start()
    assert s is not None
    stop = plan_joint_stop(s.q, s.qd, s.qdd, JL, DT)
    for row in stop.positions:
        now += DT
        v = sup.check(row, now, arm(row, now))
        assert v.ok and kind in {x.kind for x in v.violations}  # reported, not blocking
    assert sup.mode in (SupervisorMode.STOPPING, SupervisorMode.HOLD)
    logged = [e for e in sup.events() if e.violation.kind is kind]
    assert len(logged) == 1 and logged[0].action is SafetyAction.STOP  # logged when it started, not every cycle


def test_workspace_and_speed_reject_in_running_and_report_while_stopping() -> None:
    sup = make_supervisor(box=TIGHT_BOX)
    now, q = smooth_run(sup, 10)
    # move the tool out of the tight box slowly: A1 rotation carries the tip sideways
    q1 = q2 = q
    k = 0
    while sup.mode is SupervisorMode.RUNNING and k < 5000:
        a = np.r_[2.0, 0, 0, 0, 0, 0, 0] if k < 40 else np.zeros(N)
        qn = 2.0 * q1 - q2 + a * DT * DT
        v = sup.check(qn, now, ArmSnapshot(q1, COMMANDING_ACTIVE, now, connection_quality=CONNECTION_GOOD))
        if v.ok:
            q1, q2 = qn, q1
        now += DT
        k += 1
    kinds = {x.kind for x in v.violations}
    assert kinds & {ViolationKind.WORKSPACE, ViolationKind.TOOL_SPEED}, kinds
    assert sup.mode is SupervisorMode.STOPPING


def test_estop_latch_is_consulted_and_blocks_reset() -> None:
    estop = EStopLatch()
    sup = make_supervisor(estop=estop)
    now, q = smooth_run(sup, 20)
    estop.trigger(EStopSource.ZENOH, "red button")
    v = sup.check(q, now, ArmSnapshot(q, COMMANDING_ACTIVE, now, connection_quality=CONNECTION_GOOD))
    assert not v.ok and ViolationKind.ESTOP in {x.kind for x in v.violations}
    with pytest.raises(SafetyError, match="e-stop"):
        sup.reset("operator A")
    estop.reset("operator A: cleared")
    with pytest.raises(SafetyError, match="acknowledgement"):
        sup.reset("  ")
    assert sup.mode is SupervisorMode.STOPPING
    with pytest.raises(SafetyError, match="while it is STOPPING: the stop still runs"):
        sup.reset("operator A: resumed")  # the stop's next row would be judged as if the arm were at rest
    assert sup.mode is SupervisorMode.STOPPING
    sup.enter_hold()
    hold = sup.hold_position
    sup.reset("operator A: resumed")
    assert sup.mode is SupervisorMode.RUNNING
    np.testing.assert_array_equal(sup.last_accepted, hold)  # restarted at the hold position
    v = sup.check(hold, now + DT, ArmSnapshot(hold, COMMANDING_ACTIVE, now + DT, connection_quality=CONNECTION_GOOD))
    assert v.ok


def test_a_reset_while_running_keeps_the_motion_history() -> None:
    """Nothing is latched in RUNNING: a reset there keeps the history — cleared, the next setpoint was judged
    as the first (seeded at the measured joints, at rest) and a velocity step passed."""
    sup = make_supervisor()
    now, q = smooth_run(sup, 40)
    before = sup.stop_start()
    sup.reset("operator A: nothing to reset")
    after = sup.stop_start()
    assert sup.mode is SupervisorMode.RUNNING and before is not None and after is not None
    np.testing.assert_array_equal(after.qd, before.qd)
    assert np.abs(after.qd).max() > 0.01  # moving: a setpoint that stops dead is a velocity step
    v = sup.check(q, now, ArmSnapshot(q, COMMANDING_ACTIVE, now, connection_quality=CONNECTION_GOOD))
    assert not v.ok, v


def test_a_reset_from_hold_restarts_at_the_hold_position_not_at_the_measured_joints() -> None:
    """The arm holds its last command; its measured joints may lag it by up to the tracking bound. After a
    reset the next setpoint is judged against the hold position, at rest: a setpoint at the measured joints
    (the old seed) is a jump of that gap in one period and is refused; the hold itself passes, and the
    tracking check applies from the first setpoint."""
    lim = safety_limits()
    gap = 3.0 * float(JL.max_step[1])  # over one step, inside the tracking bound
    assert gap < lim.max_tracking_error
    sup = make_supervisor()
    now, _ = smooth_run(sup, 40)
    sup.trip(Violation(ViolationKind.DEADLINE, 11, 10), now)
    sup.enter_hold()
    hold = sup.hold_position
    assert hold is not None and sup.mode is SupervisorMode.HOLD
    sup.reset("operator A: resumed")
    assert sup.mode is SupervisorMode.RUNNING
    np.testing.assert_array_equal(sup.last_accepted, hold)
    measured = hold.copy()
    measured[1] += gap

    def snap(q: np.ndarray, t: float) -> ArmSnapshot:
        return ArmSnapshot(q, COMMANDING_ACTIVE, t, connection_quality=CONNECTION_GOOD)

    now += DT
    jump = sup.check(measured, now, snap(measured, now))
    assert not jump.ok
    assert {ViolationKind.STEP, ViolationKind.JOINT_VELOCITY} & {v.kind for v in jump.violations}, jump.violations
    # the same, on a fresh reset: the hold passes while the arm lags it within the bound ...
    sup.enter_hold()
    sup.reset("operator A: again")
    now += DT
    assert sup.check(hold, now, snap(measured, now)).ok
    # ... and not beyond it
    sup.enter_hold()
    sup.reset("operator A: third")
    far = hold.copy()
    far[1] += 1.5 * lim.max_tracking_error
    now += DT
    v = sup.check(hold, now, snap(far, now))
    assert not v.ok and ViolationKind.TRACKING_ERROR in {x.kind for x in v.violations}, v.violations


def test_a_reset_with_nothing_ever_accepted_seeds_from_the_measured_joints() -> None:
    sup = make_supervisor()
    sup.trip(Violation(ViolationKind.DEADLINE, 11, 10), 10.0)  # before any setpoint: straight to HOLD
    assert sup.mode is SupervisorMode.HOLD and sup.hold_position is None
    sup.reset("operator A")
    assert sup.last_accepted is None
    q = HOME.copy()
    q[0] += 0.003  # anywhere: the first setpoint is measured against the measured joints
    assert sup.check(q, 10.01, ArmSnapshot(q, COMMANDING_ACTIVE, 10.01, connection_quality=CONNECTION_GOOD)).ok


def test_stop_timeout_and_envelope() -> None:
    sup = make_supervisor()
    now, q = smooth_run(sup, 100)
    sup.trip(Violation(ViolationKind.DEADLINE, 11, 10), now)
    assert sup.mode is SupervisorMode.STOPPING
    env = sup.stop_envelope
    s = sup.stop_start()
    assert env is not None and s is not None
    lo, hi = env.lower, env.upper
    assert not lo.flags.writeable and not hi.flags.writeable
    assert np.all(lo <= s.q) and np.all(s.q <= hi) and np.any(hi - lo > 1e-4)
    # too late: the stop must finish within its planned duration plus the grace period — by the clock and by
    # the number of setpoints. Here every row goes out on time, but the stop never comes to rest: after its
    # last moving row the setpoint only creeps towards the rest position (never repeating one).
    sup2 = make_supervisor()
    now2, q2 = smooth_run(sup2, 100)
    sup2.trip(Violation(ViolationKind.DEADLINE, 11, 10), now2)
    s2 = sup2.stop_start()
    assert s2 is not None
    stop2 = plan_joint_stop(s2.q, s2.qd, s2.qdd, JL, DT)
    rows = list(stop2.positions[:-1])
    a, b = stop2.positions[-2], stop2.positions[-1]
    rows += [a + (b - a) * (1.0 - 0.5**k) for k in range(1, 40)]
    t, v, checked = now2, None, 0
    for row in rows:
        t += DT
        checked += 1
        v = sup2.check(row, t, ArmSnapshot(row, COMMANDING_ACTIVE, t, connection_quality=CONNECTION_GOOD))
        if not v.ok:
            break
    assert v is not None and not v.ok and ViolationKind.STOP_TIMEOUT in {x.kind for x in v.violations}
    assert sup2.mode is SupervisorMode.HOLD
    assert checked > (stop2.duration + GRACE) / DT  # not before its rows and the grace have had their periods
    # beyond the envelope: the rest position pushed 1 mrad further along the motion of joint 0
    sup3 = make_supervisor()
    now3, _ = smooth_run(sup3, 100)
    sup3.trip(Violation(ViolationKind.DEADLINE, 11, 10), now3)
    s3 = sup3.stop_start()
    assert s3 is not None and s3.qd[0] > 0
    stop3 = plan_joint_stop(s3.q, s3.qd, s3.qdd, JL, DT)
    t = now3
    for row in stop3.positions[:-1]:
        t += DT
        assert sup3.check(row, t, ArmSnapshot(row, COMMANDING_ACTIVE, t, connection_quality=CONNECTION_GOOD)).ok
    beyond = stop3.positions[-1] + np.r_[2e-6, 0, 0, 0, 0, 0, 0]
    v = sup3.check(beyond, t + DT, ArmSnapshot(beyond, COMMANDING_ACTIVE, t + DT, connection_quality=CONNECTION_GOOD))
    assert not v.ok and ViolationKind.STOP_ENVELOPE in {x.kind for x in v.violations}
    assert sup3.mode is SupervisorMode.HOLD


def test_a_late_loop_stop_is_not_cut_short() -> None:
    """A loop that runs late sends its stop rows late (one per cycle, every third period here): the arm follows
    them more slowly and the stop stays jerk-limited. Past its planned duration by the clock, it must still run
    to its end — freezing it mid-way at speed would be a velocity step."""
    sup = make_supervisor()
    now, _ = smooth_run(sup, 100)
    sup.trip(Violation(ViolationKind.DEADLINE, 11, 10), now)
    s = sup.stop_start()
    assert s is not None and np.abs(s.qd).max() > 0.1  # it stops from speed
    stop = plan_joint_stop(s.q, s.qd, s.qdd, JL, DT)
    t = now
    for row in stop.positions:
        t += 3 * DT
        v = sup.check(row, t, ArmSnapshot(row, COMMANDING_ACTIVE, t, connection_quality=CONNECTION_GOOD))
        assert v.ok, (t - now, stop.duration, v.violations)
    assert t - now > stop.duration + GRACE  # it did end late by the clock
    snap = ArmSnapshot(stop.positions[-1], COMMANDING_ACTIVE, t + 3 * DT, connection_quality=CONNECTION_GOOD)
    v = sup.check(stop.positions[-1], t + 3 * DT, snap)
    assert v.ok and sup.mode is SupervisorMode.HOLD
    assert not any(e.violation.kind is ViolationKind.STOP_TIMEOUT for e in sup.events())


@pytest.mark.parametrize(
    "arm_change, kind",
    [
        (dict(received_offset=-0.2), ViolationKind.STALE_STATE),
        (dict(session=1), ViolationKind.SESSION_STATE),
        (dict(quality=0), ViolationKind.CONNECTION_QUALITY),
        (dict(meas_offset=0.05), ViolationKind.TRACKING_ERROR),
        (dict(meas_nan=True), ViolationKind.NON_FINITE),
    ],
)
def test_hold_streams_only_to_an_arm_known_to_be_there(arm_change: dict, kind: ViolationKind) -> None:
    """In HOLD the hold position is refused (nothing is sent) when the arm state is stale, not commanding,
    away from the hold position or not finite: the arm's own stop may have left it elsewhere, and a hold
    setpoint streamed then would drive it there when commanding resumes. With the state good again, the hold
    goes on."""
    sup = make_supervisor()
    now, q = smooth_run(sup, 10)
    sup.enter_hold()
    hold = sup.hold_position
    assert hold is not None
    m = q + arm_change.get("meas_offset", 0.0)
    if arm_change.get("meas_nan"):
        m = m.copy()
        m[3] = math.nan
    bad = ArmSnapshot(
        m,
        arm_change.get("session", COMMANDING_ACTIVE),
        now + arm_change.get("received_offset", 0.0),
        connection_quality=arm_change.get("quality", CONNECTION_GOOD),
    )
    v = sup.check(hold, now, bad)
    assert not v.ok and v.q is None and kind in {x.kind for x in v.violations}, v.violations
    assert sup.mode is SupervisorMode.HOLD
    assert [e.action for e in sup.events() if e.violation.kind is kind] == [SafetyAction.REJECT]
    v = sup.check(hold, now + DT, ArmSnapshot(q, COMMANDING_ACTIVE, now + DT, connection_quality=CONNECTION_GOOD))
    assert v.ok and v.q is not None and np.array_equal(v.q, hold)


def test_hold_streams_through_a_latched_estop() -> None:
    """The e-stop's stop ends in HOLD: with the arm state good the hold position goes on being sent."""
    estop = EStopLatch()
    sup = make_supervisor(estop=estop)
    now, q = smooth_run(sup, 10)
    estop.trigger(EStopSource.CLI, "operator")
    sup.enter_hold()
    v = sup.check(sup.hold_position, now, ArmSnapshot(q, COMMANDING_ACTIVE, now, connection_quality=CONNECTION_GOOD))
    assert v.ok and ViolationKind.ESTOP in {x.kind for x in v.violations}


def test_a_stale_first_state_seeds_nothing() -> None:
    """The first state is the history every later setpoint is measured against: a stale one (the arm may have
    moved since) must not become the stop's or the hold's position."""
    sup = make_supervisor()
    v = sup.check(HOME, 5.0, ArmSnapshot(HOME, COMMANDING_ACTIVE, 4.0, connection_quality=CONNECTION_GOOD))  # 1 s old
    assert not v.ok and ViolationKind.STALE_STATE in {x.kind for x in v.violations}
    assert sup.mode is SupervisorMode.HOLD and sup.hold_position is None and sup.stop_start() is None
    assert sup.last_accepted is None


def test_hold_accepts_only_the_hold_position() -> None:
    sup = make_supervisor()
    now, q = smooth_run(sup, 10)
    sup.enter_hold()
    hold = sup.hold_position
    assert hold is not None and np.array_equal(hold, q)
    v = sup.check(hold, now, ArmSnapshot(q, COMMANDING_ACTIVE, now, connection_quality=CONNECTION_GOOD))
    assert v.ok and v.q is not None and np.array_equal(v.q, hold) and not v.cautery_allowed
    snap = ArmSnapshot(q, COMMANDING_ACTIVE, now + DT, connection_quality=CONNECTION_GOOD)
    v = sup.check(hold + 1e-4, now + DT, snap)
    assert not v.ok and v.violations[0].kind is ViolationKind.HOLD_MOTION
    for k in range(5):  # repeated rejections are logged once
        snap = ArmSnapshot(q, COMMANDING_ACTIVE, now + (2 + k) * DT, connection_quality=CONNECTION_GOOD)
        sup.check(hold + 1e-4, now + (2 + k) * DT, snap)
    assert sum(e.violation.kind is ViolationKind.HOLD_MOTION for e in sup.events()) == 1


def test_no_valid_arm_state_means_hold_without_position() -> None:
    sup = make_supervisor()
    bad = ArmSnapshot(np.full(N, math.nan), COMMANDING_ACTIVE, 1.0, connection_quality=CONNECTION_GOOD)
    v = sup.check(HOME, 1.0, bad)
    assert not v.ok and sup.mode is SupervisorMode.HOLD and sup.hold_position is None
    assert sup.stop_start() is None
    v = sup.check(HOME, 1.0 + DT, ArmSnapshot(HOME, COMMANDING_ACTIVE, 1.0 + DT, connection_quality=CONNECTION_GOOD))
    assert not v.ok


def test_events_bounded_and_callback_errors_counted() -> None:
    def bad_callback(ev: SafetyEvent) -> None:
        raise RuntimeError("logger down")

    sup = make_supervisor(on_event=bad_callback, max_events=3)
    sup.set_phase("approach")
    now, q = smooth_run(sup, 5)
    v = sup.check(q + 0.05, now, ArmSnapshot(q, COMMANDING_ACTIVE, now, connection_quality=CONNECTION_GOOD))
    assert not v.ok and len(v.violations) >= 3
    evs = sup.events()
    assert len(evs) == 3 and sup.dropped_events == len(v.violations) - 3
    assert sup.callback_errors == len(v.violations)
    assert all(e.phase == "approach" and e.time == now for e in evs)
    for e in evs:
        assert math.isfinite(e.violation.value) and str(e.violation)


def test_construction_validation() -> None:
    with pytest.raises(SafetyError, match="dt"):
        SetpointSupervisor(URDF, safety_limits(), dt=0.0)
    with pytest.raises(SafetyError, match="frame"):
        SetpointSupervisor(URDF, safety_limits(), tcp_frame="nope")
    with pytest.raises(SafetyError, match="joints"):
        SetpointSupervisor(urdf("med7").replace('type="revolute"', 'type="fixed"', 1), safety_limits())
    with pytest.raises(SafetyError):
        ArmSnapshot(np.zeros(N), True, 0.0, connection_quality=CONNECTION_GOOD)  # type: ignore[arg-type]
    with pytest.raises(SafetyError):
        ArmSnapshot(np.zeros((2, 2)), 4, 0.0, connection_quality=CONNECTION_GOOD)
    for quality in (True, "2", 2.0, None):
        with pytest.raises(SafetyError, match="connection_quality"):
            ArmSnapshot(np.zeros(N), 4, 0.0, connection_quality=quality)  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        ArmSnapshot(np.zeros(N), 4, 0.0)  # type: ignore[call-arg]  # every snapshot states its quality


def test_a_setpoint_that_was_never_sent_is_withdrawn() -> None:
    """The arm link raised on the send: the supervisor forgets the setpoint, and the stop that follows starts
    from what the arm was last sent — exactly as in a twin supervisor that never saw it."""
    sent, twin = make_supervisor(), make_supervisor()
    now, q = smooth_run(sent, 60)
    smooth_run(twin, 60)
    d = np.array([1.0, 0.5, 0.0, 0.3, 0.0, 0.2, 0.1])
    q_next = HOME + 0.05 * (1.0 - math.cos(2 * math.pi * 0.5 * 61 * DT)) * d
    v = sent.check(q_next, now, ArmSnapshot(q, COMMANDING_ACTIVE, now - 0.002, connection_quality=CONNECTION_GOOD))
    assert v.ok and v.q is not None
    assert not sent.withdraw(v.q.copy())  # only the very array accepted
    assert sent.withdraw(v.q)
    assert not sent.withdraw(v.q)  # once
    assert sent.accepted_count == twin.accepted_count == 60
    assert sent.fast_accepts == twin.fast_accepts
    sent.trip(Violation(ViolationKind.INVALID_INPUT, math.nan, math.nan, None, "send failed"), now)
    twin.trip(Violation(ViolationKind.INVALID_INPUT, math.nan, math.nan, None, "send failed"), now)
    a, b = sent.stop_start(), twin.stop_start()
    assert a is not None and b is not None
    assert np.array_equal(a.q, b.q) and np.array_equal(a.qd, b.qd) and np.array_equal(a.qdd, b.qdd)
    assert np.array_equal(a.q, q)  # the last setpoint sent
    assert not sent.withdraw(q)  # not in RUNNING
