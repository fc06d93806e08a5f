"""Task frame in the cell: touch the fixture's marks with the calibrated tip, fit, save.

The task frame is defined by marks on the task fixture whose coordinates IN THE TASK FRAME are known from its
drawing (:class:`TaskMarks`): an origin mark, marks on the +x direction, further marks on the same plane. The
tip (calibrated tool, ``T_flange_tcp`` from the pivot) touches each; ``calibration.fit_task_frame`` turns the
touched base-frame points into the marks' frame ``T_base_marks`` (plane normal up, x towards the axis marks),
and ``T_base_task = T_base_marks · T_task_marks⁻¹``, where ``T_task_marks`` is the same fit applied to the
drawing coordinates. So the models' workspace box and start point land where they were in training.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import numpy.typing as npt

from calibration import (
    CalibratedTransform,
    CalibrationMethod,
    ResidualBounds,
    ResidualTooLarge,
    TaskFrameResult,
    TransformName,
    fit_task_frame,
    save_fit_data,
)
from calibration.task_frame import DEFAULT_TASK_BOUNDS
from runtime.calibration_routines.errors import CalibrationRoutineError
from runtime.calibration_routines.positioner import Positioner
from runtime.calibration_routines.session import OperatorSession, Step

__all__ = ["TaskMarks", "DEFAULT_TASK_MARKS", "TaskFrameOutcome", "run_task_frame"]

FloatArray = npt.NDArray[np.float64]

MARK_TOLERANCE = 0.005
"""How far a touched mark may lie from where the fitted frame puts the fixture's drawing of it [m]. The plane
fit alone cannot tell a mark touched out of order (two marks swapped: a 0.000 mm plane residual, a 31°
rotation, a 17 cm shift): the drawing can."""

_MARK_PLANE_Z = 0.025
"""Height of the reference fixture's mark plane in the task frame [m] (the table top of the reference cell)."""


def _points(a: npt.ArrayLike, name: str) -> FloatArray:
    p = np.array(a, dtype=np.float64).reshape(-1, 3)
    if not np.all(np.isfinite(p)):
        raise CalibrationRoutineError(f"task marks: {name} must be finite 3-D points [m], got {p.tolist()}")
    p.setflags(write=False)
    return p


@dataclass(frozen=True, eq=False)
class TaskMarks:
    """Coordinates of the task fixture's marks in the TASK frame (the drawing), [m].

    Attributes:
        origin: the origin mark, shape (3,).
        x_axis: marks along +x from the origin, shape (L, 3), L >= 1.
        plane: further marks on the same plane, off the x line, shape (M, 3), M >= 3.
    """

    origin: FloatArray
    x_axis: FloatArray
    plane: FloatArray

    def __post_init__(self) -> None:
        o = _points(self.origin, "origin")
        if o.shape[0] != 1:
            raise CalibrationRoutineError(f"task marks: one origin mark, got {o.shape[0]}")
        object.__setattr__(self, "origin", o[0])
        object.__setattr__(self, "x_axis", _points(self.x_axis, "x_axis"))
        object.__setattr__(self, "plane", _points(self.plane, "plane"))
        if self.x_axis.shape[0] < 1 or self.plane.shape[0] < 3:
            raise CalibrationRoutineError(
                f"task marks: need >= 1 x-axis mark and >= 3 plane marks, got {self.x_axis.shape[0]} and "
                f"{self.plane.shape[0]}"
            )
        self.T_task_marks()  # refuse a degenerate drawing at construction

    def all_points(self) -> FloatArray:
        """Every mark, shape (1 + L + M, 3), in touching order: origin, x-axis marks, plane marks."""
        return np.vstack([self.origin[None, :], self.x_axis, self.plane])

    def names(self) -> list[str]:
        """A name per mark, in touching order."""
        return (
            ["origin"]
            + [f"x-axis {i + 1}" for i in range(self.x_axis.shape[0])]
            + [f"plane {i + 1}" for i in range(self.plane.shape[0])]
        )

    def T_task_marks(self) -> FloatArray:
        """The marks' frame in the task frame (the fit of the drawing itself), shape (4, 4) [m]."""
        res = fit_task_frame(self.origin, self.x_axis, self.plane, z_hint=(0.0, 0.0, 1.0))
        return np.asarray(res.T_base_task, dtype=np.float64)


DEFAULT_TASK_MARKS = TaskMarks(
    origin=np.array([-0.12, -0.30, _MARK_PLANE_Z]),
    x_axis=np.array([[0.12, -0.30, _MARK_PLANE_Z]]),
    plane=np.array([[0.13, -0.45, _MARK_PLANE_Z], [-0.13, -0.50, _MARK_PLANE_Z], [-0.13, -0.40, _MARK_PLANE_Z]]),
)
"""The reference fixture: five marks on the table, a line in front of the tissue and three beside it (task
frame, [m]; the tissue spans x ±0.1, y −0.35 … −0.55; every mark is in the arm's comfortable reach)."""


