"""Task frame from touched points: accuracy with touch noise, handedness, and refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from calibration import DegenerateData, ResidualTooLarge, TooFewPoses, fit_task_frame
from calibration.transform import make_transform, rotation_angle, transform_points


def true_frame(rng: np.random.Generator) -> np.ndarray:
    """A task frame on a table in front of the arm: random yaw, a tilt of up to ~3°."""
    R = Rotation.from_rotvec(np.r_[rng.normal(0, 0.03, 2), 0.0]) * Rotation.from_euler(
        "z", rng.uniform(-np.pi, np.pi)
    )
    return make_transform(R.as_matrix(), [0.5 + rng.uniform(-0.05, 0.05), rng.uniform(-0.2, 0.2), 0.05])


def touches(rng: np.random.Generator, T: np.ndarray, noise: float, n_axis: int = 8, n_plane: int = 20):
    """(origin, x-axis points, plane points) in the base frame, each touch with isotropic ``noise`` [m]."""
    axis = np.c_[np.linspace(0.2 / n_axis, 0.2, n_axis), np.zeros(n_axis), np.zeros(n_axis)]
    plane = np.c_[rng.uniform(-0.1, 0.1, (n_plane, 2)), np.zeros(n_plane)]
    o, a, p = (
        transform_points(T, q) + rng.normal(0, noise, q.shape) for q in (np.zeros((1, 3)), axis, plane)
    )
    return o[0], a, p


@pytest.mark.parametrize("seed", range(10))
def test_within_1mm_and_0p2deg(seed: int) -> None:
    """Touch noise 0.2 mm per axis: robot repeatability (~0.1 mm) plus the calibrated tip's error."""
    rng = np.random.default_rng(seed)
    T = true_frame(rng)
    res = fit_task_frame(*touches(rng, T, 2e-4))
    assert np.linalg.norm(res.T_base_task[:3, 3] - T[:3, 3]) < 1e-3
    assert rotation_angle(res.T_base_task, T) < math.radians(0.2)
    assert res.residuals.per_point.shape == (29,) and res.residuals.rms < 0.5e-3
    assert np.linalg.det(res.T_base_task[:3, :3]) == pytest.approx(1.0)
    assert set(res.data_arrays()) == {"T_base_task", "points_base", "plane_distances"}


def test_exact_and_handed() -> None:
    rng = np.random.default_rng(0)
    T = true_frame(rng)
    o, a, p = touches(rng, T, 0.0, n_axis=1, n_plane=3)
    res = fit_task_frame(o, a[0], p)
    np.testing.assert_allclose(res.T_base_task, T, atol=1e-9)
    # z follows the hint: asking for "down" flips z and y, keeps x
    flipped = fit_task_frame(o, a[0], p, z_hint=(0, 0, -1)).T_base_task
    np.testing.assert_allclose(flipped[:3, 0], T[:3, 0], atol=1e-9)
    np.testing.assert_allclose(flipped[:3, 2], -T[:3, 2], atol=1e-9)
    np.testing.assert_allclose(flipped[:3, 1], -T[:3, 1], atol=1e-9)


def test_refusals() -> None:
    rng = np.random.default_rng(2)
    T = true_frame(rng)
    o, a, p = touches(rng, T, 1e-4)
    with pytest.raises(TooFewPoses, match="task plane points: got 2, need at least 3"):
        fit_task_frame(o, a, p[:2])
    with pytest.raises(DegenerateData, match="farthest x-axis point"):
        fit_task_frame(o, a[:1] * 0 + o + 0.01 * T[:3, 0], p)
    line = transform_points(T, np.c_[np.linspace(-0.1, 0.1, 5), np.zeros(5), np.zeros(5)])
    with pytest.raises(DegenerateData, match="extent of the touched points"):
        fit_task_frame(o, a, line)
    bumpy = p.copy()
    bumpy[::3] += 3e-3 * T[:3, 2]  # a point touched on a 3 mm bump: not a plane
    with pytest.raises(ResidualTooLarge, match="task frame plane fit T_base_task: residual"):
        fit_task_frame(o, a, bumpy)
    with pytest.raises(DegenerateData, match="z_hint"):
        fit_task_frame(o, a, p, z_hint=T[:3, 0])


# ------------------------------------------------------------------------ the routine: the fixture's drawing
class TouchAt:
    """A positioner that brings the tip of ``tool`` to each of ``tips`` (base frame, [m]) in turn, the flange
    upright: the touches of a careful (or a careless) operator, without the arm."""

    def __init__(self, tips: np.ndarray, tool: np.ndarray) -> None:
        self.tips, self.tool, self.k = np.asarray(tips, dtype=float), tool, 0

    @property
    def count(self) -> int:
        return len(self.tips)

    def place(self, index: int, instruction: str) -> None:
        self.k = index

    def flange_pose(self) -> np.ndarray:
        return make_transform(np.eye(3), self.tips[self.k] - self.tool[:3, 3])

    def finish(self) -> None:
        pass


def _true_touches(rng: np.random.Generator, noise: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from runtime.calibration_routines.task_frame_routine import DEFAULT_TASK_MARKS

    T_base_task = make_transform(Rotation.from_euler("z", 0.3).as_matrix(), [0.55, 0.05, 0.0])
    tips = transform_points(T_base_task, DEFAULT_TASK_MARKS.all_points())
    return T_base_task, tips + rng.normal(0.0, noise, tips.shape), make_transform(np.eye(3), [0.0, 0.0, 0.15])


def test_the_routine_recovers_the_task_frame_from_the_marks(tmp_path) -> None:
    from runtime.calibration_routines.task_frame_routine import run_task_frame

    T_true, tips, tool = _true_touches(np.random.default_rng(4), 3e-4)
    out = run_task_frame(TouchAt(tips, tool), tool, tmp_path / "task.npz")
    assert np.linalg.norm(out.transform.matrix[:3, 3] - T_true[:3, 3]) < 2e-3
    assert rotation_angle(out.transform.matrix, T_true) < math.radians(0.5)


@pytest.mark.parametrize(("a", "b"), [(1, 2), (0, 1), (2, 3)])
def test_marks_touched_out_of_order_are_refused(tmp_path, a: int, b: int) -> None:
    """Two marks swapped: the points are still on one plane (the plane residual says nothing) but the frame
    they give is rotated and shifted — the drawing says so, and nothing is saved."""
    from runtime.calibration_routines.task_frame_routine import run_task_frame

    _, tips, tool = _true_touches(np.random.default_rng(5), 3e-4)
    tips[[a, b]] = tips[[b, a]]
    with pytest.raises(ResidualTooLarge, match="against the fixture's drawing") as ei:
        run_task_frame(TouchAt(tips, tool), tool, tmp_path / "task.npz")
    assert ei.value.value > 0.01 and ei.value.bound == 0.005
    assert not (tmp_path / "task.npz").exists()
