"""The jerk-limited stop (ruckig) and the closed-form braking envelope the supervisor relies on."""

from __future__ import annotations

import math

import numpy as np
import pytest
import ruckig
from hypothesis import example, given, settings
from hypothesis import strategies as st

from safety import (
    STOP_LIMIT_SHRINK,
    JointLimits,
    SafetyError,
    StopPlanningError,
    brake_envelope,
    brake_joint,
    plan_joint_stop,
    predicted_stop_distance,
    stop_acceleration,
    stopping_distance,
)
from safety.braking import brake_bound

N = 7


def limits(a_max: float = 5.0, j_max: float = 50.0) -> JointLimits:
    return JointLimits(
        q_min=np.full(N, -3.0), q_max=np.full(N, 3.0), v_max=1.0, a_max=a_max, max_step=0.01, j_max=j_max
    )


def ruckig_stop(v: np.ndarray, a: np.ndarray, a_max: np.ndarray, j_max: np.ndarray) -> ruckig.Trajectory:
    """The reference: ruckig's own trajectory object for the same stop, computed in one shot."""
    n = v.size
    inp = ruckig.InputParameter(n)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.synchronization = ruckig.Synchronization.No
    inp.current_position = [0.0] * n
    inp.current_velocity = v.tolist()
    inp.current_acceleration = a.tolist()
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = [100.0] * n
    inp.max_acceleration = a_max.tolist()
    inp.max_jerk = j_max.tolist()
    traj = ruckig.Trajectory(n)
    res = ruckig.Ruckig(n).calculate(inp, traj)
    assert res in (ruckig.Result.Working, ruckig.Result.Finished)
    return traj


vel = st.floats(-2.0, 2.0)
acc = st.floats(-8.0, 8.0)


@settings(max_examples=150, deadline=None)
@given(
    st.lists(vel, min_size=N, max_size=N),
    st.lists(acc, min_size=N, max_size=N),
    st.floats(0.5, 10.0),
    st.floats(5.0, 500.0),
)
def test_envelope_matches_ruckig(v: list[float], a: list[float], a_max: float, j_max: float) -> None:
    va, aa = np.array(v), np.array(a)
    am, jm = np.full(N, a_max), np.full(N, j_max)
    env = brake_envelope(va, aa, am, jm)
    traj = ruckig_stop(va, aa, am, jm)
    ex = traj.position_extrema
    assert np.allclose(env.lo, [e.min for e in ex], atol=1e-9, rtol=1e-9)
    assert np.allclose(env.hi, [e.max for e in ex], atol=1e-9, rtol=1e-9)
    assert np.allclose(env.durations, traj.independent_min_durations, atol=1e-9, rtol=1e-9)
    end = np.array([traj.at_time(d)[0][i] for i, d in enumerate(env.durations)])
    assert np.allclose(env.distance, end, atol=1e-9, rtol=1e-9)
    # peak speed: dense samples never exceed it, and come close to it
    ts = np.linspace(0.0, traj.duration, 801)
    speeds = np.abs(np.array([traj.at_time(t)[1] for t in ts]))
    assert np.all(speeds.max(axis=0) <= env.peak_speed + 1e-9)
    assert np.all(speeds.max(axis=0) >= env.peak_speed - j_max * (ts[1] - ts[0]) ** 2 - a_max * (ts[1] - ts[0]))


@settings(max_examples=200, deadline=None)
@given(st.floats(-2.0, 2.0), st.floats(-1.0, 1.0), st.floats(0.5, 10.0), st.floats(5.0, 500.0))
def test_cheap_bound_is_conservative(v: float, a_frac: float, a_max: float, j_max: float) -> None:
    a = a_frac * a_max
    exact = brake_joint(v, a, a_max, j_max)
    peak, excursion = brake_bound(np.array([v]), np.array([a]), np.array([a_max]), np.array([j_max]))
    assert exact.peak_speed <= peak[0] * (1 + 1e-12) + 1e-15
    assert max(-exact.lo, exact.hi) <= excursion[0] * (1 + 1e-12) + 1e-15


