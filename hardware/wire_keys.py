"""Zenoh key expressions of the wire.

The driver's keys are those zenoh-bridge-ros2dds gives lbr_fri_ros2_stack's topics: a ROS 2 topic maps to the
zenoh key of the same name without the leading slash (``/lbr/state`` → ``lbr/state``). The project's own keys
(cautery, e-stop, events, mock-cell truth and control) live under a configurable prefix, by default the robot
namespace, so that ``/lbr/cautery/command`` on a ROS 2 graph and ``lbr/cautery/command`` on zenoh agree.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import Enum

from hardware.errors import HardwareError
from hardware.ros_messages import MsgType

__all__ = [
    "DEFAULT_NAMESPACE",
    "ProjectTopic",
    "PROJECT_TOPIC_TYPES",
    "normalize_namespace",
    "command_key",
    "state_key",
    "joint_states_key",
    "project_key",
    "WireKeys",
]

DEFAULT_NAMESPACE = "lbr"
_SEGMENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")  # used with fullmatch: "lbr\n" is refused


class ProjectTopic(str, Enum):
    """The project's own topics (value: the key suffix under the prefix)."""

    CAUTERY_COMMAND = "cautery/command"
    CAUTERY_STATUS = "cautery/status"
    ESTOP = "estop"
    ESTOP_LATCH = "estop/latch"
    """A queryable: each runtime latches its e-stop on a query there and replies (an ``EStop`` each way) — the
    acknowledgement ``cautery estop`` waits for."""
    SAFETY_EVENTS = "safety/events"
    TRIAL_EVENTS = "trial/events"
    SIM_TRUTH = "sim/truth"
    SIM_CONTROL = "sim/control"
    SIM_EVENTS = "sim/events"


PROJECT_TOPIC_TYPES: dict[ProjectTopic, MsgType] = {
    ProjectTopic.CAUTERY_COMMAND: MsgType.CAUTERY_COMMAND,
    ProjectTopic.CAUTERY_STATUS: MsgType.CAUTERY_STATUS,
    ProjectTopic.ESTOP: MsgType.ESTOP,
    ProjectTopic.ESTOP_LATCH: MsgType.ESTOP,
    ProjectTopic.SAFETY_EVENTS: MsgType.SAFETY_EVENT,
    ProjectTopic.TRIAL_EVENTS: MsgType.TRIAL_EVENT,
    ProjectTopic.SIM_TRUTH: MsgType.SIM_TRUTH,
    ProjectTopic.SIM_CONTROL: MsgType.SIM_CONTROL,
    ProjectTopic.SIM_EVENTS: MsgType.SIM_EVENT,
}
"""Message type carried on each project topic."""


def normalize_namespace(ns: str) -> str:
    """``ns`` as a zenoh key prefix: leading/trailing ``/`` stripped, segments ``[A-Za-z_][A-Za-z0-9_]*``.

    ``"/lbr"`` and ``"lbr/"`` give ``"lbr"``; ``"robots/left"`` stays. Wildcards (``*``, ``$``), ``?``,
    ``#``, empty segments and an empty namespace raise ``HardwareError``.
    """
    if not isinstance(ns, str):
        raise HardwareError(f"namespace must be a string, got {type(ns).__name__}")
    stripped = ns.strip("/")
    segments = stripped.split("/")
    if not stripped or not all(_SEGMENT.fullmatch(s) for s in segments):
        raise HardwareError(
            f"namespace {ns!r} is not valid: use '/'-separated segments of letters, digits and '_' "
            "not starting with a digit (e.g. 'lbr' or 'robots/left'), no wildcards or empty segments"
        )
    return stripped


def command_key(ns: str = DEFAULT_NAMESPACE) -> str:
    """Key of ``<ns>/command/joint_position`` (``lbr_fri_idl/msg/LBRJointPositionCommand``)."""
    return f"{normalize_namespace(ns)}/command/joint_position"


def state_key(ns: str = DEFAULT_NAMESPACE) -> str:
    """Key of ``<ns>/state`` (``lbr_fri_idl/msg/LBRState``)."""
    return f"{normalize_namespace(ns)}/state"


def joint_states_key(ns: str = DEFAULT_NAMESPACE) -> str:
    """Key of ``<ns>/joint_states`` (``sensor_msgs/msg/JointState``)."""
    return f"{normalize_namespace(ns)}/joint_states"


def project_key(topic: ProjectTopic | str, prefix: str = DEFAULT_NAMESPACE) -> str:
    """Key of one project topic under ``prefix``: ``project_key(ProjectTopic.ESTOP)`` → ``"lbr/estop"``."""
    try:
        t = ProjectTopic(topic)
    except ValueError:
        raise HardwareError(
            f"unknown project topic {topic!r}; valid: {[p.value for p in ProjectTopic]}"
        ) from None
    return f"{normalize_namespace(prefix)}/{t.value}"


@dataclass(frozen=True)
class WireKeys:
    """Every key of one cell.

    Attributes:
        namespace: robot namespace of the driver's topics (normalised).
        prefix: prefix of the project's topics (normalised); the namespace when built with ``prefix=None``.
    """

    namespace: str = DEFAULT_NAMESPACE
    prefix: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "namespace", normalize_namespace(self.namespace))
        object.__setattr__(
            self, "prefix", self.namespace if self.prefix is None else normalize_namespace(self.prefix)
        )

    @property
    def command(self) -> str:
        return command_key(self.namespace)

    @property
    def state(self) -> str:
        return state_key(self.namespace)

    @property
    def joint_states(self) -> str:
        return joint_states_key(self.namespace)

    @property
    def commanders(self) -> str:
        """Root of the liveliness tokens of the processes that may command this arm (``<ns>/commanders``;
        :class:`hardware.command_claim.CommandClaim`): no message is published there."""
        return f"{self.namespace}/commanders"

    def project(self, topic: ProjectTopic | str) -> str:
        """Key of a project topic under this cell's prefix."""
        assert self.prefix is not None  # set in __post_init__
        return project_key(topic, self.prefix)

    def all_keys(self) -> dict[str, MsgType]:
        """Every key of the cell with the message type it carries."""
        keys = {
            self.command: MsgType.LBR_JOINT_POSITION_COMMAND,
            self.state: MsgType.LBR_STATE,
            self.joint_states: MsgType.JOINT_STATE,
        }
        keys.update({self.project(t): PROJECT_TOPIC_TYPES[t] for t in ProjectTopic})
        return keys
