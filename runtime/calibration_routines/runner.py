"""One calibration session on an opened cell: the steps in order, their parts kept in the workbook.

:class:`CellCalibration` wires the routines to a :class:`runtime.cell.Cell`: the arm motions go through one
:class:`~runtime.calibration_routines.joint_mover.JointMover` (opened on first use), the parts into a
:class:`~runtime.calibration_routines.workbook.CalibrationWorkbook`, and the calibration file is written as
soon as every part exists. On the sim cell a :class:`~runtime.calibration_routines.sim_rig.SimRig` supplies
the fiducial rendering, the operator stand-ins and the truth; on a real cell the operator is prompted, and
while they hand-guide the arm the runtime sends no commands (the mover is closed first).

Priors (what is known before calibrating): the sim cell's NOMINAL layout; on a real cell the frames the cell
was opened with (its last calibration). They place the crop around the expected sphere and the workspace box.
"""

from __future__ import annotations

from datetime import datetime, timedelta
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from calibration import (
    Calibration,
    CalibrationMismatch,
    CameraCalibration,
    TransformName,
    load_calibration,
)
from hardware.kinematics import RobotKinematics
from runtime.calibration_routines.check_routine import CheckReport, run_check
from runtime.calibration_routines.errors import CalibrationIncomplete
from runtime.calibration_routines.handeye_routine import HandEyeOutcome, HandEyeSettings, run_handeye
from runtime.calibration_routines.intrinsics_routine import run_intrinsics
from runtime.calibration_routines.joint_mover import JointMover
from runtime.calibration_routines.joint_trajectory import MotionCaps
from runtime.calibration_routines.pivot_routine import PivotOutcome, run_pivot
from runtime.calibration_routines.positioner import MoverPositioner, OperatorPositioner, Positioner
from runtime.calibration_routines.session import OperatorSession, Step
from runtime.calibration_routines.task_frame_routine import (
    DEFAULT_TASK_MARKS,
    TaskFrameOutcome,
    TaskMarks,
    run_task_frame,
)
from runtime.calibration_routines.workbook import CalibrationWorkbook, sim_truth_record
from runtime.cell import Cell, CellFrames, tool_transform, wait_commandable

if TYPE_CHECKING:
    from runtime.calibration_routines.sim_rig import SimRig

__all__ = ["PIVOT_POSES", "CellCalibration"]

FloatArray = npt.NDArray[np.float64]

PIVOT_POSES = 10
"""Pivot orientations asked of the operator on a real cell."""


