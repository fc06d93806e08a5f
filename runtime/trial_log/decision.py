"""A logged plan read back exactly: its decision (replay compares) and its inputs (replay re-runs them).

The messages of one plan share a ``plan_id``: ``/planner/rollouts`` (``Rollouts``), ``/planner/gate``
(``GateResult``), ``/planner/summary`` (``PlanSummary``); ``/planner/plan`` (``nav_msgs/Path``, no id) is
matched by its header stamp, equal to the rollouts' stamp. The inputs are the cloud (``/perception/cloud``)
and the depth frame (``/camera/depth/image_raw`` + ``camera_info`` + ``frame_info``) whose header stamp is the
summary's ``input_stamp``; without a summary (or a match) the last ones logged before the rollouts are used
(:attr:`PlannerInputs.matched_by` says which). Calibration, cell config and model manifest are the log's
attachments of the conventional names (:class:`~runtime.trial_log.metadata.AttachmentName`).

Convention for the trial state machine: stamp the depth frame's messages, the cloud and the plan's
``input_stamp`` with the frame's timestamp, and the rollouts, gate, summary and path with the plan's time.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt

from hardware.camera import DepthFrame
from runtime.trial_log.builders import (
    depth_frame_from_msgs,
    points_from_pointcloud,
    positions_from_path,
    stamp_ns,
)
from runtime.trial_log.errors import LogReadError
from runtime.trial_log.metadata import AttachmentName
from runtime.trial_log.reader import LoggedAttachment, TrialLog
from runtime.trial_log.topics import LogTopic

__all__ = [
    "LoggedGate",
    "LoggedPlanSummary",
    "LoggedDecision",
    "InputMatch",
    "PlannerInputs",
    "decisions",
    "planner_inputs",
]

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]


def _ro(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class LoggedGate:
    """The gate's logged verdict: Chamfer ``score`` and ``threshold`` [m²], verdict, mode, refusal."""

    plan_id: str
    score: float
    threshold: float
    accepted: bool
    mode: str
    refuses: bool


@dataclass(frozen=True)
class LoggedPlanSummary:
    """The logged ``PlanSummary``.

    Attributes:
        end_point: position k [m], shape (3,), task frame; None when not planned.
        distance_from_tool: [m], None when unknown.
        input_stamp_ns: header stamp [ns] of the cloud / depth frame planned on.
        model_hashes: ``{role: sha256}``.
        settings: the planner settings (parsed JSON).
        planning_time: [s].
    """

    plan_id: str
    status: str
    seed: int
    n_rollouts: int
    horizon: int
    chosen: int
    truncation_index: int | None
    predicted_return: float
    end_point: F64 | None
    distance_from_tool: float | None
    input_stamp_ns: int
    model_hashes: Mapping[str, str]
    settings: Mapping[str, Any]
    planning_time: float


@dataclass(frozen=True, eq=False)
class LoggedDecision:
    """One plan's decision, bit for bit as the planner made it.

    Attributes:
        plan_id: the plan.
        stamp_ns: the plan's header stamp [ns]; log_time_ns: when it was logged [ns].
        status: the planner's outcome.
        seed: the noise seed.
        rollouts: positions [m], shape (N, T + 1, 3) float32, task frame, read-only.
        step_rewards: shape (N, T + 1) float32, or None when not logged.
        returns: shape (N,) float64.
        chosen: index of the chosen rollout.
        truncation_index: k, or None when nothing was to be executed.
        mean_deltas, std_deltas: convergence curves of the chosen rollout [m], shape (T,).
        gate: the gate's verdict (None when not logged).
        summary: the plan summary (None when not logged).
        plan_path: the logged ``/planner/plan`` waypoints [m], shape (k + 1, 3), or None.
    """

    plan_id: str
    stamp_ns: int
    log_time_ns: int
    status: str
    seed: int
    rollouts: F32 = field(repr=False)
    step_rewards: F32 | None = field(repr=False)
    returns: F64 = field(repr=False)
    chosen: int
    truncation_index: int | None
    mean_deltas: F64 = field(repr=False)
    std_deltas: F64 = field(repr=False)
    gate: LoggedGate | None = None
    summary: LoggedPlanSummary | None = None
    plan_path: F64 | None = field(default=None, repr=False)

    @property
    def n_rollouts(self) -> int:
        return int(self.rollouts.shape[0])

    @property
    def horizon(self) -> int:
        return int(self.rollouts.shape[1] - 1)

    @property
    def chosen_trajectory(self) -> F32:
        """``rollouts[chosen]``, shape (T + 1, 3) float32 [m]."""
        return np.asarray(self.rollouts[self.chosen], dtype=np.float32)

    @property
    def waypoints(self) -> F64 | None:
        """Positions 0..k of the chosen rollout [m], shape (k + 1, 3) float64, or None."""
        if self.truncation_index is None:
            return None
        return self.rollouts[self.chosen, : self.truncation_index + 1].astype(np.float64)


