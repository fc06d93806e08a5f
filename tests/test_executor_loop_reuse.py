"""What the streaming loop reuses instead of recomputing (real Med 7 model, real supervisor, Pinocchio).

* the supervisor's tip of its last accepted setpoint (``last_tip``) is the forward kinematics of that very
  setpoint — so the loop's cautery distance may use it for the commanded tip instead of a second FK;
* the loop reuses it only when the supervisor's model and the loop's kinematics agree (``_same_tip``); a
  supervisor built for another tool is detected and the loop then computes its own FK;
* the acceleration governor's cheap "is this my own last output" test (a list comparison instead of
  ``np.array_equal``) still recognises a copy of its output and restarts from rest on anything else.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hardware.kinematics import RobotKinematics
from runtime.executor.executor import JointAccelerationGovernor
from runtime.executor.streaming_loop import _same_tip
from safety import (
    COMMANDING_ACTIVE,
    CONNECTION_GOOD,
    ArmSnapshot,
    SafetyError,
    SafetyLimits,
    SetpointSupervisor,
    WorkspaceBox,
    joint_limits_from_urdf,
)

N = 7
HOME = np.array([0.0, 0.7034, 0.0, -1.7907, 0.0, 0.6475, 0.0])


def _tool(z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, z]
    return T


KIN = RobotKinematics("med7", _tool(0.15))


def _supervisor(urdf: str, dt: float = 0.001) -> SetpointSupervisor:
    jl = joint_limits_from_urdf(urdf, margin=math.radians(5.0), velocity_scale=0.5, a_max=5.0, max_step=0.005)
    box = WorkspaceBox.from_corners([-3.0] * 3, [3.0] * 3)
    return SetpointSupervisor(urdf, SafetyLimits(jl, box, 0.2, 0.02, 0.05, 0.02, 0.01), dt=dt)


def test_last_tip_is_the_forward_kinematics_of_the_last_accepted_setpoint() -> None:
    sup = _supervisor(KIN.urdf)
    assert sup.last_tip is None
    d = np.array([1.0, 0.5, -0.4, 0.3, 0.2, 0.2, 0.1])
    now, meas = 5.0, HOME.copy()
    for k in range(120):
        q = HOME + 0.05 * (1.0 - math.cos(2 * math.pi * 0.5 * (k + 1) * 0.001)) * d
        v = sup.check(q, now, ArmSnapshot(meas, COMMANDING_ACTIVE, now, connection_quality=CONNECTION_GOOD))
        assert v.ok
        tip, last = sup.last_tip, sup.last_accepted
        assert tip is not None and last is not None and np.array_equal(last, q)
        np.testing.assert_allclose(tip, KIN.tcp_position(q), rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(sup.tip(q), tip, rtol=0.0, atol=1e-12)
        meas = q
        now += 0.001
    # a refused setpoint leaves the tip of the last ACCEPTED one
    before = sup.last_tip
    assert not sup.check(q + 0.1, now, ArmSnapshot(meas, COMMANDING_ACTIVE, now, connection_quality=CONNECTION_GOOD)).ok
    assert np.array_equal(sup.last_tip, before)
    # the copy handed out is the caller's
    before[0] += 1.0
    assert not np.array_equal(sup.last_tip, before)
    with pytest.raises(SafetyError, match="shape"):
        sup.tip(np.zeros(6))


def test_the_loop_reuses_the_supervisor_tip_only_when_both_models_agree() -> None:
    data = KIN.model.createData()
    assert _same_tip(_supervisor(KIN.urdf), KIN, KIN.model, data, KIN.tcp_id)
    other = RobotKinematics("med7", _tool(0.16)).urdf  # a supervisor for another tool: 1 cm off
    assert not _same_tip(_supervisor(other), KIN, KIN.model, data, KIN.tcp_id)
    shifted = RobotKinematics("med7", _tool(0.15 + 1e-7)).urdf  # even 0.1 µm off is refused
    assert not _same_tip(_supervisor(shifted), KIN, KIN.model, data, KIN.tcp_id)


def test_governor_recognises_only_its_own_last_output() -> None:
    dt = 0.001
    gov = JointAccelerationGovernor(2.0, dt)
    q0 = HOME.copy()
    step = np.full(N, 1e-4)
    out1 = gov(q0, q0 + step)  # from rest: limited to a_max·dt² per joint
    np.testing.assert_allclose(out1 - q0, 2.0 * dt * dt, rtol=1e-9)
    # continuing from a COPY of its output (what the loop passes back: the supervisor's copy) keeps the speed
    out2 = gov(np.array(out1), np.array(out1) + step)
    np.testing.assert_allclose(out2 - out1, 2.0 * (2.0 * dt * dt), rtol=1e-9)
    # another setpoint than its own last output restarts from rest
    out3 = gov(out2 + 1e-9, out2 + 1e-9 + step)
    np.testing.assert_allclose(out3 - (out2 + 1e-9), 2.0 * dt * dt, rtol=1e-6)
