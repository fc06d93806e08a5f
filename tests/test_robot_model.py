"""Robot model: URDF from FACTS §3 loaded with Pinocchio; zero-pose heights; finite-difference Jacobians."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from hardware.errors import RobotDescriptionError
from hardware.kinematics import RobotKinematics
from hardware.robot_description import ROBOT_MODELS, robot_spec, urdf


def _tool(xyz: tuple[float, float, float] = (0.01, -0.02, 0.15), rpy: tuple[float, float, float] = (0.1, -0.2, 0.3)):
    T = np.eye(4)
    T[:3, :3] = pin.rpy.rpyToMatrix(*rpy)
    T[:3, 3] = xyz
    return T


@pytest.mark.parametrize(("model", "height"), [("med7", 1.266), ("med14", 1.3055)])
def test_link_ee_height_at_zero_pose(model: str, height: float) -> None:
    kin = RobotKinematics(model)
    T = kin.frame_pose(np.zeros(7), "link_ee")
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.0, height], atol=1e-9)
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)


@pytest.mark.parametrize("model", sorted(ROBOT_MODELS))
def test_limits_match_facts(model: str) -> None:
    kin = RobotKinematics(model)
    spec = robot_spec(model)
    deg = np.degrees(kin.q_upper)
    np.testing.assert_allclose(deg, [170, 120, 170, 120, 170, 120, 175], atol=1e-6)
    np.testing.assert_allclose(kin.q_lower, -kin.q_upper)
    expected_v = {"med7": [98, 98, 100, 130, 140, 180, 180], "med14": [85, 85, 100, 75, 130, 135, 135]}[model]
    np.testing.assert_allclose(np.degrees(kin.v_max), expected_v, atol=1e-6)
    assert spec.mass == {"med7": 25.5, "med14": 32.3}[model]


@pytest.mark.parametrize("model", sorted(ROBOT_MODELS))
def test_tcp_frame_is_tool_offset_from_flange(model: str) -> None:
    T_tool = _tool()
    kin = RobotKinematics(model, T_tool)
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = rng.uniform(kin.q_lower, kin.q_upper)
        np.testing.assert_allclose(kin.tcp_pose(q), kin.frame_pose(q, "link_ee") @ T_tool, atol=1e-9)


@pytest.mark.parametrize("model", sorted(ROBOT_MODELS))
def test_jacobian_matches_finite_differences(model: str) -> None:
    """Column j of the LOCAL_WORLD_ALIGNED Jacobian equals the central difference of the tip's pose in q_j."""
    kin = RobotKinematics(model, _tool())
    rng = np.random.default_rng(20261214)
    h = 1e-6
    for _ in range(20):
        q = rng.uniform(kin.q_lower * 0.9, kin.q_upper * 0.9)
        J = kin.tcp_jacobian(q)
        assert J.shape == (6, 7)
        T0 = kin.tcp_pose(q)
        for j in range(7):
            dq = np.zeros(7)
            dq[j] = h
            Tp, Tm = kin.tcp_pose(q + dq), kin.tcp_pose(q - dq)
            v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            # angular velocity in the world frame: vee(dR R^T)
            dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h)
            W = dR @ T0[:3, :3].T
            w = np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2
            np.testing.assert_allclose(J[:3, j], v, atol=1e-6)
            np.testing.assert_allclose(J[3:, j], w, atol=1e-6)


def test_manipulability_vanishes_at_stretched_singularity() -> None:
    kin = RobotKinematics("med7", _tool((0, 0, 0.15), (0, 0, 0)))
    assert kin.manipulability(np.zeros(7)) < 1e-9
    assert kin.manipulability(np.array([0.0, 0.7, 0.0, -1.8, 0.0, 0.65, 0.0])) > 1e-3


def test_unknown_model_lists_valid_ones() -> None:
    with pytest.raises(RobotDescriptionError, match=r"med9.*\['med14', 'med7'\]"):
        urdf("med9")


def test_bad_tool_transform_refused() -> None:
    T = np.eye(4)
    T[0, 0] = 2.0
    with pytest.raises(RobotDescriptionError, match="rotation"):
        urdf("med7", T)
    with pytest.raises(RobotDescriptionError, match="4x4"):
        urdf("med7", np.eye(3))


def test_bad_joint_vector_refused() -> None:
    kin = RobotKinematics("med7")
    with pytest.raises(RobotDescriptionError, match="shape"):
        kin.tcp_pose(np.zeros(6))
    with pytest.raises(RobotDescriptionError, match="finite"):
        kin.tcp_pose(np.full(7, np.nan))


def test_sim_home_pose_points_tool_down_at_task_start() -> None:
    """The sim cell's home joints put the 0.15 m tool tip at base (0.5, 0, 0.05), pointing straight down."""
    from runtime.cell_config import load_cell_config

    cfg = load_cell_config("sim")
    T_tool = np.eye(4)
    T_tool[:3, 3] = cfg.robot.tool.tcp_xyz
    kin = RobotKinematics(cfg.robot.model, T_tool)
    T = kin.tcp_pose(np.asarray(cfg.robot.home_joints))
    np.testing.assert_allclose(T[:3, 3], [0.5, 0.0, 0.05], atol=2e-4)
    np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, -1.0], atol=1e-3)