class InputMatch(str, Enum):
    """How a plan's inputs were found."""

    INPUT_STAMP = "input_stamp"
    """header stamp equal to the summary's ``input_stamp`` (exact)."""
    LATEST_BEFORE = "latest_before"
    """no summary or no exact match: the last logged before the plan's rollouts."""
    NONE = "none"
    """not logged."""


@dataclass(frozen=True, eq=False)
class PlannerInputs:
    """What one plan was made from.

    Attributes:
        plan_id: the plan.
        seed: its seed; model_hashes: ``{role: sha256}``; settings: the planner settings (parsed JSON) —
            empty when the plan has no summary.
        cloud: the planner's input, shape (256, 3) float32 [m], task frame, sampling order (None: not logged).
        cloud_raw: the crop before sampling, shape (M, 3) float32 [m] (None: not logged).
        depth_frame: the exact depth frame (None: not logged).
        input_stamp_ns: the header stamp [ns] the inputs were matched on (None: no match).
        matched_by: how the cloud (or, without a cloud, the depth frame) was matched.
        calibration, cell_config, model_manifest: the attachments (None when absent).
    """

    plan_id: str
    seed: int | None
    model_hashes: Mapping[str, str]
    settings: Mapping[str, Any]
    cloud: F32 | None = field(repr=False)
    cloud_raw: F32 | None = field(repr=False)
    depth_frame: DepthFrame | None = field(repr=False)
    input_stamp_ns: int | None
    matched_by: InputMatch
    calibration: LoggedAttachment | None = field(repr=False)
    cell_config: LoggedAttachment | None = field(repr=False)
    model_manifest: LoggedAttachment | None = field(repr=False)


def _summary(m: Any, source: str) -> LoggedPlanSummary:
    """A ``PlanSummary`` message of the log ``source`` (its path, named by the errors) as a summary.

    Raises:
        LogReadError: settings that are not a JSON object, model roles and hashes of different lengths.
    """
    where = f"{LogTopic.PLAN_SUMMARY.value}: plan {m.plan_id!r}"
    try:
        settings = json.loads(m.settings_json) if m.settings_json else {}
    except json.JSONDecodeError as e:
        raise LogReadError(source, f"{where}: settings_json is not JSON: {e}") from e
    if len(m.model_roles) != len(m.model_sha256):
        raise LogReadError(source, f"{where}: {len(m.model_roles)} model roles but {len(m.model_sha256)} hashes")
    if not isinstance(settings, dict):
        raise LogReadError(source, f"{where}: settings_json is a {type(settings).__name__}, not an object")
    ep = m.end_point
    return LoggedPlanSummary(
        plan_id=str(m.plan_id),
        status=str(m.status),
        seed=int(m.seed),
        n_rollouts=int(m.n_rollouts),
        horizon=int(m.horizon),
        chosen=int(m.chosen),
        truncation_index=None if int(m.truncation_index) < 0 else int(m.truncation_index),
        predicted_return=float(m.predicted_return),
        end_point=_ro(np.array([ep.x, ep.y, ep.z], dtype=np.float64)) if m.has_end_point else None,
        distance_from_tool=None if np.isnan(m.distance_from_tool) else float(m.distance_from_tool),
        input_stamp_ns=stamp_ns(m.input_stamp),
        model_hashes=MappingProxyType(dict(zip(m.model_roles, m.model_sha256, strict=True))),
        settings=MappingProxyType(settings),
        planning_time=float(m.planning_time),
    )


