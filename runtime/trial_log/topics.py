"""The topics of a trial log: one table of name → ROS 2 type, QoS and meaning.

Names follow ROS 2 conventions (leading ``/``); the driver's topics sit under the default robot namespace
``lbr`` as lbr_fri_ros2_stack names them (FACTS §3), so a log of a real cell and of the mock cell look the
same. Frames (DESIGN "Frames and units"): ``base`` (KUKA link_0), ``flange`` (link_ee), ``tcp``, ``camera``
(D405 depth optical), ``task``.

Exactness (what replay reads back bit for bit): the depth image (raw uint16), the intrinsics (CameraInfo
``k``/``d`` are float64), :class:`DepthFrameInfo` (depth scale, exact float timestamp), the 256-point cloud
(float32, in farthest-point order), the rollouts, returns and deltas in the planner's dtypes, and the attached
calibration file. ``/tf_static`` carries the calibration's transforms for viewers (quaternions, not exact:
replay takes ``T_task_camera`` from the attached calibration file).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from enum import Enum

from hardware.ros_messages import normalize_type
from runtime.trial_log.errors import InvalidLogInput, UnknownTopic
from runtime.trial_log.qos import Durability, QosProfile, Reliability

__all__ = [
    "Frame",
    "LogTopic",
    "TopicSpec",
    "TOPICS",
    "topic_spec",
    "check_topic_name",
]


class Frame(str, Enum):
    """Frame ids used in the log's headers and transforms."""

    BASE = "base"
    TASK = "task"
    CAMERA = "camera"
    FLANGE = "flange"
    TCP = "tcp"


class LogTopic(str, Enum):
    """Every topic a trial log may hold (value: the ROS 2 topic name)."""

    DEPTH_IMAGE = "/camera/depth/image_raw"
    DEPTH_CAMERA_INFO = "/camera/depth/camera_info"
    DEPTH_FRAME_INFO = "/camera/depth/frame_info"
    CLOUD_RAW = "/perception/cloud_raw"
    CLOUD = "/perception/cloud"
    TF_STATIC = "/tf_static"
    TF = "/tf"
    JOINT_STATES = "/lbr/joint_states"
    JOINT_COMMAND = "/lbr/command/joint_position"
    LBR_STATE = "/lbr/state"
    ROLLOUTS = "/planner/rollouts"
    PLAN = "/planner/plan"
    PLAN_SUMMARY = "/planner/summary"
    GATE = "/planner/gate"
    TCP_REFERENCE = "/executor/tcp_reference"
    TCP_MEASURED = "/executor/tcp_measured"
    SAFETY_EVENTS = "/safety/events"
    TRIAL_EVENTS = "/trial/events"
    OPERATOR_ACTIONS = "/operator/actions"
    CAUTERY_COMMAND = "/cautery/command"
    CAUTERY_STATUS = "/cautery/status"
    ESTOP = "/estop"
    SIM_TRUTH = "/sim/truth"
    SIM_EVENTS = "/sim/events"


_TOPIC_NAME = re.compile(r"^(/[A-Za-z_][A-Za-z0-9_]*)+$")

_EVENTS = QosProfile(depth=100)
_STREAM = QosProfile(depth=10)
_SENSOR = QosProfile(depth=5, reliability=Reliability.BEST_EFFORT)
_LATCHED = QosProfile(depth=1, durability=Durability.TRANSIENT_LOCAL)


def check_topic_name(name: str) -> str:
    """``name`` if it is a valid ROS 2 topic name (``/seg/seg``, segments ``[A-Za-z_][A-Za-z0-9_]*``)."""
    if not isinstance(name, str) or not _TOPIC_NAME.match(name):
        raise InvalidLogInput(
            "topic", repr(name), "a ROS 2 topic name: '/'-prefixed segments of letters, digits, '_'"
        )
    return name


@dataclass(frozen=True)
class TopicSpec:
    """One row of the topic table.

    Attributes:
        name: ROS 2 topic name.
        msg_type: full ROS 2 type name (``pkg/msg/Name``), present in ``hardware.ros_messages``' typestore.
        qos: the QoS recorded as ``offered_qos_profiles``.
        description: what the topic holds (units and frames).
    """

    name: str
    msg_type: str
    qos: QosProfile = field(default_factory=QosProfile)
    description: str = ""

    def __post_init__(self) -> None:
        check_topic_name(self.name)
        object.__setattr__(self, "msg_type", normalize_type(self.msg_type))
        if not isinstance(self.qos, QosProfile):
            raise InvalidLogInput("qos", repr(self.qos), "a QosProfile")


def _row(topic: LogTopic, msg_type: str, qos: QosProfile, description: str) -> tuple[str, TopicSpec]:
    return topic.value, TopicSpec(topic.value, msg_type, qos, description)


