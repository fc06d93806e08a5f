"""The trial log: one rosbag2-compatible MCAP file per trial (DESIGN "The log").

* :mod:`~runtime.trial_log.topics` — the topic table (names, ROS 2 types, QoS);
* :mod:`~runtime.trial_log.builders` — numpy / hardware dataclasses ↔ ROS 2 messages;
* :mod:`~runtime.trial_log.writer` — :class:`TrialLogWriter`, off the control thread, crash safe;
* :mod:`~runtime.trial_log.reader` — :class:`TrialLog`, also for killed trials;
* :mod:`~runtime.trial_log.decision` — a plan's logged decision and inputs, for replay;
* :mod:`~runtime.trial_log.plan_result` — a planner result as log messages, and its bitwise comparison;
* :mod:`~runtime.trial_log.recover` — rewrite a killed log as a complete file;
* :mod:`~runtime.trial_log.summary` — :func:`log_info` for ``cautery log info``.
"""

from runtime.trial_log.decision import (
    InputMatch,
    LoggedDecision,
    LoggedGate,
    LoggedPlanSummary,
    PlannerInputs,
    decisions,
    planner_inputs,
)
from runtime.trial_log.errors import InvalidLogInput, LogReadError, TrialLogError, UnknownTopic
from runtime.trial_log.metadata import LOG_FORMAT, AttachmentName, MetadataName
from runtime.trial_log.plan_result import decision_differences, plan_messages
from runtime.trial_log.qos import Durability, QosProfile, Reliability
from runtime.trial_log.reader import LoggedAttachment, LogMessage, ScanProgress, ScanStatus, TopicInfo, TrialLog
from runtime.trial_log.recover import RecoverReport, recover
from runtime.trial_log.summary import AttachmentSummary, LogInfo, TopicSummary, log_info
from runtime.trial_log.timeline import Timeline, TimelineEntry, TimelineSource, log_timeline
from runtime.trial_log.topics import TOPICS, Frame, LogTopic, TopicSpec, topic_spec
from runtime.trial_log.writer import (
    LogCloseReport,
    LogCompression,
    TrialLogWriter,
    WriterSettings,
    WriterStats,
)

__all__ = [
    "InputMatch",
    "LoggedDecision",
    "LoggedGate",
    "LoggedPlanSummary",
    "PlannerInputs",
    "decisions",
    "planner_inputs",
    "InvalidLogInput",
    "LogReadError",
    "TrialLogError",
    "UnknownTopic",
    "LOG_FORMAT",
    "AttachmentName",
    "MetadataName",
    "decision_differences",
    "plan_messages",
    "Durability",
    "QosProfile",
    "Reliability",
    "LoggedAttachment",
    "LogMessage",
    "ScanProgress",
    "ScanStatus",
    "TopicInfo",
    "TrialLog",
    "RecoverReport",
    "recover",
    "AttachmentSummary",
    "LogInfo",
    "TopicSummary",
    "log_info",
    "Timeline",
    "TimelineEntry",
    "TimelineSource",
    "log_timeline",
    "TOPICS",
    "Frame",
    "LogTopic",
    "TopicSpec",
    "topic_spec",
    "LogCloseReport",
    "LogCompression",
    "TrialLogWriter",
    "WriterSettings",
    "WriterStats",
]
