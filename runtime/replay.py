"""Offline replay of a trial log: re-run perception and planning from the logged inputs.

With the logged stack (the default), the logged depth frame, the logged frames (``frames.json``, exact float64)
and the logged seed, :class:`~runtime.decision.DecisionPipeline` must reproduce the logged decision bit for bit:
the 256-point cloud, every rollout, every reward and return, the chosen index and the truncation. Any
difference is reported (where, and by how much). With another stack (``models=``) the replay shows what that
stack would have chosen from the same inputs.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from models.errors import ModelError
from models.stack import DEFAULT_STACK_DIR, MANIFEST_HASH_KEY, load_stack
from runtime.cell_config import parse_config_yaml
from runtime.decision import Decision, DecisionPipeline
from runtime.errors import CauteryRuntimeError
from runtime.executor.errors import ExecutorError
from runtime.executor.frames import check_transform
from runtime.planner import ConvergenceSettings, PlannerSettings
from runtime.trial.runner import FRAMES_ATTACHMENT
from runtime.trial_log.metadata import MetadataName
from runtime.trial_log.plan_result import decision_differences
from runtime.trial_log.reader import TrialLog, damage_summary, skipped_records
from runtime.trial_log.topics import LogTopic

__all__ = ["ReplayError", "ReplayReport", "replay_log", "executed_path_task", "frames_from_json"]


class ReplayError(CauteryRuntimeError):
    """The log lacks what a replay needs (no plan, no depth frame, no frames), or the stack is refused."""


@dataclass(frozen=True)
class ReplayReport:
    """What a replay found.

    Attributes:
        log_path: the log.
        plan_id: the plan replayed.
        stack_dir: the stack used; same_stack: its hashes equal the logged ones.
        reproduced: same stack and no difference at all (cloud and decision, bit for bit).
        cloud_identical: the re-perceived cloud equals the logged one bit for bit.
        differences: where the decision diverges (empty when reproduced).
        logged: the logged decision's summary; replayed: the replay's.
        decision: the replayed decision (for plotting).
        log_damage: what is wrong with the log file itself ("" when it is complete and intact): truncated,
            corrupt records skipped, not closed cleanly — the replay used what could be read.
        notes: what the replay found that is not a difference (e.g. the stack's manifest differs from the logged
            one only in its provenance: the same stack).
    """

    log_path: Path
    plan_id: str
    stack_dir: Path
    same_stack: bool
    reproduced: bool
    cloud_identical: bool
    differences: tuple[str, ...]
    logged: dict[str, Any]
    replayed: dict[str, Any]
    decision: Decision = field(repr=False)
    log_damage: str = ""
    notes: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {
            "log": str(self.log_path),
            "plan_id": self.plan_id,
            "stack": str(self.stack_dir),
            "same_stack": self.same_stack,
            "reproduced": self.reproduced,
            "cloud_identical": self.cloud_identical,
            "differences": list(self.differences),
            "logged": self.logged,
            "replayed": self.replayed,
            "log_damage": self.log_damage,
            "notes": list(self.notes),
        }


_FRAME_KEYS = ("T_base_task", "T_base_camera", "T_flange_tcp")


def frames_from_json(data: bytes, source: str = FRAMES_ATTACHMENT) -> dict[str, npt.NDArray[np.float64]]:
    """Decode a ``frames.json`` attachment: ``{name: rigid transform [m], shape (4, 4), float64}``.

    Raises:
        ReplayError: not UTF-8 JSON, not an object, a transform missing, or one that is not a finite rigid
            transform (the message names the key and what was found).
    """
    try:
        d = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ReplayError(f"{source}: not JSON: {e}") from e
    if not isinstance(d, dict):
        raise ReplayError(f"{source}: expected a JSON object with {list(_FRAME_KEYS)}, found {type(d).__name__}")
    out: dict[str, npt.NDArray[np.float64]] = {}
    for k in _FRAME_KEYS:
        if k not in d:
            raise ReplayError(f"{source}: no {k!r}; it holds {sorted(map(str, d))}, needs {list(_FRAME_KEYS)}")
        try:
            out[k] = check_transform(d[k], k)
        except (ExecutorError, TypeError, ValueError) as e:
            raise ReplayError(f"{source}: {k} is not a rigid transform (4 x 4, finite, [m]): {e}") from e
    return out


def _frames(log: TrialLog) -> dict[str, npt.NDArray[np.float64]]:
    att = log.attachment(FRAMES_ATTACHMENT)
    if att is None:
        raise ReplayError(f"{log.path}: no {FRAMES_ATTACHMENT} attachment (the frames the trial planned with)")
    if att.recorded_sha256 is not None and not att.verified:
        raise ReplayError(
            f"{log.path}: {FRAMES_ATTACHMENT} has sha256 {att.sha256}, the writer recorded {att.recorded_sha256}"
        )
    return frames_from_json(att.data, f"{log.path}: {FRAMES_ATTACHMENT}")


def _cell_config(log: TrialLog) -> dict[str, Any]:
    """The logged cell config (``cell_config.yaml``) as a mapping; empty when absent."""
    att = log.attachment("cell_config.yaml")
    if att is None:
        return {}
    try:
        cfg = parse_config_yaml(att.data)  # as the cell file was read
    except yaml.YAMLError as e:
        raise ReplayError(f"{log.path}: cell_config.yaml is not valid YAML: {e}") from e
    if cfg is None:
        return {}
    if not isinstance(cfg, dict):
        raise ReplayError(f"{log.path}: cell_config.yaml is a {type(cfg).__name__}, expected a mapping")
    return cfg


def _section(cfg: dict[str, Any], name: str) -> dict[str, Any]:
    v = cfg.get(name)
    return v if isinstance(v, dict) else {}


def _logged_stack_dir(log: TrialLog) -> Path:
    models = log.metadata(MetadataName.MODELS.value) or {}
    if models.get("dir"):
        return Path(models["dir"])
    stack = _section(_cell_config(log), "models").get("stack")
    if isinstance(stack, str) and stack:
        return Path(stack)
    return DEFAULT_STACK_DIR


def executed_path_task(log: TrialLog, every: int = 10) -> npt.NDArray[np.float64] | None:
    """The measured tip path in the task frame [m], shape (M, 3), from the logged joint states (every n-th).

    Raises:
        ReplayError: the frames or the cell config of the log are unusable, or its robot model is unknown.
        LogReadError: a joint state does not decode.
    """
    from hardware.errors import HardwareError
    from hardware.kinematics import RobotKinematics

    if every < 1:
        raise ReplayError(f"every must be >= 1, got {every}")
    frames = _frames(log)
    model = _section(_cell_config(log), "robot").get("model", "med7")
    try:
        kin = RobotKinematics(str(model), frames["T_flange_tcp"])
    except (HardwareError, ValueError) as e:
        raise ReplayError(f"{log.path}: cannot build the kinematics of robot {model!r}: {e}") from e
    T_task_base = np.linalg.inv(frames["T_base_task"])
    pts = []
    for i, lm in enumerate(log.messages([LogTopic.JOINT_STATES.value])):
        if i % every:
            continue
        q = np.asarray(lm.decoded().position, dtype=np.float64)
        if q.shape == (7,) and np.all(np.isfinite(q)):
            p = kin.tcp_position(q)
            pts.append(T_task_base[:3, :3] @ p + T_task_base[:3, 3])
    return np.array(pts) if pts else None


def _summary(status: str, chosen: int, k: int | None, rollouts: npt.NDArray[np.float32]) -> dict[str, Any]:
    """The decision in brief; ``chosen_used`` False: the planner's best rollout, not used (the plan refused)."""
    end = None if k is None else [float(v) for v in rollouts[chosen, k]]
    return {
        "status": status,
        "chosen_index": int(chosen),
        "chosen_used": status == "planned",
        "truncation_index": k,
        "end_point_task": end,
    }


