"""The supervisor's :class:`safety.SafetyLimits` from the cell config, the arm's URDF and the task frame.

Mapping (cell config ``safety`` section → ``safety.SafetyLimits``):

* joints: the URDF position and velocity limits (``joint_limits_from_urdf``), shrunk by
  ``joint_margin_deg`` [deg → rad]; velocity × ``joint_velocity_scale``; acceleration
  ``joint_acceleration`` [rad/s²]; per-setpoint step ``max_step`` [rad]; stop jerk ``stop_jerk`` [rad/s³];
* workspace: the box ``workspace_min`` … ``workspace_max`` given in the TASK frame, placed in the base frame
  by ``T_base_task`` (an oriented box);
* ``max_tool_speed`` [m/s], ``min_manipulability`` [-], ``state_timeout`` [s], ``max_tracking_error`` [rad],
  ``cautery_max_distance`` [m] as they are; commandable session states: FRI COMMANDING_ACTIVE only; lowest
  connection quality: FRI GOOD (not in the cell config: never lower).
"""

from __future__ import annotations

import math

import numpy.typing as npt

from runtime.cell_config import SafetyLimitsConfig
from runtime.executor.errors import ExecutorError
from runtime.executor.frames import check_transform
from safety import COMMANDING_ACTIVE, SafetyError, SafetyLimits, WorkspaceBox, joint_limits_from_urdf

__all__ = ["safety_limits_from_config"]


def safety_limits_from_config(
    safety: SafetyLimitsConfig, urdf: str, T_base_task: npt.ArrayLike
) -> SafetyLimits:
    """Every limit the setpoint supervisor enforces, for one cell.

    Args:
        safety: the cell's ``safety`` section (validated by the config loader).
        urdf: URDF text of the arm with its calibrated tool (``Cell.urdf``).
        T_base_task: calibrated task frame in the base frame, shape (4, 4), rigid; the workspace box corners
            are task-frame coordinates [m].

    Returns:
        The limits (joint limits with margin, workspace box in the base frame, tool speed, singularity,
        state timeout, tracking error, cautery distance).

    Raises:
        ExecutorError: the transform is not rigid, or the safety package refused a value (its message names
            the field, the value and the bound).
    """
    T = check_transform(T_base_task, "T_base_task")
    try:
        joints = joint_limits_from_urdf(
            urdf,
            margin=math.radians(safety.joint_margin_deg),
            velocity_scale=safety.joint_velocity_scale,
            a_max=safety.joint_acceleration,
            max_step=safety.max_step,
            j_max=safety.stop_jerk,
        )
        box = WorkspaceBox.from_corners(safety.workspace_min, safety.workspace_max, T)
        return SafetyLimits(
            joints=joints,
            workspace=box,
            max_tool_speed=safety.max_tool_speed,
            min_manipulability=safety.min_manipulability,
            state_timeout=safety.state_timeout,
            max_tracking_error=safety.max_tracking_error,
            cautery_max_distance=safety.cautery_max_distance,
            commandable_states=frozenset({COMMANDING_ACTIVE}),
        )
    except SafetyError as e:
        raise ExecutorError(f"the cell's safety limits were refused: {e}") from e
