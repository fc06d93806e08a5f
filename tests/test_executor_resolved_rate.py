"""Resolved-rate control on the real Pinocchio model: Jacobian, DLS invariants, closed-loop tracking,
singular path, joint-limit avoidance in the null space, uniform velocity scaling."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.kinematics import RobotKinematics
from runtime.cell_config import load_cell_config
from runtime.executor import (
    CartesianReference,
    ExecutorError,
    RateGains,
    ReferenceLimits,
    ResolvedRateController,
    joint_speed_bound,
)
from safety.clamps import scale_to_velocity_limits

CELL = load_cell_config("sim")
HOME = np.array(CELL.robot.home_joints)
SAFETY_JOINT_ACC = CELL.safety.joint_acceleration  # [rad/s²]


def _tool() -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = CELL.robot.tool.tcp_xyz
    return T


KIN = RobotKinematics(CELL.robot.model, _tool())


def _t_base_task() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    T[0, 3] = 0.2
    return T


def _pose(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    M = KIN.tcp_pose(q)
    return M[:3, 3], M[:3, :3]


def test_sim_home_tip_points_down_at_the_task_start() -> None:
    p, R = _pose(HOME)
    np.testing.assert_allclose(p, [0.5, 0.0, 0.05], atol=2e-4)
    np.testing.assert_allclose(R[:, 2], [0.0, 0.0, -1.0], atol=1e-3)


def test_controller_jacobian_matches_finite_differences() -> None:
    ctl = ResolvedRateController(KIN, 0.005)
    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(10):
        q = rng.uniform(KIN.q_lower * 0.9, KIN.q_upper * 0.9)
        J = ctl.jacobian(q)
        for j in range(7):
            dq = np.zeros(7)
            dq[j] = h
            Mp, Mm = KIN.tcp_pose(q + dq), KIN.tcp_pose(q - dq)
            lin = (Mp[:3, 3] - Mm[:3, 3]) / (2 * h)
            ang = pin.log3(Mp[:3, :3] @ Mm[:3, :3].T) / (2 * h)
            np.testing.assert_allclose(J[:3, j], lin, atol=1e-7)
            np.testing.assert_allclose(J[3:, j], ang, atol=1e-7)


def _exact_twist_step(ctl: ResolvedRateController, q: np.ndarray, twist: np.ndarray):
    """Step with zero pose error so that the controller's twist is exactly ``twist``."""
    p, R = _pose(q)
    return ctl.step(q, p + twist[:3] * ctl.dt, twist[:3], R, twist[3:])


def test_undamped_full_rank_dls_is_the_exact_minimum_norm_solution() -> None:
    gains = RateGains(lambda_max=0.0, lambda_floor=0.0, k_null=0.0, velocity_scale=1.0)
    ctl = ResolvedRateController(KIN, 0.005, gains)
    rng = np.random.default_rng(11)
    for _ in range(10):
        q = HOME + rng.normal(0.0, 0.2, 7)
        twist = rng.normal(0.0, 1.0, 6) * np.array([0.02, 0.02, 0.02, 0.05, 0.05, 0.05])
        cmd = _exact_twist_step(ctl, q, twist)
        assert cmd.scale == 1.0 and cmd.damping == 0.0
        J = ctl.jacobian(q)
        np.testing.assert_allclose(J @ cmd.qdot, twist, atol=1e-10)
        # minimum norm: no component in the null space of J
        N = np.eye(7) - np.linalg.pinv(J) @ J
        assert np.linalg.norm(N @ cmd.qdot) < 1e-10
        np.testing.assert_allclose(cmd.q_next, q + cmd.qdot * ctl.dt, atol=1e-15)


@settings(max_examples=100, deadline=None)
@given(w_a=st.floats(0.0, 0.2), w_b=st.floats(0.0, 0.2))
def test_property_damping_rises_as_manipulability_falls(w_a: float, w_b: float) -> None:
    g = RateGains()
    ctl = ResolvedRateController(KIN, 0.005, g)
    lo, hi = sorted((w_a, w_b))
    assert ctl.damping_squared(lo) >= ctl.damping_squared(hi)
    assert ctl.damping_squared(0.0) == pytest.approx(g.lambda_floor**2 + g.lambda_max**2)
    if hi >= g.w0:
        assert ctl.damping_squared(hi) == pytest.approx(g.lambda_floor**2)
    if lo < g.w0:
        assert ctl.damping_squared(lo) > g.lambda_floor**2