TOPICS: dict[str, TopicSpec] = dict(
    [
        _row(LogTopic.DEPTH_IMAGE, "sensor_msgs/msg/Image", _SENSOR,
             "depth frame planned on: 16UC1 raw depth units (× depth_scale → m), frame camera"),
        _row(LogTopic.DEPTH_CAMERA_INFO, "sensor_msgs/msg/CameraInfo", _SENSOR,
             "intrinsics of that frame [px] (k, d float64), same stamp as the image"),
        _row(LogTopic.DEPTH_FRAME_INFO, "cautery_msgs/msg/DepthFrameInfo", _SENSOR,
             "depth scale [m/unit], exact timestamp [s], frame number, serial, meta of that frame"),
        _row(LogTopic.CLOUD_RAW, "sensor_msgs/msg/PointCloud2", _SENSOR,
             "points of the crop before farthest-point sampling, x,y,z float32 [m], frame task"),
        _row(LogTopic.CLOUD, "sensor_msgs/msg/PointCloud2", _SENSOR,
             "the planner's input: the 256 points in sampling order, x,y,z float32 [m], frame task"),
        _row(LogTopic.TF_STATIC, "tf2_msgs/msg/TFMessage", _LATCHED,
             "calibration: base→task, base→camera, flange→tcp [m]"),
        _row(LogTopic.TF, "tf2_msgs/msg/TFMessage", _STREAM, "moving frames: base→flange [m]"),
        _row(LogTopic.JOINT_STATES, "sensor_msgs/msg/JointState", _SENSOR,
             "measured joint positions [rad], velocities [rad/s], torques [N m]"),
        _row(LogTopic.JOINT_COMMAND, "lbr_fri_idl/msg/LBRJointPositionCommand", _STREAM,
             "every joint position setpoint sent [rad] (after the safety supervisor)"),
        _row(LogTopic.LBR_STATE, "lbr_fri_idl/msg/LBRState", _SENSOR, "the driver's FRI state"),
        _row(LogTopic.ROLLOUTS, "cautery_msgs/msg/Rollouts", _EVENTS,
             "all N rollouts × (T+1) positions [m] (task), returns, chosen index, truncation, deltas, seed"),
        _row(LogTopic.PLAN, "nav_msgs/msg/Path", _EVENTS,
             "the executed plan: waypoints 0..k of the chosen rollout [m], frame task"),
        _row(LogTopic.PLAN_SUMMARY, "cautery_msgs/msg/PlanSummary", _EVENTS,
             "the plan as shown to the operator: end point, return, gate, seed, model hashes, settings"),
        _row(LogTopic.GATE, "cautery_msgs/msg/GateResult", _EVENTS,
             "out-of-distribution gate: Chamfer score and threshold [m²], verdict"),
        _row(LogTopic.TCP_REFERENCE, "geometry_msgs/msg/PoseStamped", _STREAM,
             "the executor's Cartesian reference of the tool tip [m], frame base"),
        _row(LogTopic.TCP_MEASURED, "geometry_msgs/msg/PoseStamped", _STREAM,
             "the tool tip by forward kinematics of the measured joints [m], frame base"),
        _row(LogTopic.SAFETY_EVENTS, "cautery_msgs/msg/SafetyEvent", _EVENTS, "failed safety checks"),
        _row(LogTopic.TRIAL_EVENTS, "cautery_msgs/msg/TrialEvent", _EVENTS, "trial state transitions"),
        _row(LogTopic.OPERATOR_ACTIONS, "cautery_msgs/msg/OperatorAction", _EVENTS,
             "operator inputs (confirm, abort, cautery enable)"),
        _row(LogTopic.CAUTERY_COMMAND, "cautery_msgs/msg/CauteryCommand", _STREAM,
             "requests to the electrosurgical unit"),
        _row(LogTopic.CAUTERY_STATUS, "cautery_msgs/msg/CauteryStatus", _STREAM,
             "state reported by the electrosurgical unit"),
        _row(LogTopic.ESTOP, "cautery_msgs/msg/EStop", _EVENTS, "emergency stops raised"),
        _row(LogTopic.SIM_TRUTH, "cautery_msgs/msg/SimTruth", _LATCHED,
             "mock cell only: the true attachment point (never shown to the planner)"),
        _row(LogTopic.SIM_EVENTS, "cautery_msgs/msg/SimEvent", _EVENTS,
             "mock cell only: what the mock cell did (cut registered, command rejected, ...)"),
    ]
)  # fmt: skip
"""The topic table, keyed by topic name; every :class:`LogTopic` has a row."""

_missing = [t.value for t in LogTopic if t.value not in TOPICS]
if _missing:  # pragma: no cover - a row was deleted
    raise RuntimeError(f"trial log topics without a table row: {_missing}")


def topic_spec(topic: LogTopic | str) -> TopicSpec:
    """The table row of ``topic`` (a :class:`LogTopic` or its name); ``UnknownTopic`` listing the rows."""
    name = topic.value if isinstance(topic, LogTopic) else topic
    spec = TOPICS.get(name) if isinstance(name, str) else None
    if spec is None:
        raise UnknownTopic(str(topic), sorted(TOPICS))
    return spec