@dataclass(frozen=True, eq=False)
class TaskFrameOutcome:
    """What the task-frame routine produced.

    Attributes:
        transform: ``T_base_task`` with its provenance.
        result: the fit of the touched points (``T_base_task`` there is the MARKS frame ``T_base_marks``).
        touched_base: tip positions at each touch, base frame [m], shape (N, 3).
    """

    transform: CalibratedTransform
    result: TaskFrameResult
    touched_base: FloatArray


def run_task_frame(
    positioner: Positioner,
    T_flange_tcp: npt.ArrayLike,
    data_path: str | Path,
    *,
    marks: TaskMarks = DEFAULT_TASK_MARKS,
    bounds: ResidualBounds = DEFAULT_TASK_BOUNDS,
    session: OperatorSession | None = None,
    now: datetime | None = None,
    mark_tolerance: float = MARK_TOLERANCE,
) -> TaskFrameOutcome:
    """Touch every mark (``positioner``), fit ``T_base_task``, save the data to ``data_path`` (``.npz``).

    Args:
        positioner: brings the tip to each mark (operator or arm) and reads the flange pose.
        T_flange_tcp: the CALIBRATED tool, shape (4, 4) [m] (its tip position is used).
        data_path: where the touched points and the fit are saved.
        marks: the fixture's drawing.
        bounds: plane-fit residual bounds [m].
        session: operator prompts (automatic when None).
        now: the calibration's date (UTC now when None).
        mark_tolerance: bound on each touched mark's distance from the drawing's mark in the fitted frame [m].

    Raises:
        TooFewPoses, DegenerateData, ResidualTooLarge: from the fit; ResidualTooLarge also when a touched mark
            is farther than ``mark_tolerance`` from the drawing (touched out of order, another fixture) —
            nothing is saved.
        MotionRefused, MotionFault, IKFailed, OperatorAborted: from the cell.
    """
    ses = session if session is not None else OperatorSession.auto()
    tool = np.asarray(T_flange_tcp, dtype=np.float64)
    names = marks.names()
    if positioner.count != len(names):
        raise CalibrationRoutineError(f"the positioner visits {positioner.count} poses for {len(names)} marks")
    ses.guide(Step.TASK)
    touched: list[FloatArray] = []
    flange: list[FloatArray] = []
    for k, name in enumerate(names):
        positioner.place(k, f"touch the {name} mark with the tip")
        T = positioner.flange_pose()
        touched.append(T[:3, :3] @ tool[:3, 3] + T[:3, 3])
        flange.append(T)
        ses.say(f"mark {name}: tip at {np.round(touched[-1], 5).tolist()} m (base)")
    positioner.finish()
    pts = np.stack(touched)
    L, M = marks.x_axis.shape[0], marks.plane.shape[0]
    res = fit_task_frame(pts[0], pts[1 : 1 + L], pts[1 + L : 1 + L + M], bounds=bounds)
    T_base_task = res.T_base_task @ np.linalg.inv(marks.T_task_marks())
    drawn = marks.all_points() @ T_base_task[:3, :3].T + T_base_task[:3, 3]  # the drawing, in the base frame
    off = np.linalg.norm(pts - drawn, axis=1)
    worst = int(np.argmax(off))
    if not float(off[worst]) <= mark_tolerance:
        raise ResidualTooLarge(
            f"task frame: the touched {names[worst]} mark against the fixture's drawing (distances "
            f"{np.round(off * 1e3, 1).tolist()} mm, in touching order {names}: a mark touched out of order, or "
            "another fixture)",
            "max",
            float(off[worst]),
            mark_tolerance,
        )
    path = Path(data_path)
    data = dict(res.data_arrays())
    data.update(
        T_base_marks=np.asarray(res.T_base_task),
        T_base_task_final=T_base_task,
        T_flange_tcp=tool,
        T_base_flange=np.stack(flange),
        marks_task=marks.all_points(),
    )
    sha = save_fit_data(path, data)
    transform = CalibratedTransform(
        name=TransformName.T_BASE_TASK,
        matrix=T_base_task,
        method=CalibrationMethod.TOUCHED_POINTS,
        date=now if now is not None else datetime.now(timezone.utc),
        residuals=res.residuals,
        bounds=bounds,
        data_path=path,
        data_sha256=sha,
    )
    rms = res.residuals.rms * 1e3
    ses.say(f"T_base_task: plane residual RMS {rms:.3f} mm over {len(names)} marks")
    return TaskFrameOutcome(transform=transform, result=res, touched_base=pts)