def _elbow_path(s: float) -> np.ndarray:
    """Joint path through the stretched elbow (A4 = 0 at s = 0.5)."""
    qa = np.array([0.1, 0.5, 0.2, -0.3, 0.3, 0.8, 0.1])
    qb = qa.copy()
    qb[3] = 0.3
    return qa + s * (qb - qa)


def test_damping_is_reported_and_rises_towards_the_stretched_elbow() -> None:
    ctl = ResolvedRateController(KIN, 0.005)
    ws, lams = [], []
    for s in np.linspace(0.0, 0.5, 11):
        q = _elbow_path(float(s))
        cmd = _exact_twist_step(ctl, q, np.zeros(6))
        ws.append(cmd.manipulability)
        lams.append(cmd.damping)
        assert cmd.manipulability == pytest.approx(KIN.manipulability(q), rel=1e-6, abs=1e-8)
    assert ws[-1] < 1e-6
    assert np.all(np.diff(ws) < 0) and np.all(np.diff(lams) > 0)
    assert lams[-1] == pytest.approx(math.hypot(ctl.gains.lambda_max, ctl.gains.lambda_floor), rel=1e-3)


def test_joint_speed_bounded_near_the_singularity_by_the_damping() -> None:
    q = _elbow_path(0.5 - 1e-5)  # A4 ≈ 6e-6 rad
    damped = ResolvedRateController(KIN, 0.005, RateGains(k_null=0.0, velocity_scale=1.0))
    undamped = ResolvedRateController(
        KIN, 0.005, RateGains(lambda_max=0.0, lambda_floor=1e-9, k_null=0.0, velocity_scale=1.0)
    )
    rng = np.random.default_rng(5)
    worst_damped, worst_undamped = 0.0, 0.0
    for _ in range(20):
        twist = rng.normal(0.0, 1.0, 6)
        twist *= 0.005 / np.linalg.norm(twist)  # 5 mm/s-scale twist
        cd = _exact_twist_step(damped, q, twist)
        assert cd.scale == 1.0  # bounded by the damping, not by the scaling
        assert np.linalg.norm(cd.qdot) <= np.linalg.norm(twist) / (2 * cd.damping) * (1 + 1e-9)
        worst_damped = max(worst_damped, float(np.abs(cd.qdot).max()))
        cu = _exact_twist_step(undamped, q, twist)
        worst_undamped = max(worst_undamped, float(np.abs(cu.qdot).max() / cu.scale))
    assert worst_damped < 0.1
    assert worst_undamped > 10 * worst_damped  # the configuration really is singular


def test_tracks_the_cartesian_reference_within_1mm_in_closed_loop() -> None:
    T = _t_base_task()
    p0, R0 = _pose(HOME)
    wp = np.array([[0.0, -0.36, 0.09], [0.09, -0.40, 0.07], [-0.08, -0.44, 0.04], [0.03, -0.42, 0.03]])
    for rate in (200.0, 1000.0):
        dt = 1.0 / rate
        ref = CartesianReference(p0, wp, T, ReferenceLimits.from_control(CELL.control), dt)
        ctl = ResolvedRateController(KIN, dt)
        q = HOME.copy()
        worst_p, worst_r = 0.0, 0.0
        while True:
            sp = ref.step()
            cmd = ctl.step(q, sp.p, sp.v, R0)
            q = cmd.q_next
            p, R = _pose(q)
            worst_p = max(worst_p, float(np.linalg.norm(p - sp.p)))
            worst_r = max(worst_r, float(np.linalg.norm(pin.log3(R0 @ R.T))))
            assert np.all(np.abs(cmd.qdot) <= ctl.qdot_max * (1 + 1e-12))
            if sp.finished:
                break
        for _ in range(int(0.2 * rate)):  # settle on the final point
            cmd = ctl.step(q, sp.p, sp.v, R0)
            q = cmd.q_next
        p, R = _pose(q)
        assert worst_p < 1e-3, f"{rate} Hz: tracking error {worst_p * 1e3:.3f} mm"
        assert worst_r < 1e-3, f"{rate} Hz: orientation error {worst_r:.2e} rad"
        assert np.linalg.norm(p - ref.final_position) < 1e-5


