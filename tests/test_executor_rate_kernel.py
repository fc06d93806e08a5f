"""The compiled resolved-rate step (``runtime.executor._rate_kernel``) against its Python reference.

Real Med 7 and Med 14 models, Pinocchio on both sides. The kernel must be built (``pip install`` builds it):
these tests fail, not skip, when it is missing — the executor would then silently step in Python.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hardware.kinematics import RobotKinematics
from runtime.executor import ExecutorError
from runtime.executor.acceleration_governor import JointAccelerationGovernor
from runtime.executor.executor import Drive, TipKinematics
from runtime.executor.rate_kernel import PARITY_TOLERANCE, NativeRateStep, native_rate_step
from runtime.executor.resolved_rate import RateGains, ResolvedRateController
from safety.tool_kinematics import chain_description

DT = 1e-3
HOME = np.array([0.0, 0.7034, 0.0, -1.7907, 0.0, 0.6475, 0.0])


@pytest.fixture(scope="module", params=["med7", "med14"])
def kin(request: pytest.FixtureRequest) -> RobotKinematics:
    return RobotKinematics(request.param)


def _pair(kin: RobotKinematics, gains: RateGains | None = None) -> tuple[ResolvedRateController, NativeRateStep]:
    ctl = ResolvedRateController(kin, DT, gains)
    native, why = native_rate_step(ctl, JointAccelerationGovernor(2.0, DT))
    assert native is not None, why
    return ctl, native


def _tip_pose(kin: RobotKinematics, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    data = kin.model.createData()
    pin.framesForwardKinematics(kin.model, data, q)
    M = data.oMf[kin.tcp_id]
    return np.array(M.translation), np.ascontiguousarray(M.rotation)


def test_the_kernel_is_built_and_the_executor_drive_uses_it(kin: RobotKinematics) -> None:
    ctl = ResolvedRateController(kin, DT)
    drive = Drive(ctl, JointAccelerationGovernor(2.0, DT), TipKinematics(kin))
    assert drive.native, drive.native_refused
    assert not Drive(ctl, JointAccelerationGovernor(2.0, DT), TipKinematics(kin), native=False).native


def test_the_description_names_the_arms_joints_and_tip(kin: RobotKinematics) -> None:
    joints, frame = chain_description(kin.model, kin.tcp_id)
    assert joints.shape == (kin.model.nq, 17) and frame.shape == (13,)
    assert joints[:, 1].tolist() == [float(kin.model.parents[i]) for i in range(1, kin.model.njoints)]
    assert frame[0] == kin.model.frames[kin.tcp_id].parentJoint


def test_an_arm_the_kernel_cannot_represent_keeps_the_python_path() -> None:
    """A prismatic joint: NativeRateStep refuses it by name, and the Drive steps in Python."""
    model = pin.Model()
    j = model.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), "slide")
    model.addFrame(pin.Frame("tcp", j, pin.SE3.Identity(), pin.FrameType.OP_FRAME))

    class _Kin:
        tcp_id = model.getFrameId("tcp")

    _Kin.model = model  # type: ignore[attr-defined]

    class _Ctl:
        kinematics = _Kin()
        dt = DT

    with pytest.raises(ExecutorError, match="JointModelPX.*supports"):
        NativeRateStep(_Ctl(), JointAccelerationGovernor(2.0, DT))  # type: ignore[arg-type]


def _chain(ctl: ResolvedRateController, native: NativeRateStep, q0: np.ndarray, dp: np.ndarray, v: np.ndarray,
           steps: int) -> float:
    """Largest |Δq| [rad] between the two paths over a chain of steps (the governor's memory included)."""
    gov = JointAccelerationGovernor(2.0, DT)
    p, R = _tip_pose(ctl.kinematics, q0)
    p = p + dp
    qa, qb = q0.copy(), q0.copy()
    worst = 0.0
    native.reset()
    for _ in range(steps):
        cmd = ctl.step(qa, p, v, R)
        qa_next = gov(qa, cmd.q_next)
        qb_next, e = native.step(qb, p, v, R)
        assert abs(e - cmd.position_error) <= 1e-12
        worst = max(worst, float(np.abs(qa_next - qb_next).max()))
        qa, qb = qa_next, qb_next
        p = p + v * DT
    return worst


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    frac=st.lists(st.floats(0.03, 0.97), min_size=7, max_size=7),
    dp=st.lists(st.floats(-0.02, 0.02), min_size=3, max_size=3),
    v=st.lists(st.floats(-0.3, 0.3), min_size=3, max_size=3),
)
def test_random_configurations_match_the_python_controller(
    kin: RobotKinematics, frac: list[float], dp: list[float], v: list[float]
) -> None:
    """Across the joint ranges (near the limits: the null-space term; fast references: the scaling and the
    governor), five chained steps agree with the reference to 1e-10 rad."""
    ctl, native = _pair(kin)
    q0 = kin.q_lower + np.array(frac) * (kin.q_upper - kin.q_lower)
    assert _chain(ctl, native, q0, np.array(dp), np.array(v), 5) <= 1e-10