def replay_log(path: str | Path, models: str | Path | None = None, plan_id: str | None = None) -> ReplayReport:
    """Replay the first (or ``plan_id``) plan of the log at ``path``; see the module docstring."""
    log = TrialLog.open(path)
    inputs = log.planner_inputs(plan_id)
    logged = next((d for d in log.decisions() if d.plan_id == inputs.plan_id), None)
    if logged is None:
        raise ReplayError(f"{path}: plan {inputs.plan_id!r} has no logged decision")
    if inputs.depth_frame is None:
        lost = skipped_records(log.damaged) or log.truncated or log.recovered_loss
        damage = damage_summary(log.damaged, log.orphaned, log.unread) or log.recovered_loss or "truncated"
        why = (  # a damaged file: the frame is most likely what it lost, not something the trial never logged
            f" — the file is damaged ({damage}): the frame was most likely in what it lost (`cautery log info` "
            "names it)"
            if lost
            else ""
        )
        raise ReplayError(f"{path}: the depth frame of plan {inputs.plan_id!r} is not in the log{why}")
    frames = _frames(log)
    T_task_camera = np.linalg.inv(frames["T_base_task"]) @ frames["T_base_camera"]
    stack_dir = Path(models) if models is not None else _logged_stack_dir(log)
    # the plan's summary; without one (a trial killed after planning) the stack its preflight loaded
    hashes_logged = inputs.model_hashes or log.metadata(MetadataName.MODELS.value) or {}
    try:
        stack = load_stack(stack_dir)
    except ModelError as e:
        hint = ""
        if models is None:  # the logged folder: moved or deleted since the trial; any copy of that stack replays
            files = ", ".join(f"{k} {v[:12]}…" for k, v in sorted(hashes_logged.items()) if k != "dir")
            hint = f" — the log names that folder; give a copy of the stack it planned with: --models DIR ({files})"
        raise ReplayError(f"model stack {stack_dir} refused: {e}{hint}") from e
    logged_hashes = {k: v for k, v in hashes_logged.items() if k != "dir"}
    same_stack = dict(stack.hashes) == logged_hashes
    notes: list[str] = []
    if not same_stack and _only_provenance_differs(stack, logged_hashes, inputs.model_manifest):
        same_stack = True
        notes.append(
            "stack: the same graphs and contract as the logged stack; its manifest's provenance differs (e.g. "
            "metrics recorded since by `cautery models eval --record`)"
        )
    if not logged_hashes and models is None:  # the plan's summary and the preflight record both lost
        raise ReplayError(
            f"{path}: the log records no hashes of the stack plan {inputs.plan_id!r} was made with (the plan's "
            "summary and the preflight's models record are missing: a damaged or cut file), so no stack can be "
            f"checked against it — replay with a stack on purpose, as another stack: --models DIR (the logged "
            f"folder: {stack_dir})"
        )
    if not same_stack and models is None:  # the logged folder, changed since the trial: not a reproduction
        now = dict(stack.hashes)
        changed = sorted(k for k in set(logged_hashes) | set(now) if logged_hashes.get(k) != now.get(k))
        files = ", ".join(f"{k} {v[:12]}…" for k, v in sorted(logged_hashes.items()))
        raise ReplayError(
            f"the model stack in the logged folder {stack_dir} is not the one plan {inputs.plan_id!r} was made with "
            f"({', '.join(changed)} changed since): replaying with it would not check the logged decision — give a "
            f"copy of the stack it planned with: --models DIR ({files}), or this folder on purpose: --models "
            f"{stack_dir} (compared as another stack)"
        )
    logged_settings = inputs.settings or {}
    conv = logged_settings.get("convergence") or {}
    try:
        if not isinstance(conv, dict):
            raise TypeError(f"expected an object, found {type(conv).__name__}")
        n: Any
        t: Any
        if same_stack:  # the logged plan's own size
            n, t = int(logged.rollouts.shape[0]), int(logged.rollouts.shape[1]) - 1
        else:  # what that stack would have done: the trial's own N and T where it set them, else its manifest's
            n, t = logged_settings.get("rollouts"), logged_settings.get("horizon")
        settings = PlannerSettings(
            rollouts=n,
            horizon=t,
            convergence=ConvergenceSettings(**conv) if conv else ConvergenceSettings(),
        )
    except (TypeError, ValueError, CauteryRuntimeError) as e:
        raise ReplayError(f"{path}: the logged planner settings of plan {inputs.plan_id!r} are unusable: {e}") from e
    pipeline = DecisionPipeline(stack, T_task_camera, settings)
    seed = int(inputs.seed if inputs.seed is not None else logged.seed)
    decision = pipeline.decide(inputs.depth_frame, seed=seed)
    diffs: list[str] = []
    cloud_identical = False
    if decision.cloud is None:
        diffs.append(f"perception refused on the logged frame: {decision.refusal}")
    elif inputs.cloud is not None:
        a, b = np.asarray(inputs.cloud, dtype=np.float32), decision.cloud.points
        cloud_identical = a.shape == b.shape and a.tobytes() == b.tobytes()
        if not cloud_identical:
            err = float(np.max(np.abs(a - b))) if a.shape == b.shape else float("nan")
            diffs.append(f"cloud: differs from the logged one (max |Δ| {err:.3g} m, shapes {a.shape} vs {b.shape})")
    if decision.plan is not None:
        diffs += decision_differences(logged, decision.plan)
    if not same_stack:
        diffs.insert(0, f"stack: hashes differ from the logged stack ({stack_dir})")
    replayed = (
        _summary(
            decision.plan.status.value,
            decision.plan.chosen_index,
            decision.plan.truncation_index,
            decision.plan.rollouts,
        )
        if decision.plan is not None
        else {"status": decision.status.value, "refusal": decision.refusal}
    )
    return ReplayReport(
        log_path=Path(path),
        plan_id=inputs.plan_id,
        stack_dir=stack_dir,
        same_stack=same_stack,
        reproduced=same_stack and not diffs,
        cloud_identical=cloud_identical,
        differences=tuple(diffs),
        logged=_summary(logged.status, logged.chosen, logged.truncation_index, logged.rollouts),
        replayed=replayed,
        decision=decision,
        log_damage=_log_damage(log),
        notes=tuple(notes),
    )


