"""Limits, the setpoint supervisor, watchdogs, e-stop and the cautery interlock. Imports nothing of ours.

Depends only on numpy, pinocchio and ruckig, so it can be reviewed alone. Fail closed everywhere: NaN
anywhere is a violation, an unknown state is a violation, a violation latches STOPPING (cautery off, a
jerk-limited stop, then HOLD) until an operator resets.
"""

from safety.arm_snapshot import ArmSnapshot
from safety.braking import (
    BrakeEnvelope,
    JointBrake,
    brake_bound,
    brake_envelope,
    brake_envelope_unchecked,
    brake_joint,
    stopping_distance,
)
from safety.checks import (
    check_clock,
    check_connection,
    check_finite,
    check_hold,
    check_joint_acceleration,
    check_joint_positions,
    check_joint_velocity,
    check_manipulability,
    check_session,
    check_shape,
    check_staleness,
    check_step,
    check_stop_envelope,
    check_stoppable,
    check_tool_speed,
    check_tracking,
    check_workspace,
)
from safety.clamps import scale_to_velocity_limits
from safety.errors import EStopError, KinematicsError, LimitsError, SafetyError, StopPlanningError
from safety.estop import EStopLatch, EStopRecord, EStopSource
from safety.interlock import CauteryInterlock, Decision, InterlockReason, cautery_allowed
from safety.limits import (
    COMMANDING_ACTIVE,
    CONNECTION_EXCELLENT,
    CONNECTION_GOOD,
    DEFAULT_STOP_JERK,
    JointLimits,
    SafetyLimits,
    WorkspaceBox,
    joint_limits_from_urdf,
)
from safety.mode import SupervisorMode
from safety.stop import (
    STOP_LIMIT_SHRINK,
    MotionState,
    StopTrajectory,
    plan_joint_stop,
    predicted_stop_distance,
    stop_acceleration,
)
from safety.supervisor import SetpointSupervisor, StopBounds, Verdict
from safety.tool_kinematics import ToolKinematics
from safety.violation import SafetyAction, SafetyEvent, Violation, ViolationKind
from safety.watchdog import DeadlineCounter, StateWatchdog

__all__ = [
    # errors
    "SafetyError",
    "LimitsError",
    "KinematicsError",
    "StopPlanningError",
    "EStopError",
    # limits
    "COMMANDING_ACTIVE",
    "CONNECTION_EXCELLENT",
    "CONNECTION_GOOD",
    "DEFAULT_STOP_JERK",
    "JointLimits",
    "WorkspaceBox",
    "SafetyLimits",
    "joint_limits_from_urdf",
    # violations and events
    "ViolationKind",
    "Violation",
    "SafetyAction",
    "SafetyEvent",
    "SupervisorMode",
    # pure checks and clamps
    "check_shape",
    "check_finite",
    "check_joint_positions",
    "check_joint_velocity",
    "check_joint_acceleration",
    "check_step",
    "check_stoppable",
    "check_stop_envelope",
    "check_hold",
    "check_workspace",
    "check_tool_speed",
    "check_manipulability",
    "check_staleness",
    "check_clock",
    "check_tracking",
    "check_connection",
    "check_session",
    "scale_to_velocity_limits",
    # braking and stop
    "JointBrake",
    "BrakeEnvelope",
    "brake_joint",
    "brake_bound",
    "brake_envelope",
    "brake_envelope_unchecked",
    "stopping_distance",
    "STOP_LIMIT_SHRINK",
    "MotionState",
    "StopTrajectory",
    "plan_joint_stop",
    "predicted_stop_distance",
    "stop_acceleration",
    # kinematics and supervisor
    "ToolKinematics",
    "ArmSnapshot",
    "Verdict",
    "SetpointSupervisor",
    "StopBounds",
    # watchdogs, e-stop, interlock
    "StateWatchdog",
    "DeadlineCounter",
    "EStopSource",
    "EStopRecord",
    "EStopLatch",
    "InterlockReason",
    "Decision",
    "cautery_allowed",
    "CauteryInterlock",
]