def test_the_probe_branches_match_to_the_parity_tolerance(kin: RobotKinematics) -> None:
    ctl, native = _pair(kin)
    near_limit = kin.q_upper * 0.95
    stretched = np.zeros(7)
    stretched[1] = 0.02  # straight arm: the singularity damping
    for q0, dp, v in (
        (HOME, np.array([0.001, 0.0, 0.0]), np.array([0.01, 0.0, 0.0])),
        (near_limit, np.array([0.0, 0.001, 0.0]), np.zeros(3)),
        (stretched, np.array([0.003, 0.0, -0.001]), np.array([0.02, 0.0, 0.0])),
        (HOME, np.array([0.08, 0.05, -0.05]), np.array([0.8, 0.5, -0.5])),  # scaled and governed
    ):
        assert _chain(ctl, native, q0, dp, v, 8) <= PARITY_TOLERANCE


def test_a_setpoint_it_did_not_produce_restarts_the_governor_from_rest(kin: RobotKinematics) -> None:
    ctl, native = _pair(kin)
    p, R = _tip_pose(kin, HOME)
    v = np.array([0.2, 0.0, 0.0])
    gov = JointAccelerationGovernor(2.0, DT)
    q1, _ = native.step(HOME, p + 0.01, v, R)
    gov(HOME, ctl.step(HOME, p + 0.01, v, R).q_next)
    q_other = q1 + 1e-9  # not the kernel's output: from rest
    q2, _ = native.step(q_other, p + 0.01, v, R)
    expected = gov(q_other, ctl.step(q_other, p + 0.01, v, R).q_next)
    assert np.abs(q2 - expected).max() <= 1e-12
    # each continuing from its own output keeps its velocity
    q3, _ = native.step(q2, p + 0.01, v, R)
    assert np.abs(q3 - gov(expected, ctl.step(expected, p + 0.01, v, R).q_next)).max() <= 1e-12


@pytest.mark.parametrize("which", ["q_cmd", "p_ref", "v_ref"])
def test_a_nan_input_fails_closed_naming_it(kin: RobotKinematics, which: str) -> None:
    _, native = _pair(kin)
    p, R = _tip_pose(kin, HOME)
    args = {"q_cmd": HOME.copy(), "p_ref": p, "v_ref": np.zeros(3)}
    args[which] = args[which].copy()
    args[which][1] = math.nan
    expected = {"q_cmd": "q must be finite", "p_ref": "p_ref", "v_ref": "v_ref"}[which]
    with pytest.raises(ExecutorError, match=expected):
        native.step(args["q_cmd"], args["p_ref"], args["v_ref"], R)


def test_wrong_arrays_are_refused_by_name(kin: RobotKinematics) -> None:
    _, native = _pair(kin)
    p, R = _tip_pose(kin, HOME)
    with pytest.raises(ExecutorError, match="q_cmd.*7 values"):
        native.step(HOME[:6].copy(), p, np.zeros(3), R)
    with pytest.raises(ExecutorError, match="R_ref"):
        native.step(HOME, p, np.zeros(3), np.asfortranarray(R))  # not row-major
    with pytest.raises(ExecutorError, match="p_ref"):
        native.step(HOME, p.astype(np.float32), np.zeros(3), R)


@settings(max_examples=80, deadline=None)
@given(
    rows=st.integers(0, 9),
    cols=st.sampled_from([16, 17, 18]),
    fill=st.floats(allow_nan=True, allow_infinity=True, width=64),
    frame_parent=st.integers(-2, 12),
)
def test_the_kernel_refuses_bad_descriptions_with_a_clear_error(
    rows: int, cols: int, fill: float, frame_parent: int
) -> None:
    """Any description: either a model (7 valid revolute joints) or a ValueError/TypeError, never a crash."""
    from runtime.executor import _rate_kernel

    kin = RobotKinematics("med7")
    joints, frame = chain_description(kin.model, kin.tcp_id)
    bad = np.full((rows, cols), fill)
    if rows and cols == 17:
        bad[:, :] = joints[:rows] if rows <= 7 else np.vstack([joints, joints[:2]])[:rows]
        bad[rows - 1, 0] = fill
    fr = frame.copy()
    fr[0] = frame_parent
    ones = np.ones(7)
    try:
        k = _rate_kernel.RateKernel(bad, fr, DT, 100.0, 100.0, 1e-4, 1e-2, 0.01, 0.8, -5.0,
                                    ones, ones, ones, ones, ones, ones)
    except (ValueError, TypeError) as e:
        assert str(e)
    else:
        assert (k.nq, rows, cols) == (7, 7, 17) and 1 <= frame_parent <= 7 and fill in (0.0, 1.0, 2.0)