def _run_singular_path(gains: RateGains, dt: float = 0.005, duration: float = 2.0, push: float = 0.005):
    """Follow the tip pose of the elbow path, pushed ``push`` [m] outward (beyond reach at the stretch)."""
    data = KIN.model.createData()
    pin.forwardKinematics(KIN.model, data, _elbow_path(0.5))
    u = data.oMi[6].translation - data.oMi[2].translation  # shoulder → wrist: the lost direction
    u /= np.linalg.norm(u)
    dq_ds = _elbow_path(1.0) - _elbow_path(0.0)
    ctl = ResolvedRateController(KIN, dt, gains)
    q = _elbow_path(0.0)
    qdots, ws, lams = [np.zeros(7)], [], []
    n = int(round(duration / dt))
    for k in range(n + 40):
        t = min((k + 1) * dt, duration)
        s = 0.5 * (1 - math.cos(math.pi * t / duration))
        sd = 0.5 * math.pi / duration * math.sin(math.pi * t / duration)
        qs = _elbow_path(s)
        M = KIN.tcp_pose(qs)
        tw = KIN.tcp_jacobian(qs) @ (dq_ds * sd)
        b, bd = math.sin(math.pi * s) ** 2, math.sin(2 * math.pi * s) * math.pi * sd
        cmd = ctl.step(q, M[:3, 3] + push * b * u, tw[:3] + push * bd * u, M[:3, :3], tw[3:])
        q = cmd.q_next
        qdots.append(cmd.qdot)
        ws.append(cmd.manipulability)
        lams.append(cmd.damping)
    Qd = np.array(qdots)
    acc = np.abs(np.diff(Qd, axis=0)).max(axis=0) / dt
    final_err = float(np.linalg.norm(KIN.tcp_position(q) - M[:3, 3]))
    return Qd, acc, np.array(ws), np.array(lams), final_err, ctl


@pytest.mark.parametrize("dt", [0.005, 0.001])
def test_path_through_the_stretched_elbow_has_no_joint_velocity_spike(dt: float) -> None:
    Qd, acc, ws, lams, final_err, ctl = _run_singular_path(RateGains(), dt=dt)
    assert ws.min() < 1e-3  # the path does cross the singular region
    assert lams.max() > 0.9 * ctl.gains.lambda_max
    assert np.all(np.abs(Qd) <= ctl.qdot_max * (1 + 1e-12))
    assert acc.max() <= SAFETY_JOINT_ACC, f"joint acceleration {acc.max():.2f} rad/s² (spike)"
    assert final_err < 1e-3
    # The same path without damping spikes: the check above can fail.
    _, acc_u, *_ = _run_singular_path(RateGains(lambda_max=0.0, lambda_floor=0.0), dt=dt)
    assert acc_u.max() > 10 * SAFETY_JOINT_ACC


def _near_a1_limit() -> np.ndarray:
    q = HOME.copy()
    q[0] = 2.8  # A1 at 94 % of its +170° limit
    return q


def test_null_space_moves_a_joint_away_from_its_limit_without_moving_the_tip() -> None:
    q0 = _near_a1_limit()
    p0, R0 = _pose(q0)
    ctl = ResolvedRateController(KIN, 0.005)
    cmd = ctl.step(q0, p0, np.zeros(3), R0)
    J = ctl.jacobian(q0)
    assert cmd.qdot[0] < -0.01  # A1 driven back from its upper limit
    assert np.linalg.norm(J @ cmd.qdot) < 1e-6 * np.linalg.norm(cmd.qdot)
    q = q0.copy()
    for _ in range(200):  # 1 s
        q = ctl.step(q, p0, np.zeros(3), R0).q_next
    p, R = _pose(q)
    assert q0[0] - q[0] > 0.03
    assert np.linalg.norm(p - p0) < 1e-5
    assert np.linalg.norm(pin.log3(R0 @ R.T)) < 1e-5
    # Without the null-space term nothing moves.
    off = ResolvedRateController(KIN, 0.005, RateGains(k_null=0.0))
    assert np.abs(off.step(q0, p0, np.zeros(3), R0).qdot).max() < 1e-9


def test_null_space_term_does_not_change_the_tip_twist() -> None:
    q = _near_a1_limit()
    twist = np.array([0.01, -0.02, 0.005, 0.0, 0.02, -0.01])
    with_null = _exact_twist_step(ResolvedRateController(KIN, 0.005), q, twist)
    without = _exact_twist_step(ResolvedRateController(KIN, 0.005, RateGains(k_null=0.0)), q, twist)
    J = KIN.tcp_jacobian(q)
    np.testing.assert_allclose(J @ with_null.qdot, J @ without.qdot, atol=1e-8)
    assert np.linalg.norm(with_null.qdot - without.qdot) > 1e-3
    # In the middle band (sim home) the avoidance term is exactly zero: no drift.
    ctl = ResolvedRateController(KIN, 0.005)
    np.testing.assert_array_equal(ctl.null_space_velocity(np.zeros(7)), np.zeros(7))