def _rollouts(m: Any, source: str) -> dict[str, Any]:
    """The arrays of a ``Rollouts`` message of the log ``source`` (its path, named by the errors), checked
    against the invariants :func:`rollouts_msg` enforces.

    Raises:
        LogReadError: sizes that do not fit N and T + 1 (N >= 1, T + 1 >= 2), a chosen index outside [0, N),
            a truncation index outside {-1} ∪ [1, T].
    """
    pid = str(m.plan_id)
    where = f"{LogTopic.ROLLOUTS.value}: plan {pid!r}"
    n, p = int(m.n_rollouts), int(m.n_points)
    if n < 1 or p < 2:
        raise LogReadError(source, f"{where}: N={n}, T+1={p}; need N >= 1 and T+1 >= 2")
    pos = np.asarray(m.positions, dtype=np.float32)
    if pos.size != n * p * 3:
        raise LogReadError(
            source,
            f"{where}: {pos.size} positions for N={n}, T+1={p} (need {n * p * 3})",
        )
    rew = np.asarray(m.step_rewards, dtype=np.float32)
    if rew.size not in (0, n * p):
        raise LogReadError(source, f"{where}: {rew.size} step rewards, need {n * p}")
    ret = np.array(m.returns, dtype=np.float64)
    dm = np.array(m.mean_deltas, dtype=np.float64)
    ds = np.array(m.std_deltas, dtype=np.float64)
    for name, a, need in (("returns", ret, n), ("mean_deltas", dm, p - 1), ("std_deltas", ds, p - 1)):
        if a.shape != (need,):
            raise LogReadError(source, f"{where}: {a.size} {name}, need {need}")
    chosen, k = int(m.chosen), int(m.truncation_index)
    if not 0 <= chosen < n:
        raise LogReadError(source, f"{where}: chosen index {chosen} outside [0, {n})")
    if k != -1 and not 1 <= k <= p - 1:
        raise LogReadError(
            source, f"{where}: truncation index {k} outside [1, {p - 1}] (or -1: none)"
        )
    return {
        "rollouts": _ro(pos.reshape(n, p, 3).copy()),
        "step_rewards": _ro(rew.reshape(n, p).copy()) if rew.size else None,
        "returns": _ro(ret),
        "mean_deltas": _ro(dm),
        "std_deltas": _ro(ds),
    }


_PLANNER_TOPICS = (LogTopic.ROLLOUTS, LogTopic.GATE, LogTopic.PLAN_SUMMARY, LogTopic.PLAN)


def decisions(log: TrialLog) -> list[LoggedDecision]:
    """Every plan logged on ``/planner/rollouts``, in order, with its gate, summary and path."""
    rollouts: list[tuple[int, Any]] = []
    gates: dict[str, LoggedGate] = {}
    summaries: dict[str, LoggedPlanSummary] = {}
    paths: dict[int, F64] = {}
    for lm in log.messages([t.value for t in _PLANNER_TOPICS]):
        m = lm.msg
        if lm.topic == LogTopic.ROLLOUTS.value:
            rollouts.append((lm.log_time_ns, m))
        elif lm.topic == LogTopic.GATE.value:
            gates[str(m.plan_id)] = LoggedGate(
                str(m.plan_id),
                float(m.score),
                float(m.threshold),
                bool(m.accepted),
                str(m.mode),
                bool(m.refuses),
            )
        elif lm.topic == LogTopic.PLAN_SUMMARY.value:
            summaries[str(m.plan_id)] = _summary(m, str(log.path))
        else:
            paths[stamp_ns(m.header.stamp)] = _ro(positions_from_path(m))
    out = []
    for log_time, m in rollouts:
        pid = str(m.plan_id)
        k = int(m.truncation_index)
        st = stamp_ns(m.header.stamp)
        out.append(
            LoggedDecision(
                plan_id=pid,
                stamp_ns=st,
                log_time_ns=log_time,
                status=str(m.status),
                seed=int(m.seed),
                chosen=int(m.chosen),
                truncation_index=None if k < 0 else k,
                gate=gates.get(pid),
                summary=summaries.get(pid),
                plan_path=paths.get(st),
                **_rollouts(m, str(log.path)),
            )
        )
    return out


_INPUT_TOPICS = (
    LogTopic.CLOUD,
    LogTopic.CLOUD_RAW,
    LogTopic.DEPTH_IMAGE,
    LogTopic.DEPTH_CAMERA_INFO,
    LogTopic.DEPTH_FRAME_INFO,
    LogTopic.ROLLOUTS,
    LogTopic.PLAN_SUMMARY,
)


