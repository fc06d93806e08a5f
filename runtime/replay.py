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
from models.stack import DEFAULT_STACK_DIR, load_stack
from runtime.decision import Decision, DecisionPipeline
from runtime.errors import CauteryRuntimeError
from runtime.planner import ConvergenceSettings, PlannerSettings
from runtime.trial.runner import FRAMES_ATTACHMENT
from runtime.trial_log.plan_result import decision_differences
from runtime.trial_log.reader import TrialLog
from runtime.trial_log.topics import LogTopic

__all__ = ["ReplayError", "ReplayReport", "replay_log", "executed_path_task"]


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
        }


def _frames(log: TrialLog) -> dict[str, npt.NDArray[np.float64]]:
    att = log.attachment(FRAMES_ATTACHMENT)
    if att is None:
        raise ReplayError(f"{log.path}: no {FRAMES_ATTACHMENT} attachment (the frames the trial planned with)")
    d = json.loads(att.data)
    return {k: np.asarray(d[k], dtype=np.float64) for k in ("T_base_task", "T_base_camera", "T_flange_tcp")}


def _logged_stack_dir(log: TrialLog) -> Path:
    models = log.metadata("cautery.models") or {}
    if models.get("dir"):
        return Path(models["dir"])
    att = log.attachment("cell_config.yaml")
    if att is not None:
        cfg = yaml.safe_load(att.data) or {}
        stack = (cfg.get("models") or {}).get("stack")
        if stack:
            return Path(stack)
    return DEFAULT_STACK_DIR


def executed_path_task(log: TrialLog, every: int = 10) -> npt.NDArray[np.float64] | None:
    """The measured tip path in the task frame [m], shape (M, 3), from the logged joint states (every n-th)."""
    from hardware.kinematics import RobotKinematics

    frames = _frames(log)
    model = "med7"
    att = log.attachment("cell_config.yaml")
    if att is not None:
        model = ((yaml.safe_load(att.data) or {}).get("robot") or {}).get("model", "med7")
    kin = RobotKinematics(model, frames["T_flange_tcp"])
    T_task_base = np.linalg.inv(frames["T_base_task"])
    pts = []
    for i, lm in enumerate(log.messages([LogTopic.JOINT_STATES.value])):
        if i % every:
            continue
        q = np.asarray(lm.decoded().position, dtype=np.float64)
        if q.shape == (7,):
            p = kin.tcp_position(q)
            pts.append(T_task_base[:3, :3] @ p + T_task_base[:3, 3])
    return np.array(pts) if pts else None


def _summary(status: str, chosen: int, k: int | None, rollouts: npt.NDArray[np.float32]) -> dict[str, Any]:
    end = None if k is None else [float(v) for v in rollouts[chosen, k]]
    return {"status": status, "chosen_index": int(chosen), "truncation_index": k, "end_point_task": end}


def replay_log(path: str | Path, models: str | Path | None = None, plan_id: str | None = None) -> ReplayReport:
    """Replay the first (or ``plan_id``) plan of the log at ``path``; see the module docstring."""
    log = TrialLog.open(path)
    inputs = log.planner_inputs(plan_id)
    logged = next((d for d in log.decisions() if d.plan_id == inputs.plan_id), None)
    if logged is None:
        raise ReplayError(f"{path}: plan {inputs.plan_id!r} has no logged decision")
    if inputs.depth_frame is None:
        raise ReplayError(f"{path}: the depth frame of plan {inputs.plan_id!r} is not in the log")
    frames = _frames(log)
    T_task_camera = np.linalg.inv(frames["T_base_task"]) @ frames["T_base_camera"]
    stack_dir = Path(models) if models is not None else _logged_stack_dir(log)
    try:
        stack = load_stack(stack_dir)
    except ModelError as e:
        raise ReplayError(f"model stack {stack_dir} refused: {e}") from e
    logged_hashes = {k: v for k, v in dict(inputs.model_hashes).items() if k != "dir"}
    same_stack = dict(stack.hashes) == logged_hashes
    conv = (inputs.settings or {}).get("convergence") or {}
    settings = PlannerSettings(
        rollouts=int(logged.rollouts.shape[0]),
        horizon=int(logged.rollouts.shape[1]) - 1,
        convergence=ConvergenceSettings(**conv) if conv else ConvergenceSettings(),
    )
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
    )
