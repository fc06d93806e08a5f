"""The sim cell's calibration rig: fiducial rendering, operator stand-ins and the truth, for an opened sim cell.

What it does (and what a real cell does instead):

- :meth:`SimRig.before_capture`: puts the fiducial sphere into the virtual D405's scene at its TRUE pose for
  the measured joints (a real camera just sees it); :attr:`SimRig.hidden_poses` hides it for chosen pose
  indices (a sphere out of view or occluded);
- :meth:`SimRig.pivot_targets`, :meth:`SimRig.mark_targets`: flange poses that put the TRUE tip into the
  divot / on each mark (``sim_mock.fiducial``), which the arm then drives to (an operator's hands, on a real
  cell);
- :meth:`SimRig.prior`: the NOMINAL layout (never the truth) as the routines' prior (crop, workspace box);
- :meth:`SimRig.true_tip_task`: where the tip really is, for the check and the benchmark;
- :meth:`SimRig.rearm`: the mock KUKA's sim-only REARM when its session ended (a previous run stopped
  streaming and its watchdog fired).

The truth is re-derived from the cell's config with the same ``draw_true_frames`` call the cell made, and
checked against ``cell.truth.frames``.
"""

from __future__ import annotations

import time

import numpy as np
import numpy.typing as npt

from hardware.kinematics import RobotKinematics
from hardware.ros_messages import MsgType, encode, header, new
from hardware.wire_keys import ProjectTopic
from hardware.zenoh_session import put_blocking
from runtime.calibration_routines.errors import CalibrationRoutineError
from runtime.calibration_routines.task_frame_routine import TaskMarks
from runtime.cell import Cell, CellFrames, tool_transform, wait_commandable
from sim_mock.cell_geometry import NOMINAL_T_BASE_TASK, TABLE_Z
from sim_mock.cell_truth import TrueFrames, draw_true_frames, nominal_T_base_camera
from sim_mock.fiducial import (
    DEFAULT_PLACEMENT_NOISE,
    FIDUCIAL_RADIUS,
    fiducial_center,
    pivot_flange_poses,
    touch_flange_pose,
    with_fiducial,
)
from sim_mock.scene import Scene
from sim_mock.virtual_d405 import VirtualD405

__all__ = ["DIVOT_TASK", "HANDEYE_SHIFT", "SimRig"]

FloatArray = npt.NDArray[np.float64]

DIVOT_TASK = (0.12, -0.32, TABLE_Z)
"""The pivot divot on the table, TRUE task frame [m] (beside the tissue's near corner: every tilt in reach)."""

HANDEYE_SHIFT = (0.02, 0.0, 0.03)
"""The hand–eye centre pose: the home flange pose moved by this, base frame [m] (away from the robot and up:
the elbow stays clear of its limit over the pose set; the sphere ≈ 0.18 m in front of the camera)."""


