"""Calibration motions on the cell's one control loop: checked joint moves, settle, measured poses.

The motions run on the executor's :class:`~runtime.executor.streaming_loop.StreamingLoop` (the project's one
control loop: LoopPacer at ``control.rate_hz``, every setpoint checked by the
:class:`safety.SetpointSupervisor` built from ``runtime.executor.safety_limits``, cautery off first and a
jerk-limited stop on any fault, then hold). This module adds what calibration needs and the executor's
Cartesian moves do not give: joint-space moves to full flange POSES (the tool tilts), planned as jerk-limited lines and
checked whole before anything is sent (:func:`~runtime.calibration_routines.joint_trajectory.plan_joint_move`).
The cautery is never asked for: the motion source is not a cut source and the operator enable is never held.

Between motions the loop keeps sending the hold position (so the arm's command watchdog stays fed while the
camera captures). A fault is latched: every later move raises :class:`MotionFault` until a new mover is
opened (an operator decision, never automatic).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from hardware.arm import Arm, ArmState
from hardware.cautery import CauteryUnit
from hardware.errors import DeviceTimeoutError
from hardware.kinematics import RobotKinematics
from runtime.calibration_routines.errors import MotionFault
from runtime.calibration_routines.ik import solve_flange_ik
from runtime.calibration_routines.joint_trajectory import JointTrajectory, MotionCaps, plan_joint_move, sample_line
from runtime.cell_config import CellConfig
from runtime.executor.safety_limits import safety_limits_from_config
from runtime.executor.streaming_loop import LoopSettings, MotionStep, StreamingLoop
from safety import CauteryInterlock, EStopLatch, SafetyEvent, SetpointSupervisor

__all__ = ["JointMover"]

FloatArray = npt.NDArray[np.float64]

_HANDOVER_TOL = 1e-3
"""Largest gap [rad] between the planned start and the loop's last setpoint at hand-over (else refused)."""


@dataclass
class _LineSource:
    """A motion source streaming one planned line, re-sampled from the loop's last setpoint at hand-over."""

    positions: FloatArray
    label: str = "calibration"
    cut_phase: bool = False
    _k: int = 0

    def step(self, q_cmd: FloatArray, q_measured: FloatArray | None) -> MotionStep:
        k = min(self._k, self.positions.shape[0] - 1)
        self._k += 1
        return MotionStep(q_next=self.positions[k], finished=k == self.positions.shape[0] - 1)


