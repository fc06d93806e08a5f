"""Calibration check: move the calibrated tip to known task-frame points and report the errors in mm.

The targets are task-frame points (default: 3 mm above each fixture mark, the policy's start point and the
centre of the attachment rectangle). Each is mapped to the base with the CALIBRATED ``T_base_task``, the flange
pose that puts the CALIBRATED tip there (tool pointing down) is reached under the supervisor, and the error
is measured: in the sim cell by the truth (true tip in the true task frame minus the target), on a real cell
by the operator (the offset they measure, typed in mm; skipped points are reported as such).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from runtime.calibration_routines.errors import CalibrationRoutineError
from runtime.calibration_routines.joint_mover import JointMover
from runtime.calibration_routines.positioner import lifted
from runtime.calibration_routines.session import OperatorSession, Step
from runtime.calibration_routines.task_frame_routine import DEFAULT_TASK_MARKS, TaskMarks

__all__ = ["CheckPoint", "CheckReport", "default_check_points", "run_check"]

FloatArray = npt.NDArray[np.float64]


def default_check_points(marks: TaskMarks = DEFAULT_TASK_MARKS, hover: float = 0.003) -> FloatArray:
    """Task-frame check points [m], shape (N, 3): ``hover`` above each mark, then (0, −0.40, 0.05) above the
    attachment rectangle's centre and the policy's start point (0, −0.3, 0.05)."""
    above = marks.all_points() + np.array([0.0, 0.0, hover])
    return np.vstack([above, [[0.0, -0.40, 0.05], [0.0, -0.3, 0.05]]])


@dataclass(frozen=True)
class CheckPoint:
    """One checked point.

    Attributes:
        target_task: where the tip was sent, task frame [m], shape (3,).
        error: measured tip error [m] (norm), None when the operator skipped it.
        error_vector: the error per axis in the task frame [m] (sim only), or None.
        reach: the calibrated model's tip minus the target at the measured joints [m] (motion accuracy).
    """

    target_task: tuple[float, float, float]
    error: float | None
    error_vector: tuple[float, float, float] | None
    reach: float


@dataclass(frozen=True)
class CheckReport:
    """The check's result.

    Attributes:
        points: every point checked.
        tolerance: the error allowed per point [m].
        source: "sim-truth" or "operator".
    """

    points: tuple[CheckPoint, ...]
    tolerance: float
    source: str

    @property
    def measured(self) -> list[float]:
        """The measured errors [m] (skipped points left out)."""
        return [p.error for p in self.points if p.error is not None]

    @property
    def max_error(self) -> float:
        """Largest measured error [m] (NaN when none was measured)."""
        m = self.measured
        return max(m) if m else math.nan

    @property
    def rms_error(self) -> float:
        """RMS of the measured errors [m] (NaN when none was measured)."""
        m = self.measured
        return float(np.sqrt(np.mean(np.square(m)))) if m else math.nan

    @property
    def passed(self) -> bool:
        """True when at least one point was measured and every measured one is within the tolerance."""
        m = self.measured
        return bool(m) and max(m) <= self.tolerance


def run_check(
    mover: JointMover,
    T_base_task: npt.ArrayLike,
    T_flange_tcp: npt.ArrayLike,
    R_base_flange: npt.ArrayLike,
    *,
    points_task: Sequence[npt.ArrayLike] | None = None,
    true_tip_task: Callable[[FloatArray], FloatArray] | None = None,
    session: OperatorSession | None = None,
    tolerance: float = 1e-3,
    approach: float = 0.02,
) -> CheckReport:
    """Move the calibrated tip to each point and measure its error.

    Args:
        mover: the joint mover (its planning kinematics' tool is not used for the targets).
        T_base_task: the CALIBRATED task frame [m], shape (4, 4).
        T_flange_tcp: the CALIBRATED tool [m], shape (4, 4).
        R_base_flange: flange orientation at the points (tool pointing down), shape (3, 3).
        points_task: targets in the task frame [m] (default :func:`default_check_points`).
        true_tip_task: sim only: the TRUE tip in the TRUE task frame for measured joints.
        session: operator prompts (asked for the measured offset when ``true_tip_task`` is None).
        tolerance: the allowed error per point [m].
        approach: each point is approached from this much higher [m].
    """
    ses = session if session is not None else OperatorSession.auto()
    T_task = np.asarray(T_base_task, dtype=np.float64)
    tool = np.asarray(T_flange_tcp, dtype=np.float64)
    R = np.asarray(R_base_flange, dtype=np.float64)
    pts = default_check_points() if points_task is None else np.asarray(points_task, dtype=np.float64).reshape(-1, 3)
    if pts.shape[0] < 1:
        raise CalibrationRoutineError("the check needs at least one point")
    ses.guide(Step.CHECK)
    ses.confirm_motion(Step.CHECK, f"the arm will now move the tip to {pts.shape[0]} check points")
    out: list[CheckPoint] = []
    for p in pts:
        p_base = T_task[:3, :3] @ p + T_task[:3, 3]
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = p_base - R @ tool[:3, 3]
        mover.move_to_flange(lifted(T, approach), "check")
        mover.move_to_flange(T, "check")
        T_meas, q = mover.measured_flange_pose()
        tip_cal = T_meas[:3, :3] @ tool[:3, 3] + T_meas[:3, 3]
        reach = float(np.linalg.norm(T_task[:3, :3].T @ (tip_cal - T_task[:3, 3]) - p))
        vec: tuple[float, float, float] | None = None
        if true_tip_task is not None:
            e = np.asarray(true_tip_task(q), dtype=np.float64) - p
            err: float | None = float(np.linalg.norm(e))
            vec = (float(e[0]), float(e[1]), float(e[2]))
        else:
            err = ses.ask_mm(Step.CHECK, f"tip at task {np.round(p, 4).tolist()} m: measured offset")
        out.append(CheckPoint((float(p[0]), float(p[1]), float(p[2])), err, vec, reach))
        shown = "skipped" if err is None else f"{err * 1e3:.3f} mm"
        ses.say(f"check {np.round(p, 4).tolist()} m (task): error {shown}")
        mover.move_to_flange(lifted(T, approach), "check")
    return CheckReport(
        points=tuple(out), tolerance=float(tolerance), source="sim-truth" if true_tip_task else "operator"
    )