class SimRig:
    """Calibration stand-ins for an opened sim :class:`~runtime.cell.Cell`.

    Args:
        cell: the opened sim cell.
        hidden_poses: hand–eye pose indices at which the fiducial is not shown.
        placement_noise: σ per axis of the stand-in's tip placement [m].
        seed: seed of the placement noise.
    """

    def __init__(
        self,
        cell: Cell,
        hidden_poses: set[int] | None = None,
        placement_noise: float = DEFAULT_PLACEMENT_NOISE,
        seed: int = 0,
    ) -> None:
        if cell.truth is None or cell.config.sim is None or not isinstance(cell.camera, VirtualD405):
            raise CalibrationRoutineError("SimRig needs an opened SIM cell (truth, sim section, virtual D405)")
        self.cell: Cell = cell
        self.hidden_poses: set[int] = set() if hidden_poses is None else set(hidden_poses)
        self.placement_noise: float = float(placement_noise)
        self.seed = int(seed)
        tool = cell.config.robot.tool
        self.tool_nominal: FloatArray = tool_transform(tool.tcp_xyz, tool.tcp_rpy)
        self.true: TrueFrames = draw_true_frames(
            cell.config.sim.seed, cell.config.sim.perturb_frames, self.tool_nominal
        )
        t = cell.truth.frames
        for name in ("T_base_camera", "T_flange_tcp", "T_base_task"):
            if not np.allclose(getattr(self.true, name), getattr(t, name), atol=1e-12):
                raise CalibrationRoutineError(f"SimRig: re-drawn {name} differs from the cell's truth")
        self.kin: RobotKinematics = RobotKinematics(
            cell.config.robot.model, self.true.T_flange_tcp
        )  # caller thread only
        self.scene: Scene = cell.truth.scene
        self._rng: np.random.Generator = np.random.default_rng(self.seed)
        self.home: FloatArray = np.asarray(cell.config.robot.home_joints, dtype=np.float64)

    # --------------------------------------------------------------------------------------------- prior
    def prior(self) -> CellFrames:
        """The NOMINAL frames (layout drawing + the config's nominal tool): what is known before calibrating."""
        return CellFrames(
            T_base_task=np.asarray(NOMINAL_T_BASE_TASK, dtype=np.float64),
            T_base_camera=nominal_T_base_camera(),
            T_flange_tcp=self.tool_nominal,
            source="nominal",
        )

    def home_flange(self) -> FloatArray:
        """Flange pose at the cell's home joints [m], shape (4, 4) (tool pointing down)."""
        return np.asarray(self.kin.frame_pose(self.home, "link_ee"), dtype=np.float64)

    def handeye_center(self) -> FloatArray:
        """Where the operator would put the sphere in view: the home flange pose, shifted (4, 4) [m]."""
        T = self.home_flange()
        T[:3, 3] += np.asarray(HANDEYE_SHIFT)
        return T

    # ------------------------------------------------------------------------------------------ camera
    def before_capture(self, index: int, q: npt.ArrayLike) -> None:
        """Show the fiducial at its TRUE position for the measured joints ``q`` [rad] (hidden if asked)."""
        camera = self.cell.camera
        assert isinstance(camera, VirtualD405)
        if index in self.hidden_poses:
            camera.set_scene(with_fiducial(self.scene, None))
            return
        T_base_flange = self.kin.frame_pose(np.asarray(q, dtype=np.float64), "link_ee")
        c = fiducial_center(np.linalg.inv(self.true.T_base_task), T_base_flange, self.true.fiducial_flange)
        camera.set_scene(with_fiducial(self.scene, c, FIDUCIAL_RADIUS))

    def hide_fiducial(self) -> None:
        """Back to the plain scene (the sphere dismounted)."""
        camera = self.cell.camera
        assert isinstance(camera, VirtualD405)
        camera.set_scene(self.scene)

    # ------------------------------------------------------------------------------- operator stand-ins
    def pivot_targets(self) -> FloatArray:
        """Flange poses [m], (K, 4, 4), holding the TRUE tip in the divot at :data:`DIVOT_TASK`, tilted."""
        p = self.true.T_base_task[:3, :3] @ np.asarray(DIVOT_TASK) + self.true.T_base_task[:3, 3]
        R0 = self.home_flange()[:3, :3]
        return pivot_flange_poses(self.true.T_flange_tcp, p, R0, self._rng, placement_noise=self.placement_noise)

    def mark_targets(self, marks: TaskMarks) -> FloatArray:
        """Flange poses [m], (N, 4, 4), touching each mark (placed in the TRUE task frame) with the TRUE tip,
        tool pointing down; order: origin, x-axis marks, plane marks."""
        R0 = self.home_flange()[:3, :3]
        T = self.true.T_base_task
        return np.stack(
            [
                touch_flange_pose(self.true.T_flange_tcp, T[:3, :3] @ m + T[:3, 3], R0, self._rng, self.placement_noise)
                for m in marks.all_points()
            ]
        )

    # ---------------------------------------------------------------------------------------- truth
    def true_tip_task(self, q: npt.ArrayLike) -> FloatArray:
        """The TRUE tip position in the TRUE task frame [m], shape (3,), at joints ``q`` [rad]."""
        p = self.kin.tcp_position(np.asarray(q, dtype=np.float64))
        T = self.true.T_base_task
        return np.asarray(T[:3, :3].T @ (p - T[:3, 3]), dtype=np.float64)

    # ------------------------------------------------------------------------------------------ mock
    def rearm(self, timeout_s: float = 5.0) -> None:
        """Make the mock arm commandable: REARM it (sim-only wire key) unless it already is.

        Raises:
            HardwareError: zenoh refused the REARM's put (or no new arm state arrived while waiting).
            CellError: the arm is not commandable after ``timeout_s`` [s].
        """
        st = self.cell.arm.latest_state()
        if st is not None and st.commandable:
            return
        msg = new(MsgType.SIM_CONTROL, header=header(time.time()), action="rearm")
        key = self.cell.keys.project(ProjectTopic.SIM_CONTROL)
        put_blocking(self.cell.session, key, encode(MsgType.SIM_CONTROL, msg))  # a dropped rearm: a stuck rig
        wait_commandable(self.cell.arm, timeout_s)