def test_uniform_scaling_keeps_direction_and_caps_every_joint() -> None:
    q = HOME.copy()
    twist = np.array([0.05, 0.03, -0.02, 0.0, 0.0, 0.03])
    free = ResolvedRateController(KIN, 0.005, RateGains(velocity_scale=1.0, k_null=0.0))
    capped = ResolvedRateController(KIN, 0.005, RateGains(velocity_scale=0.2, k_null=0.0))
    probe = _exact_twist_step(free, q, twist)
    twist *= 0.5 / float(np.max(np.abs(probe.qdot) / free.qdot_max))  # half the data-sheet limits
    a = _exact_twist_step(free, q, twist)
    b = _exact_twist_step(capped, q, twist)  # 2.5 × its 20 % cap
    assert a.scale == 1.0 and b.scale < 1.0
    np.testing.assert_allclose(b.qdot, a.qdot * b.scale, rtol=1e-9)
    ratio = np.abs(b.qdot) / capped.qdot_max
    assert ratio.max() == pytest.approx(1.0, rel=1e-12)
    # the same as the safety package's clamp applied to the unscaled command
    ref_qdot, ref_scale = scale_to_velocity_limits(a.qdot, capped.qdot_max)
    assert b.scale == pytest.approx(ref_scale, rel=1e-12)
    np.testing.assert_allclose(b.qdot, ref_qdot, rtol=1e-9, atol=1e-15)


def test_explicit_qdot_bound_is_used() -> None:
    bound = np.full(7, 0.05)
    ctl = ResolvedRateController(KIN, 0.005, qdot_max=bound)
    p, R = _pose(HOME)
    cmd = ctl.step(HOME, p + [0.05, 0.0, 0.0], np.zeros(3), R)
    assert np.abs(cmd.qdot).max() == pytest.approx(0.05, rel=1e-12)
    with pytest.raises(ExecutorError, match="exceeds the data-sheet"):
        ResolvedRateController(KIN, 0.005, qdot_max=KIN.v_max * 1.1)


def test_joint_speed_bound_respects_speed_and_step_limits() -> None:
    safety = CELL.safety
    for dt in (0.005, 0.001):
        bound = joint_speed_bound(KIN, dt, safety)
        assert np.all(bound <= 0.9 * safety.joint_velocity_scale * KIN.v_max + 1e-15)
        assert np.all(bound * dt <= 0.9 * safety.max_step + 1e-15)
        ctl = ResolvedRateController(KIN, dt, qdot_max=bound)
        p, R = _pose(HOME)
        cmd = ctl.step(HOME, p + [0.05, 0.02, -0.02], np.zeros(3), R)
        assert np.all(np.abs(cmd.q_next - HOME) <= 0.9 * safety.max_step + 1e-15)
    # at 200 Hz the per-setpoint step (5 mrad) is the tighter limit for A6, A7
    b200 = joint_speed_bound(KIN, 0.005, safety)
    assert b200[6] == pytest.approx(0.9 * safety.max_step / 0.005)


def test_invalid_inputs_are_refused() -> None:
    ctl = ResolvedRateController(KIN, 0.005)
    p, R = _pose(HOME)
    q = HOME.copy()
    q[3] = math.nan
    with pytest.raises(ExecutorError, match="q must be finite"):
        ctl.step(q, p, np.zeros(3), R)
    with pytest.raises(ExecutorError, match="shape"):
        ctl.step(HOME[:6], p, np.zeros(3), R)
    with pytest.raises(ExecutorError, match=r"p_ref \[m\] must be finite"):
        ctl.step(HOME, p + [math.nan, 0.0, 0.0], np.zeros(3), R)
    with pytest.raises(ExecutorError, match="kp·dt"):
        ResolvedRateController(KIN, 0.1, RateGains(kp=20.0))
    with pytest.raises(ExecutorError, match="velocity_scale"):
        RateGains(velocity_scale=1.5)
    with pytest.raises(ExecutorError, match="w0"):
        RateGains(w0=0.0)
