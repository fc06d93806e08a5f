"""How far a calibration is from the truth (sim cell only), against the issue's targets.

Targets (issue 7, "Checked by"): ``T_base_camera`` within 1 mm and 0.2°, the tool offset (tip position in the
flange frame) within 0.5 mm, ``T_base_task`` within 1 mm and 0.2°. Translation errors are the distance between
the two transforms' origins [m]; rotation errors the angle of the relative rotation [rad]. The tool's
orientation is not compared: a pivot only observes the tip's position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from calibration import Calibration
from calibration.transform import rotation_angle

__all__ = ["AccuracyTargets", "ISSUE_TARGETS", "FrameError", "CalibrationAccuracy", "calibration_accuracy"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class AccuracyTargets:
    """Largest accepted errors: camera [m], [rad]; tool tip [m]; task [m], [rad]."""

    camera_translation: float = 1e-3
    camera_rotation: float = math.radians(0.2)
    tool_offset: float = 0.5e-3
    task_translation: float = 1e-3
    task_rotation: float = math.radians(0.2)


ISSUE_TARGETS = AccuracyTargets()
"""The issue's targets."""


@dataclass(frozen=True)
class FrameError:
    """Error of one calibrated transform: translation [m], rotation [rad] (NaN when not compared)."""

    translation: float
    rotation: float


@dataclass(frozen=True)
class CalibrationAccuracy:
    """Errors of a recovered calibration against the truth, and the verdict per target."""

    camera: FrameError
    tool: FrameError
    task: FrameError
    targets: AccuracyTargets

    @property
    def verdicts(self) -> dict[str, bool]:
        """Target name → met."""
        t = self.targets
        return {
            "camera_translation": self.camera.translation <= t.camera_translation,
            "camera_rotation": self.camera.rotation <= t.camera_rotation,
            "tool_offset": self.tool.translation <= t.tool_offset,
            "task_translation": self.task.translation <= t.task_translation,
            "task_rotation": self.task.rotation <= t.task_rotation,
        }

    @property
    def passed(self) -> bool:
        """Every target met."""
        return all(self.verdicts.values())

    def as_dict(self) -> dict[str, float | bool]:
        """Errors in mm and degrees, and the verdict (for ``--json`` and the benchmark)."""
        return {
            "camera_mm": self.camera.translation * 1e3,
            "camera_deg": math.degrees(self.camera.rotation),
            "tool_mm": self.tool.translation * 1e3,
            "task_mm": self.task.translation * 1e3,
            "task_deg": math.degrees(self.task.rotation),
            "passed": self.passed,
        }


def _err(A: FloatArray, B: FloatArray) -> FrameError:
    return FrameError(float(np.linalg.norm(A[:3, 3] - B[:3, 3])), float(rotation_angle(A, B)))


def calibration_accuracy(
    calibration: Calibration,
    T_base_camera: npt.ArrayLike,
    T_flange_tcp: npt.ArrayLike,
    T_base_task: npt.ArrayLike,
    targets: AccuracyTargets = ISSUE_TARGETS,
) -> CalibrationAccuracy:
    """Errors of ``calibration`` against the true transforms (each (4, 4) [m])."""
    tool = np.asarray(T_flange_tcp, dtype=np.float64)
    tip_err = float(np.linalg.norm(calibration.T_flange_tcp.matrix[:3, 3] - tool[:3, 3]))
    return CalibrationAccuracy(
        camera=_err(calibration.T_base_camera.matrix, np.asarray(T_base_camera, dtype=np.float64)),
        tool=FrameError(tip_err, math.nan),
        task=_err(calibration.T_base_task.matrix, np.asarray(T_base_task, dtype=np.float64)),
        targets=targets,
    )