class CellCalibration:
    """The calibration steps on one opened cell.

    Args:
        cell: the opened cell (sim or real).
        out: the calibration file to (re)write (``.json``; parts and fit data in ``<stem>.data/``).
        session: operator prompts (:meth:`OperatorSession.auto` on the sim cell).
        rig: the sim cell's rig (None on a real cell).
        now: date given to every fitted part (UTC now when None).
        caps: motion caps of the calibration moves (default: :meth:`MotionCaps.within` the supervisor's).

    Raises:
        CalibrationMismatch: sim cell: the file's parts were made with another seed or perturbation.
    """

    def __init__(
        self,
        cell: Cell,
        out: str | Path,
        session: OperatorSession,
        *,
        rig: SimRig | None = None,
        now: datetime | None = None,
        caps: MotionCaps | None = None,
    ) -> None:
        self.cell = cell
        self.session = session
        self.rig = rig
        self.now = now
        self.caps = caps
        self.workbook = CalibrationWorkbook(out, cell.config.name, cell.config.robot.model)
        self.prior: CellFrames = rig.prior() if rig is not None else cell.frames
        tool = cell.config.robot.tool
        self.tool_nominal = tool_transform(tool.tcp_xyz, tool.tcp_rpy)
        self.kin = RobotKinematics(cell.config.robot.model, cell.frames.T_flange_tcp)  # caller thread only
        self._mover: JointMover | None = None
        if rig is not None:
            self._same_sim_truth()

    def _same_sim_truth(self) -> None:
        """Sim cell: every part of one file must come from the same true frames (seed, perturbation)."""
        sim = self.cell.config.sim
        assert sim is not None
        mine = sim_truth_record(sim.seed, sim.perturb_frames)
        held = self.workbook.sim_truth()
        if held is None:
            self.workbook.put_sim_truth(sim.seed, sim.perturb_frames)
        elif held != mine:
            raise CalibrationMismatch("sim truth (seed, perturbation)", mine, held)

    @classmethod
    def for_sim(
        cls,
        cell: Cell,
        out: str | Path,
        session: OperatorSession | None = None,
        caps: MotionCaps | None = None,
        **kwargs: object,
    ) -> CellCalibration:
        """The automatic session on an opened sim cell (rig built here; ``kwargs`` go to :class:`SimRig`)."""
        from runtime.calibration_routines.sim_rig import SimRig

        rig = SimRig(cell, **kwargs)  # type: ignore[arg-type]
        return cls(cell, out, session if session is not None else OperatorSession.auto(), rig=rig, caps=caps)

    # ------------------------------------------------------------------------------------------ arm
    @property
    def mover(self) -> JointMover:
        """The joint mover (opened on first use: the arm must be commandable)."""
        if self._mover is None:
            # built before the rearm: a mock arm leaves commanding after its command watchdog without a command,
            # and building the mover (kinematics, supervisor, loop) between the rearm and the first command
            # took long enough on a loaded machine for it to do so (CI on 518ec42)
            mover = JointMover.from_cell(self.cell, T_base_task=self.prior.T_base_task, caps=self.caps)
            try:
                if self.rig is not None:
                    self.rig.rearm()
                wait_commandable(self.cell.arm, 5.0)
            except BaseException:
                mover.close()
                raise
            self._mover = mover
        return self._mover

    def release_arm(self) -> None:
        """Stop commanding the arm (before the operator hand-guides it)."""
        if self._mover is not None:
            self._mover.close()
            self._mover = None

    def close(self) -> None:
        """Release the arm (the cell itself stays open: its owner closes it)."""
        self.release_arm()
        if self.rig is not None:
            self.rig.hide_fiducial()

    def _positioner(self, step: Step, targets: FloatArray | None, count: int) -> Positioner:
        if self.rig is not None and targets is not None:
            return MoverPositioner(self.mover, list(targets), approach=0.01, label=step.value)
        self.release_arm()
        return OperatorPositioner(self.cell.arm, self.kin, self.session, step, count)

    def _write_if_complete(self) -> Path | None:
        if self.workbook.missing():
            return None
        path = self.workbook.write()
        self.session.say(f"calibration file written: {path}")
        return path

    # ---------------------------------------------------------------------------------------- steps
    def intrinsics(self) -> CameraCalibration:
        """Read and record the streaming resolution's intrinsics."""
        cam = self.workbook.put_camera(run_intrinsics(self.cell.camera, self.session))
        self._write_if_complete()
        return cam

    def handeye(self, settings: HandEyeSettings | None = None) -> HandEyeOutcome:
        """Camera→base from the fiducial; the centre pose is where the arm stands (real) or the rig's (sim)."""
        if self.rig is not None:
            center = self.rig.handeye_center()
        else:
            self.session.guide(Step.HANDEYE)
            self.session.confirm(Step.HANDEYE, "jog the fiducial into view, about 15-20 cm from the camera")
            center = self.kin.frame_pose(np.array(self.cell.arm.wait_for_state(1.0).q), "link_ee")
        try:
            out = run_handeye(
                self.mover,
                self.cell.camera,
                self.prior.T_base_camera,
                center,
                self.workbook.new_fit_data_path(TransformName.T_BASE_CAMERA, self.now),
                settings=settings,
                session=self.session,
                before_capture=self.rig.before_capture if self.rig is not None else None,
                now=self.now,
            )
        finally:
            if self.rig is not None:
                self.rig.hide_fiducial()
        self.workbook.put_transform(out.transform)
        self._write_if_complete()
        return out

    def pivot(self) -> PivotOutcome:
        """The tool tip from a pivot in the divot."""
        targets = self.rig.pivot_targets() if self.rig is not None else None
        positioner = self._positioner(Step.PIVOT, targets, PIVOT_POSES)
        out = run_pivot(
            positioner,
            self.tool_nominal[:3, :3],
            self.workbook.new_fit_data_path(TransformName.T_FLANGE_TCP, self.now),
            session=self.session,
            now=self.now,
        )
        self.workbook.put_transform(out.transform)
        self._write_if_complete()
        return out

    def task(self, marks: TaskMarks = DEFAULT_TASK_MARKS) -> TaskFrameOutcome:
        """The task frame from the marks, touched with the calibrated tip (the pivot must be done)."""
        tool = self.workbook.transform(TransformName.T_FLANGE_TCP)
        if tool is None:
            raise CalibrationIncomplete(["the tool tip first (cautery calibrate pivot)"])
        targets = self.rig.mark_targets(marks) if self.rig is not None else None
        positioner = self._positioner(Step.TASK, targets, len(marks.names()))
        out = run_task_frame(
            positioner,
            tool.matrix,
            self.workbook.new_fit_data_path(TransformName.T_BASE_TASK, self.now),
            marks=marks,
            session=self.session,
            now=self.now,
        )
        self.workbook.put_transform(out.transform)
        self._write_if_complete()
        return out

    def load(self, now: datetime | None = None) -> Calibration:
        """The written calibration file, loaded with every refusal of a real cell (serial, robot, age, ...)."""
        cfg = self.cell.config
        return load_calibration(
            self.workbook.out,
            expected_serial=self.cell.camera.serial,
            expected_robot=cfg.robot.model,
            max_age=timedelta(days=cfg.calibration.max_age_days),
            now=now,
            expected_cell=cfg.name,
            resolution=(cfg.camera.width, cfg.camera.height),
        )

    def check(self, calibration: Calibration | None = None, points_task: npt.ArrayLike | None = None) -> CheckReport:
        """Move the calibrated tip to known points; errors from the truth (sim) or the operator (real)."""
        cal = calibration if calibration is not None else self.load()
        home = np.asarray(self.cell.config.robot.home_joints, dtype=np.float64)
        R = self.kin.frame_pose(home, "link_ee")[:3, :3]
        return run_check(
            self.mover,
            cal.T_base_task.matrix,
            cal.T_flange_tcp.matrix,
            R,
            points_task=None if points_task is None else list(np.asarray(points_task).reshape(-1, 3)),
            true_tip_task=self.rig.true_tip_task if self.rig is not None else None,
            session=self.session,
        )

    def run_all(self) -> Calibration:
        """intrinsics, handeye, pivot, task, write the file; returns it loaded (refusals applied)."""
        self.intrinsics()
        self.handeye()
        self.pivot()
        self.task()  # the last part: it writes the file (each step writes it once every part exists)
        missing = self.workbook.missing()
        if missing:
            raise CalibrationIncomplete(missing)
        return self.load()
