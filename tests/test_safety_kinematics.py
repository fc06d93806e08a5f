"""The supervisor's own kinematics agree with the hardware package's (same URDF, built independently)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.kinematics import RobotKinematics
from hardware.robot_description import urdf
from safety import KinematicsError, ToolKinematics

T = np.eye(4)
T[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
T[:3, 3] = [0.01, -0.02, 0.15]


@pytest.mark.parametrize("model", ["med7", "med14"])
def test_zero_pose(model: str) -> None:
    tk = ToolKinematics(urdf(model, T))
    p, w = tk.tip_and_manipulability(np.zeros(7))
    height = {"med7": 1.266, "med14": 1.3055}[model]
    assert np.allclose(p, [0.01, -0.02, height + 0.15], atol=1e-9)  # flange axes = base axes at zero
    assert w == pytest.approx(0.0, abs=1e-9)  # stretched straight up: singular


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-2.0, 2.0), min_size=7, max_size=7))
def test_matches_hardware_kinematics(q_list: list[float]) -> None:
    q = np.array(q_list)
    ref = RobotKinematics("med7", T)
    tk = ToolKinematics(urdf("med7", T))
    p, w = tk.tip_and_manipulability(q)
    assert np.allclose(p, ref.tcp_position(q), atol=1e-12)
    assert np.allclose(tk.tip(q), p, atol=1e-12)
    # sqrt(det) amplifies rounding next to a singularity (det ~ 1e-17 → w ~ 3e-9)
    assert w == pytest.approx(ref.manipulability(q), rel=1e-9, abs=1e-7)


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # det of a NaN Jacobian
def test_errors() -> None:
    with pytest.raises(KinematicsError, match="frame 'nope'"):
        ToolKinematics(urdf("med7"), "nope")
    with pytest.raises(KinematicsError, match="pinocchio"):
        ToolKinematics("<robot name='x'>")
    tk = ToolKinematics(urdf("med7"))
    assert tk.nq == 7
    p, w = tk.tip_and_manipulability(np.full(7, np.nan))  # NaN in, NaN out (the caller checks): no raise
    assert not np.all(np.isfinite(p)) and not w >= 0.0
