"""The executor: task→base mapping, jerk-limited Cartesian reference (Ruckig), resolved-rate control
(Pinocchio) to joint position setpoints, and the heuristic cut and retract.

Per control cycle the streaming loop calls :meth:`CartesianReference.step` (or samples
:meth:`CutMotion.cut_path`) and then the drive's step: :meth:`ResolvedRateController.step` followed by the
:class:`~runtime.executor.acceleration_governor.JointAccelerationGovernor`, in one call of the compiled kernel
(:mod:`runtime.executor.rate_kernel`) when it is built and reproduces them, else in Python.
"""

from runtime.executor.cartesian_reference import (
    DEFAULT_BLEND_RADIUS,
    DEFAULT_MIN_SPACING,
    CartesianReference,
    CartesianSetpoint,
    ReferenceLimits,
    ReferenceTarget,
    TargetKind,
)
from runtime.executor.collector_pause import collector_paused, release_frozen
from runtime.executor.cut_motion import CutMotion, retract_waypoint
from runtime.executor.errors import ExecutorError
from runtime.executor.executor import ExecutionResult, ExecutionStatus, Executor, Frame, Phase
from runtime.executor.frames import check_transform, transform_points, transform_vectors
from runtime.executor.resolved_rate import (
    RateCommand,
    RateGains,
    ResolvedRateController,
    joint_speed_bound,
)
from runtime.executor.safety_limits import safety_limits_from_config
from runtime.executor.streaming_loop import LoopSettings, LoopTiming, StreamingLoop

__all__ = [
    "ExecutionResult",
    "ExecutionStatus",
    "Executor",
    "Frame",
    "Phase",
    "safety_limits_from_config",
    "LoopSettings",
    "LoopTiming",
    "StreamingLoop",
    "DEFAULT_BLEND_RADIUS",
    "DEFAULT_MIN_SPACING",
    "CartesianReference",
    "CartesianSetpoint",
    "ReferenceLimits",
    "ReferenceTarget",
    "TargetKind",
    "collector_paused",
    "release_frozen",
    "CutMotion",
    "retract_waypoint",
    "ExecutorError",
    "check_transform",
    "transform_points",
    "transform_vectors",
    "RateCommand",
    "RateGains",
    "ResolvedRateController",
    "joint_speed_bound",
]