class JointMover:
    """Moves the arm through calibration poses under the safety supervisor.

    Args:
        arm, cautery: the cell's arm and cautery links.
        urdf: URDF of the arm with the tool the supervisor checks (``Cell.urdf``).
        kinematics: a kinematics instance for planning in the caller's thread (same tool as ``urdf``).
        config: the cell configuration (control rate, safety section).
        T_base_task: task frame placing the workspace box [m], shape (4, 4) (the best prior: the last
            calibration, or the nominal layout before the first one).
        estop: the cell's e-stop latch.
        caps: motion caps (default: 60 % of the supervisor's limits, :meth:`MotionCaps.within`).
        settle_tolerance: the measured joints must come within this of the setpoint [rad].
        settle_timeout: the most time waited for it [s].
    """

    def __init__(
        self,
        arm: Arm,
        cautery: CauteryUnit,
        urdf: str,
        kinematics: RobotKinematics,
        config: CellConfig,
        T_base_task: npt.ArrayLike,
        estop: EStopLatch,
        *,
        caps: MotionCaps | None = None,
        settle_tolerance: float = 1e-5,
        settle_timeout: float = 2.0,
    ) -> None:
        self.arm = arm
        self.cautery = cautery
        self.kin = kinematics
        self.config = config
        rate = float(config.control.rate_hz)
        self.dt = 1.0 / rate
        self.limits = safety_limits_from_config(config.safety, urdf, T_base_task)
        self.caps = caps if caps is not None else MotionCaps.within(self.limits, self.dt)
        self.settle_tolerance = float(settle_tolerance)
        self.settle_timeout = float(settle_timeout)
        self.margin = math.radians(config.safety.joint_margin_deg)
        self.events: list[SafetyEvent] = []
        # future_tolerance: the loop stamps ``now`` before it reads the newest state, so a state that arrives
        # in between (another thread held the GIL) lies slightly "in the future"; 1 ms is too tight for a
        # process that also renders and fits (measured up to ~2 ms here), 10 ms is far below any staleness.
        self.supervisor = SetpointSupervisor(
            urdf, self.limits, "tcp", self.dt, estop=estop, on_event=self.events.append, future_tolerance=0.01
        )
        self.loop = StreamingLoop(
            arm,
            cautery,
            self.supervisor,
            kinematics,
            LoopSettings(
                rate_hz=rate,
                max_deadline_misses=config.control.max_deadline_misses,
                realtime_priority=config.control.realtime_priority,
                io_thread_priority=config.control.io_thread_priority,
                cpu_latency_us=config.control.cpu_latency_us,
                cpu=config.control.cpu,
            ),
            estop=estop,
            interlock=CauteryInterlock(config.safety.cautery_max_distance),
            operator_enable=lambda: False,
        )
        self.moves = 0
        cautery.disable()

    @classmethod
    def from_cell(cls, cell: object, T_base_task: npt.ArrayLike | None = None, **kwargs: object) -> JointMover:
        """A mover on an opened :class:`runtime.cell.Cell` (own planning kinematics with the cell's tool)."""
        from runtime.cell import Cell

        assert isinstance(cell, Cell)
        kin = RobotKinematics(cell.config.robot.model, cell.frames.T_flange_tcp)
        T = cell.frames.T_base_task if T_base_task is None else T_base_task
        return cls(cell.arm, cell.cautery, cell.urdf, kin, cell.config, T, cell.estop, **kwargs)  # type: ignore[arg-type]

    # ------------------------------------------------------------------------------------------ state
    def _raise_fault(self) -> None:
        f = self.loop.fault
        if f is not None:
            raise MotionFault([f.message, *(str(e.violation) for e in self.events[-5:])])
        if self.loop.exit_error is not None:
            raise MotionFault([f"the control loop stopped sending: {self.loop.exit_error!r}"])

    def _state(self, timeout_s: float = 1.0) -> ArmState:
        try:
            return self.arm.wait_for_state(timeout_s=timeout_s)
        except DeviceTimeoutError as e:
            raise MotionFault([f"no arm state: {e}"]) from e

    def current_setpoint(self) -> FloatArray:
        """The last setpoint sent [rad], shape (7,) (the measured joints before the first motion)."""
        q = self.loop.last_sent
        if q is not None:
            return q
        return np.array(self._state().q, dtype=np.float64)

    # ---------------------------------------------------------------------------------------- motions
    def move_to_joints(self, q_goal: npt.ArrayLike, label: str = "calibration") -> JointTrajectory:
        """Move to ``q_goal`` [rad], shape (7,), along a checked jerk-limited line; returns when the last setpoint went.

        Raises:
            MotionRefused: the planned motion leaves a limit (nothing sent).
            MotionFault: the loop stopped the arm (or the move did not finish in time).
        """
        self._raise_fault()
        q0 = self.current_setpoint()
        goal = np.asarray(q_goal, dtype=np.float64)
        traj = plan_joint_move(q0, goal, self.dt, self.caps, self.limits, self.kin)

        def factory(q_last: FloatArray) -> _LineSource:
            gap = float(np.max(np.abs(q_last - q0)))
            if gap > _HANDOVER_TOL:
                raise MotionFault([f"the arm's setpoint moved {gap:.4g} rad since planning (> {_HANDOVER_TOL})"])
            return _LineSource(sample_line(q_last, goal, traj.path), label)

        self.loop.submit([factory])
        done = self.loop.wait(traj.duration + 5.0)
        self._raise_fault()
        if not done:
            self.loop.request_abort("calibration move did not finish in time")
            self.loop.wait(5.0)
            raise MotionFault([f"move did not finish within {traj.duration + 5.0:.1f} s"])
        self.moves += 1
        return traj

    def move_to_flange(self, T_base_flange: npt.ArrayLike, label: str = "calibration") -> FloatArray:
        """Move the flange to ``T_base_flange`` [m], shape (4, 4) (IK from the current setpoint); returns q."""
        self._raise_fault()
        q = solve_flange_ik(self.kin, T_base_flange, self.current_setpoint(), margin=self.margin)
        self.move_to_joints(q, label)
        return q

    def move_through(self, poses: Sequence[npt.ArrayLike], label: str = "calibration") -> FloatArray:
        """Move the flange through ``poses`` (each (4, 4) [m]) in turn; returns the last joint goal."""
        q = self.current_setpoint()
        for T in poses:
            q = self.move_to_flange(T, label)
        return q

    def settle(self) -> ArmState:
        """Wait until the measured joints are within ``settle_tolerance`` of the setpoint; that state.

        Raises:
            MotionFault: a fault, or not settled within ``settle_timeout``.
        """
        q_cmd = self.current_setpoint()
        deadline = time.monotonic() + self.settle_timeout
        err = math.inf
        while time.monotonic() < deadline:
            self._raise_fault()
            st = self._state()
            err = float(np.max(np.abs(st.q - q_cmd)))
            if err <= self.settle_tolerance:
                return st
        raise MotionFault(
            [
                f"the arm did not settle: {err:.3g} rad from its setpoint after {self.settle_timeout} s "
                f"(tolerance {self.settle_tolerance:.3g} rad)"
            ]
        )

    def measured_flange_pose(self, samples: int = 5) -> tuple[FloatArray, FloatArray]:
        """After settling: the flange pose from the mean of ``samples`` measured states.

        Returns:
            ``(T_base_flange (4, 4) [m], q (7,) [rad])``.
        """
        self.settle()
        qs = [np.array(self._state().q, dtype=np.float64) for _ in range(max(1, samples))]
        q = np.mean(qs, axis=0)
        return self.kin.frame_pose(q, "link_ee"), q

    def close(self) -> None:
        """End the control loop (stopping first if the arm moves); the cautery stays off. Never raises."""
        try:
            self.loop.close()
        except Exception:  # noqa: S110 - closing must go on
            pass
        self.cautery.disable()