def test_known_stop() -> None:
    # v = 1 rad/s, a = 5 rad/s² (accelerating away), a_max = 5, j = 50: ramp 0.2 s, plateau 0.15 s, ramp 0.1 s
    b = brake_joint(1.0, 5.0, 5.0, 50.0)
    assert b.duration == pytest.approx(0.45, abs=1e-12)
    assert b.peak_speed == pytest.approx(1.25, abs=1e-12)
    # from rest with no acceleration nothing moves
    b0 = brake_joint(0.0, 0.0, 5.0, 50.0)
    assert (b0.duration, b0.distance, b0.lo, b0.hi, b0.peak_speed) == (0.0, 0.0, 0.0, 0.0, 0.0)
    # symmetric
    bn = brake_joint(-1.0, -5.0, 5.0, 50.0)
    assert bn.distance == pytest.approx(-b.distance) and bn.lo == pytest.approx(-b.hi)
    # constant-velocity stop with a plateau: d = v²/(2a) + v·a/(2j)
    v, am, j = 0.8, 4.0, 40.0
    assert stopping_distance([v], [0.0], am, j)[0] == pytest.approx(v * v / (2 * am) + v * am / (2 * j), rel=1e-12)
    with pytest.raises(SafetyError, match=r"brake_joint: velocity nan rad/s .* must be finite"):
        brake_joint(math.nan, 0.0, 5.0, 50.0)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=N, max_size=N),
    st.lists(st.floats(-1.0, 1.0), min_size=N, max_size=N),
    st.sampled_from([0.001, 0.002, 0.005, 0.01]),
    st.floats(5.0, 200.0),
)
@example([0.0] * (N - 1) + [2e-05], [0.0] * N, 0.001, 5.0)  # a 4 ms stop: 4 periods exactly (found by CI)
def test_plan_joint_stop_respects_limits(v: list[float], a_frac: list[float], dt: float, j_max: float) -> None:
    jl = limits(a_max=5.0, j_max=j_max)
    q0 = np.linspace(-0.5, 0.5, N)
    v0 = np.array(v)
    a0 = np.array(a_frac) * 5.0
    stop = plan_joint_stop(q0, v0, a0, jl, dt)
    pos, vel, accel = stop.positions, stop.velocities, stop.accelerations
    assert pos.shape == vel.shape == accel.shape and pos.shape[1] == N
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(vel)) and np.all(np.isfinite(accel))
    assert np.all(vel[-1] == 0.0) and np.all(accel[-1] == 0.0)
    assert np.all(np.abs(accel) <= stop_acceleration(jl) * (1 + 1e-9))
    # jerk between samples (finite differences of ruckig's accelerations) within the jerk limit
    a_all = np.vstack([a0, accel])
    jerk = np.diff(a_all, axis=0) / dt
    assert np.all(np.abs(jerk) <= j_max * (1 + 1e-6) + 1e-9)
    # rest position matches the closed form; positions stay inside the closed-form range
    env = brake_envelope(v0, a0, stop_acceleration(jl), jl.j_max)
    assert np.allclose(stop.stopping_distance, env.distance, atol=1e-9)
    assert np.allclose(predicted_stop_distance_state(q0, v0, a0, jl), env.distance)
    assert np.all(pos - q0 >= env.lo - 1e-9) and np.all(pos - q0 <= env.hi + 1e-9)
    assert stop.duration == pytest.approx(env.duration, abs=1e-9)
    # one sample per period up to the rest; when the duration is a whole number of periods ruckig's summed time
    # may fall a rounding short of it and report Finished one update later: one more sample, at rest
    n_min = max(1, math.ceil(env.duration / dt - 1e-9))
    assert n_min <= len(pos) <= max(1, math.ceil(env.duration / dt + 1e-6))
    if len(pos) > n_min:  # the extra sample is the rest itself: no motion, no velocity, no acceleration
        assert np.all(vel[n_min - 1 :] == 0.0) and np.all(accel[n_min - 1 :] == 0.0)
        assert np.all(pos[n_min:] == pos[n_min - 1])


def predicted_stop_distance_state(q: np.ndarray, v: np.ndarray, a: np.ndarray, jl: JointLimits) -> np.ndarray:
    from safety import MotionState

    return predicted_stop_distance(MotionState(q, v, a), jl)


def test_stop_from_above_acceleration_limit_and_rest() -> None:
    jl = limits()
    stop = plan_joint_stop(np.zeros(N), np.full(N, 0.3), np.full(N, 8.0), jl, 0.001)  # |a| > a_max at start
    assert np.all(np.abs(stop.accelerations[1:]) <= 8.0 + 1e-9)
    assert np.all(stop.velocities[-1] == 0.0)
    rest = plan_joint_stop(np.ones(N), np.zeros(N), np.zeros(N), jl, 0.005)
    assert rest.positions.shape == (1, N) and np.all(rest.positions == 1.0) and rest.duration == 0.0


def test_stop_shrinks_acceleration() -> None:
    jl = limits(a_max=4.0)
    assert np.all(stop_acceleration(jl) == 4.0 * (1 - STOP_LIMIT_SHRINK))
    stop = plan_joint_stop(np.zeros(N), np.full(N, 1.0), np.zeros(N), jl, 0.001)
    assert np.max(np.abs(stop.accelerations)) <= 4.0 * (1 - STOP_LIMIT_SHRINK) + 1e-12
    assert np.max(np.abs(stop.accelerations)) >= 4.0 * (1 - 1e-5)  # it does use the limit


@pytest.mark.parametrize(
    "q, qd, qdd, dt",
    [
        (np.full(N, math.nan), np.zeros(N), np.zeros(N), 0.005),
        (np.zeros(N), np.full(N, math.inf), np.zeros(N), 0.005),
        (np.zeros(N), np.zeros(N), np.zeros(3), 0.005),
        (np.zeros(N), np.zeros(N), np.zeros(N), 0.0),
        (np.zeros(N), np.zeros(N), np.zeros(N), math.nan),
        (["0.0"] * N, np.zeros(N), np.zeros(N), 0.005),  # text: numpy would parse it
        (np.zeros(N), [True] * N, np.zeros(N), 0.005),  # bools: True would be 1 rad/s
    ],
)
def test_plan_joint_stop_refuses_bad_input(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, dt: float) -> None:
    with pytest.raises(StopPlanningError):
        plan_joint_stop(q, qd, qdd, limits(), dt)
