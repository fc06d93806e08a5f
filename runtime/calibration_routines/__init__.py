"""Calibration in the cell: the routines that move the arm, capture, fit (``calibration``) and save.

Steps (issue 7): :func:`run_intrinsics` (read from the stream), :func:`run_handeye` (fiducial sphere on the
flange → ``T_base_camera``), :func:`run_pivot` (tip in a divot → ``T_flange_tcp``), :func:`run_task_frame`
(marks touched with the calibrated tip → ``T_base_task``), :func:`run_check` (calibrated tip to known points,
errors in mm). :class:`CellCalibration` runs them on an opened cell and keeps the parts in a
:class:`CalibrationWorkbook` until the file can be written; :class:`OperatorSession` guides a real cell's
operator; ``sim_rig.SimRig`` stands in for the operator and the fiducial in the sim cell (imported from its module:
it pulls in the mock's renderer). Arm motions go through
:class:`JointMover` on the executor's streaming loop (every setpoint checked by the safety supervisor).
"""

from runtime.calibration_routines.accuracy import (
    ISSUE_TARGETS,
    AccuracyTargets,
    CalibrationAccuracy,
    FrameError,
    calibration_accuracy,
)
from runtime.calibration_routines.check_routine import CheckPoint, CheckReport, default_check_points, run_check
from runtime.calibration_routines.errors import (
    CalibrationIncomplete,
    CalibrationRoutineError,
    IKFailed,
    MotionFault,
    MotionRefused,
    OperatorAborted,
)
from runtime.calibration_routines.handeye_routine import (
    DEFAULT_FIDUCIAL,
    DEFAULT_HANDEYE_OFFSETS,
    FiducialSpec,
    HandEyeOutcome,
    HandEyeSettings,
    PoseOffset,
    handeye_targets,
    run_handeye,
)
from runtime.calibration_routines.ik import solve_flange_ik
from runtime.calibration_routines.intrinsics_routine import run_intrinsics, stream_intrinsics
from runtime.calibration_routines.joint_mover import JointMover
from runtime.calibration_routines.joint_trajectory import JointTrajectory, MotionCaps, plan_joint_move
from runtime.calibration_routines.pivot_routine import PivotOutcome, run_pivot
from runtime.calibration_routines.positioner import MoverPositioner, OperatorPositioner, Positioner, lifted
from runtime.calibration_routines.runner import CellCalibration
from runtime.calibration_routines.session import GUIDE, OperatorSession, Step
from runtime.calibration_routines.task_frame_routine import (
    DEFAULT_TASK_MARKS,
    TaskFrameOutcome,
    TaskMarks,
    run_task_frame,
)
from runtime.calibration_routines.workbook import CalibrationWorkbook

__all__ = [
    "ISSUE_TARGETS",
    "AccuracyTargets",
    "CalibrationAccuracy",
    "FrameError",
    "calibration_accuracy",
    "CheckPoint",
    "CheckReport",
    "default_check_points",
    "run_check",
    "CalibrationIncomplete",
    "CalibrationRoutineError",
    "IKFailed",
    "MotionFault",
    "MotionRefused",
    "OperatorAborted",
    "DEFAULT_FIDUCIAL",
    "DEFAULT_HANDEYE_OFFSETS",
    "FiducialSpec",
    "HandEyeOutcome",
    "HandEyeSettings",
    "PoseOffset",
    "handeye_targets",
    "run_handeye",
    "solve_flange_ik",
    "run_intrinsics",
    "stream_intrinsics",
    "JointMover",
    "JointTrajectory",
    "MotionCaps",
    "plan_joint_move",
    "PivotOutcome",
    "run_pivot",
    "MoverPositioner",
    "OperatorPositioner",
    "Positioner",
    "lifted",
    "CellCalibration",
    "GUIDE",
    "OperatorSession",
    "Step",
    "DEFAULT_TASK_MARKS",
    "TaskFrameOutcome",
    "TaskMarks",
    "run_task_frame",
    "CalibrationWorkbook",
]
