"""Pivot calibration of the tool tip: accuracy with robot noise, and its refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibration import DegenerateData, ResidualTooLarge, TooFewPoses, fit_pivot
from calibration.pose_set import orientation_spread
from calibration.transform import make_transform, rotation_angle

TIP = np.array([0.002, -0.001, 0.152])  # tool tip in the flange frame [m] (nominal 0.15 m, off by a few mm)
PIVOT = np.array([0.55, 0.05, 0.12])  # the fixed point (a divot) in the base frame [m]


def pivot_poses(
    rng: np.random.Generator, K: int, tilt_deg: float = 25.0, axis: np.ndarray | None = None
) -> np.ndarray:
    """Flange poses (K, 4, 4) with the tip on ``PIVOT``: tool down, tilted about random axes (or one axis)."""
    down = Rotation.from_euler("x", 180, degrees=True)
    out = []
    for _ in range(K):
        if axis is None:
            w = rng.normal(size=3)
            w[2] *= 0.3
        else:
            w = axis * rng.normal()
        tilt = Rotation.from_rotvec(
            w / max(np.linalg.norm(w), 1e-9) * math.radians(tilt_deg) * rng.uniform(0.3, 1)
        )
        spin = Rotation.from_euler("z", rng.uniform(-90, 90) if axis is None else 0.0, degrees=True)
        R = (tilt * down * spin).as_matrix()
        out.append(make_transform(R, PIVOT - R @ TIP))
    return np.array(out)


def noisy(rng: np.random.Generator, P: np.ndarray, trans: float, rot_deg: float) -> np.ndarray:
    out = P.copy()
    for k in range(len(P)):
        out[k, :3, :3] = (
            Rotation.from_rotvec(rng.normal(0, math.radians(rot_deg), 3)).as_matrix() @ P[k, :3, :3]
        )
        out[k, :3, 3] += rng.normal(0, trans, 3)
    return out


def test_exact_on_clean_poses() -> None:
    res = fit_pivot(pivot_poses(np.random.default_rng(0), 8))
    np.testing.assert_allclose(res.tip_flange, TIP, atol=1e-9)
    np.testing.assert_allclose(res.pivot_base, PIVOT, atol=1e-9)
    assert res.residuals.max < 1e-9
    T = res.T_flange_tcp()
    np.testing.assert_allclose(T[:3, 3], TIP, atol=1e-9)
    assert rotation_angle(T, np.eye(4)) == 0.0
    assert set(res.data_arrays()) == {"tip_flange", "pivot_base", "errors", "T_base_flange"}


@pytest.mark.parametrize("seed", range(10))
def test_within_half_a_millimetre_with_robot_noise(seed: int) -> None:
    """Robot pose noise 0.15 mm per axis (LBR repeatability class) and 0.02 deg; 20 poses tilted up to 30°."""
    rng = np.random.default_rng(seed)
    P = noisy(rng, pivot_poses(rng, 20, tilt_deg=30.0), trans=1.5e-4, rot_deg=0.02)
    res = fit_pivot(P)
    assert np.linalg.norm(res.tip_flange - TIP) < 0.5e-3
    assert np.linalg.norm(res.pivot_base - PIVOT) < 0.5e-3
    assert res.residuals.per_point.shape == (20,)
    assert 0 < res.residuals.rms < 0.5e-3


def test_refusals() -> None:
    rng = np.random.default_rng(1)
    with pytest.raises(TooFewPoses, match="pivot poses: got 5, need at least 8"):
        fit_pivot(pivot_poses(rng, 5))
    # rotating about the tool axis only: the tip offset along that axis is unobservable
    one_axis = pivot_poses(rng, 10, axis=np.array([1.0, 0.0, 0.0]))
    assert orientation_spread(one_axis) < 1e-9
    with pytest.raises(
        DegenerateData, match="orientation spread of the pivot poses is .*, need at least 0.1"
    ) as e:
        fit_pivot(one_axis)
    assert e.value.value < 1e-9
    with pytest.raises(DegenerateData, match="orientation spread"):
        fit_pivot(pivot_poses(rng, 10, tilt_deg=3.0))
    # the tip slipped 3 mm during two of the poses
    P = pivot_poses(rng, 10)
    P[[2, 6], :3, 3] += [[0.003, 0.0, 0.0], [0.0, -0.003, 0.0]]
    with pytest.raises(ResidualTooLarge, match="pivot T_flange_tcp: residual"):
        fit_pivot(P)