def planner_inputs(log: TrialLog, plan_id: str | None = None) -> PlannerInputs:
    """The inputs of plan ``plan_id`` (default: the first plan logged).

    Raises:
        LogReadError: the log holds no plan, or none called ``plan_id`` (the message lists the plan ids).
    """
    # per topic: [(log_time, header stamp, message)] in file order, before the plan's rollouts
    seen: dict[str, list[tuple[int, int, Any]]] = {t.value: [] for t in _INPUT_TOPICS}
    target: Any = None
    plan_ids: list[str] = []
    summaries: dict[str, LoggedPlanSummary] = {}
    for lm in log.messages([t.value for t in _INPUT_TOPICS], decode=False):
        if lm.topic == LogTopic.PLAN_SUMMARY.value:
            sm = _summary(lm.decoded(), str(log.path))
            summaries.setdefault(sm.plan_id, sm)
        elif lm.topic == LogTopic.ROLLOUTS.value:
            m = lm.decoded()
            plan_ids.append(str(m.plan_id))
            if target is None and (plan_id is None or str(m.plan_id) == plan_id):
                target = m
        elif target is None:  # a plan's inputs are logged before it
            m = lm.decoded()
            seen[lm.topic].append((lm.log_time_ns, stamp_ns(m.header.stamp), m))
    if target is None:
        if not plan_ids:
            from runtime.trial_log.reader import damage_summary

            lost = log.unread.get(LogTopic.ROLLOUTS.value, 0)
            if lost:  # the summary counts a plan the read lost: the file, not the trial
                why = f"the file's summary counts {lost} plan(s) there, lost in a damaged record: " + damage_summary(
                    log.damaged, log.orphaned
                )
            elif log.damaged or log.orphaned:
                why = (
                    "the trial ended before planning, or the plan was in a damaged record: "
                    + damage_summary(log.damaged, log.orphaned)
                )
            elif (end := log.trial_end) is not None and end.get("outcome"):  # a whole trial's log: it ended first
                how = str(end.get("outcome", "?")).upper()
                state = end.get("last_state")  # (logs before it record only the ending's state)
                reason = end.get("reason")
                why = (
                    f"the trial ended {how}" + (f" in {state}" if state else "") + " before planning"
                    + (f" ({reason})" if reason else "") + ": nothing to replay"
                )
            else:
                why = "the trial ended before planning, or the log was cut before the plan"
            raise LogReadError(
                str(log.path), f"no plan in the log ({LogTopic.ROLLOUTS.value} is empty: {why}; see 'cautery log info')"
            )
        raise LogReadError(str(log.path), f"no plan {plan_id!r} on {LogTopic.ROLLOUTS.value}; plans: {plan_ids}")
    summary = summaries.get(str(target.plan_id))
    stamp: int | None = summary.input_stamp_ns if summary is not None else None

    def pick(topic: LogTopic) -> tuple[Any, InputMatch]:
        rows = seen[topic.value]
        if stamp is not None:
            exact = [m for _, s, m in rows if s == stamp]
            if exact:
                return exact[-1], InputMatch.INPUT_STAMP
        return (rows[-1][2], InputMatch.LATEST_BEFORE) if rows else (None, InputMatch.NONE)

    cloud_msg, matched_by = pick(LogTopic.CLOUD)
    if cloud_msg is not None and stamp is None:
        stamp = stamp_ns(cloud_msg.header.stamp)
    raw_msg, _ = pick(LogTopic.CLOUD_RAW)
    image, how_img = pick(LogTopic.DEPTH_IMAGE)
    depth: DepthFrame | None = None
    if image is not None:
        st_img = stamp_ns(image.header.stamp)
        infos = [m for _, s, m in seen[LogTopic.DEPTH_CAMERA_INFO.value] if s == st_img]
        finfos = [m for _, s, m in seen[LogTopic.DEPTH_FRAME_INFO.value] if s == st_img]
        if infos and finfos:
            depth = depth_frame_from_msgs(image, infos[-1], finfos[-1])
        if matched_by is InputMatch.NONE:
            matched_by = how_img
    return PlannerInputs(
        plan_id=str(target.plan_id),
        seed=int(target.seed),
        model_hashes=summary.model_hashes if summary is not None else MappingProxyType({}),
        settings=summary.settings if summary is not None else MappingProxyType({}),
        cloud=_ro(points_from_pointcloud(cloud_msg)) if cloud_msg is not None else None,
        cloud_raw=_ro(points_from_pointcloud(raw_msg)) if raw_msg is not None else None,
        depth_frame=depth,
        input_stamp_ns=stamp,
        matched_by=matched_by,
        calibration=log.attachment(AttachmentName.CALIBRATION.value),
        cell_config=log.attachment(AttachmentName.CELL_CONFIG.value),
        model_manifest=log.attachment(AttachmentName.MODEL_MANIFEST.value),
    )