def _only_provenance_differs(stack: Any, logged_hashes: dict[str, Any], logged_manifest: Any) -> bool:
    """True when ``stack`` is the logged stack but for its manifest's provenance: every model file's sha256 as
    logged, and the logged manifest (the log's ``model_manifest.json``) equal to the stack's in everything but
    ``provenance`` (the record of how it was made, which plans never read). False when the log has no manifest
    or it does not parse."""
    from models.errors import ModelError
    from models.manifest import manifest_from_json

    logged_files = {k: v for k, v in logged_hashes.items() if k != MANIFEST_HASH_KEY}
    if logged_manifest is None or stack.manifest.hashes() != logged_files:  # the model files' sha256
        return False
    try:
        theirs = manifest_from_json(logged_manifest.data, source="the log's model_manifest.json")
    except ModelError:
        return False
    ours = stack.manifest
    return bool(
        theirs.files == ours.files
        and theirs.spec().model_dump(exclude={"provenance"}) == ours.spec().model_dump(exclude={"provenance"})
    )


def _log_damage(log: TrialLog) -> str:
    """What is wrong with the log file itself, "" when nothing is."""
    parts = []
    if log.truncated:
        parts.append(f"TRUNCATED ({log.status.reason})")
    if damage := damage_summary(log.damaged, log.orphaned, log.unread):
        parts.append(f"DAMAGED: {damage}")
    if log.recovered_loss:
        parts.append(f"RECOVERED: {log.recovered_loss}")
    if not log.closed_cleanly and not log.truncated:
        parts.append("not closed cleanly (no trial end record)")
    return "; ".join(parts)
