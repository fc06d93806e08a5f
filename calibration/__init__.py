"""Camera intrinsics, camera→base hand–eye, base→task frame, flange→tool tip pivot: files, fitting, validity.

Pure library code: fitting routines take arrays (clouds, flange poses, touched points), never devices, so the
sim cell and the real cell's guided CLI call the same functions. Nothing of the project is imported here.
"""

from calibration.calibration import (
    ALLOWED_METHODS,
    CalibratedTransform,
    Calibration,
    CalibrationMethod,
    CameraCalibration,
    DistortionModel,
    StreamIntrinsics,
    TransformName,
)
from calibration.calibration_file import (
    FORMAT_VERSION,
    calibration_to_json,
    data_dir,
    load_calibration,
    parse_calibration,
    save_calibration,
    save_fit_data,
)
from calibration.errors import (
    CalibrationError,
    CalibrationMalformed,
    CalibrationMismatch,
    CalibrationMissing,
    CalibrationStale,
    DegenerateData,
    FiducialNotFound,
    InvalidTransform,
    ResidualTooLarge,
    TooFewPoses,
)
from calibration.handeye import HandEyeMethod, HandEyeResult, fit_hand_eye, solve_eye_to_hand
from calibration.pivot import PivotResult, fit_pivot
from calibration.registration import RegistrationResult, kabsch, register_points
from calibration.residuals import ResidualBounds, Residuals
from calibration.sphere_fit import SphereFit, fit_sphere
from calibration.task_frame import TaskFrameResult, fit_task_frame

__all__ = [
    "ALLOWED_METHODS",
    "CalibratedTransform",
    "Calibration",
    "CalibrationMethod",
    "CameraCalibration",
    "DistortionModel",
    "StreamIntrinsics",
    "TransformName",
    "FORMAT_VERSION",
    "calibration_to_json",
    "data_dir",
    "load_calibration",
    "parse_calibration",
    "save_calibration",
    "save_fit_data",
    "CalibrationError",
    "CalibrationMalformed",
    "CalibrationMismatch",
    "CalibrationMissing",
    "CalibrationStale",
    "DegenerateData",
    "FiducialNotFound",
    "InvalidTransform",
    "ResidualTooLarge",
    "TooFewPoses",
    "HandEyeMethod",
    "HandEyeResult",
    "fit_hand_eye",
    "solve_eye_to_hand",
    "PivotResult",
    "fit_pivot",
    "RegistrationResult",
    "kabsch",
    "register_points",
    "ResidualBounds",
    "Residuals",
    "SphereFit",
    "fit_sphere",
    "TaskFrameResult",
    "fit_task_frame",
]
