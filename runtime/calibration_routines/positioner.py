"""How the flange gets to a calibration pose: by the operator's hand (real cell) or by the arm (sim cell).

Pivot and task-frame calibration need the TIP on a physical feature (the divot, a mark): on a real cell only an
operator can put it there (hand guiding; the runtime only reads the arm's state); in the sim cell the
operator's stand-in (``sim_mock.fiducial``: poses that put the TRUE tip there) gives target flange poses and
the arm is moved there under the safety supervisor. Both satisfy :class:`Positioner`, so the routines are the
same code on both cells.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Protocol

import numpy as np
import numpy.typing as npt

from hardware.arm import Arm
from hardware.kinematics import RobotKinematics
from runtime.calibration_routines.errors import CalibrationRoutineError
from runtime.calibration_routines.joint_mover import JointMover
from runtime.calibration_routines.session import OperatorSession, Step

__all__ = ["Positioner", "OperatorPositioner", "MoverPositioner", "lifted"]

FloatArray = npt.NDArray[np.float64]


def lifted(T_base_flange: npt.ArrayLike, height: float) -> FloatArray:
    """``T_base_flange`` (4, 4) moved up by ``height`` [m] along the base z axis (same orientation)."""
    T = np.array(T_base_flange, dtype=np.float64)
    T[2, 3] += height
    return T


class Positioner(Protocol):
    """Brings the flange to pose ``index`` of a routine and reports where it is."""

    @property
    def count(self) -> int:
        """Number of poses this positioner will visit."""
        ...

    def place(self, index: int, instruction: str) -> None:
        """Bring the flange to pose ``index`` (the operator is shown ``instruction``)."""
        ...

    def flange_pose(self) -> FloatArray:
        """The measured flange pose now, ``T_base_flange`` (4, 4) [m] (the arm still)."""
        ...

    def finish(self) -> None:
        """Leave the last pose safely (lift the tip off the feature)."""
        ...


class OperatorPositioner:
    """Real cell: the operator places the tip by hand; the pose is read from the arm (which must be still).

    Args:
        arm: the arm link (state only: nothing is commanded).
        kinematics: for the flange pose.
        session: the operator session (prompts).
        step: the calibration step (for the prompts).
        count: number of poses to ask for.
        still_tolerance: two readings 0.2 s apart must agree within this [rad].
    """

    def __init__(
        self,
        arm: Arm,
        kinematics: RobotKinematics,
        session: OperatorSession,
        step: Step,
        count: int,
        still_tolerance: float = 2e-5,
    ) -> None:
        if count < 1:
            raise CalibrationRoutineError(f"OperatorPositioner: count must be >= 1, got {count}")
        self.arm = arm
        self.kin = kinematics
        self.session = session
        self.step = step
        self._count = int(count)
        self.still_tolerance = float(still_tolerance)

    @property
    def count(self) -> int:
        return self._count

    def place(self, index: int, instruction: str) -> None:
        self.session.confirm(self.step, f"pose {index + 1}/{self._count}: {instruction}")

    def flange_pose(self) -> FloatArray:
        for _ in range(3):
            q1 = np.array(self.arm.wait_for_state(1.0).q)
            time.sleep(0.2)
            q2 = np.array(self.arm.wait_for_state(1.0).q)
            if float(np.max(np.abs(q2 - q1))) <= self.still_tolerance:
                return self.kin.frame_pose(0.5 * (q1 + q2), "link_ee")
            self.session.say("the arm is still moving: hold it still")
        raise CalibrationRoutineError(
            f"the arm did not stay still (within {self.still_tolerance} rad over 0.2 s) for a reading"
        )

    def finish(self) -> None:
        self.session.say("lift the tip off the fixture")


class MoverPositioner:
    """Sim cell (or an automated fixture): the arm moves to given flange poses, approaching from above.

    Args:
        mover: the joint mover (every setpoint checked by the supervisor).
        targets: flange poses [m], each (4, 4).
        approach: each target is approached from, and left to, the same pose this much higher [m].
        label: phase label of the motions.
    """

    def __init__(
        self, mover: JointMover, targets: Sequence[npt.ArrayLike], approach: float = 0.01, label: str = "calibration"
    ) -> None:
        if len(targets) < 1:
            raise CalibrationRoutineError("MoverPositioner needs at least one target pose")
        if not (0.0 <= approach <= 0.1):
            raise CalibrationRoutineError(f"approach height must lie in [0, 0.1] m, got {approach}")
        self.mover = mover
        self.targets = [np.array(T, dtype=np.float64) for T in targets]
        self.approach = float(approach)
        self.label = label
        self._at: int | None = None

    @property
    def count(self) -> int:
        return len(self.targets)

    def place(self, index: int, instruction: str) -> None:
        if self._at is not None and self.approach > 0.0:
            self.mover.move_to_flange(lifted(self.targets[self._at], self.approach), self.label)
        T = self.targets[index]
        if self.approach > 0.0:
            self.mover.move_to_flange(lifted(T, self.approach), self.label)
        self.mover.move_to_flange(T, self.label)
        self._at = index

    def flange_pose(self) -> FloatArray:
        T, _ = self.mover.measured_flange_pose()
        return T

    def finish(self) -> None:
        if self._at is not None and self.approach > 0.0:
            self.mover.move_to_flange(lifted(self.targets[self._at], self.approach), self.label)
        self._at = None
