"""Capture → decision: one depth frame in, a plan (or a typed refusal) out.

This is the single code path from a depth frame to the chosen, truncated trajectory. ``cautery plan``,
``cautery trial`` and ``cautery replay`` all call :meth:`DecisionPipeline.decide`, so a replay that feeds the
logged frame, the logged ``T_task_camera`` and the logged seed to the same stack reproduces the decision bit
for bit.

Perception settings come from the stack's manifest (the clouds are processed exactly as in training).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from hardware.camera import DepthFrame
from models.stack import ModelStack
from runtime.perception import PerceivedCloud, Perception, PerceptionError, PerceptionSettings
from runtime.perception.manifest_bridge import perception_settings_from_manifest
from runtime.planner import Planner, PlannerSettings, PlanResult, PlanStatus

if TYPE_CHECKING:
    from runtime.cell_config import ModelStackConfig

__all__ = ["DecisionStatus", "Decision", "DecisionPipeline", "planner_settings"]


def planner_settings(models: ModelStackConfig) -> PlannerSettings:
    """The planner settings a cell asks for: its ``models.rollouts`` and ``models.horizon`` (None: the stack's
    manifest's, paper 200 × 30); everything else at the planner's defaults (the gate on). ``cautery plan`` and
    ``cautery trial`` both build their pipeline with this, so a cell's N and T are never silently ignored."""
    return PlannerSettings(rollouts=models.rollouts, horizon=models.horizon)


class DecisionStatus(str, Enum):
    """Outcome of one decision. Only PLANNED carries waypoints; every other status means: no motion."""

    PLANNED = "planned"
    PERCEPTION_REFUSED = "perception_refused"
    OOD_REFUSED = "ood_refused"
    NO_CONVERGENCE = "no_convergence"


@dataclass(frozen=True)
class Decision:
    """A decision and everything it was made from.

    Attributes:
        status: see :class:`DecisionStatus`.
        seed: the planner's seed.
        cloud: the perceived cloud (256 points, task frame), None when perception refused.
        plan: the planner's result, None when perception refused.
        refusal: the human-readable reason when status is not PLANNED ("" otherwise).
        perception_s, planning_s: wall times [s].
    """

    status: DecisionStatus
    seed: int
    cloud: PerceivedCloud | None
    plan: PlanResult | None
    refusal: str
    perception_s: float
    planning_s: float

    @property
    def waypoints(self) -> npt.NDArray[np.float64] | None:
        """Waypoints 0..k in the task frame [m], shape (k+1, 3); None unless PLANNED."""
        return None if self.status is not DecisionStatus.PLANNED or self.plan is None else self.plan.waypoints

    @property
    def attachment(self) -> npt.NDArray[np.float64] | None:
        """The estimated attachment point (waypoint k) [m], task frame, shape (3,); None unless PLANNED."""
        w = self.waypoints
        return None if w is None else w[-1].copy()


_PLAN_STATUS = {
    PlanStatus.PLANNED: DecisionStatus.PLANNED,
    PlanStatus.OOD_REFUSED: DecisionStatus.OOD_REFUSED,
    PlanStatus.NO_CONVERGENCE: DecisionStatus.NO_CONVERGENCE,
}


class DecisionPipeline:
    """Perception with the stack's settings, then the planner.

    Args:
        stack: a verified model stack.
        T_task_camera: the camera in the task frame [m], shape (4, 4) (from calibration).
        settings: planner settings (manifest defaults when None).
    """

    def __init__(
        self, stack: ModelStack, T_task_camera: npt.ArrayLike, settings: PlannerSettings | None = None
    ) -> None:
        self.stack = stack
        self.perception_settings: PerceptionSettings = perception_settings_from_manifest(stack.manifest.perception)
        self.T_task_camera = np.array(T_task_camera, dtype=np.float64)
        self.perception = Perception(self.perception_settings, self.T_task_camera)
        self.planner = Planner(stack, settings)

    def decide(self, frame: DepthFrame, seed: int) -> Decision:
        """Perceive ``frame`` and plan with ``seed``. Refusals (perception, the out-of-distribution gate, no
        convergence) are results, never exceptions; a bad ``seed`` raises ``InvalidPlannerInput`` before
        anything runs, and a failing network ``PlannerModelError``."""
        seed = self.planner.resolve_seed(seed)  # checked first: every decision, refused or not, has its seed
        t0 = time.perf_counter()
        try:
            cloud = self.perception.perceive(frame)
        except PerceptionError as e:
            return Decision(
                DecisionStatus.PERCEPTION_REFUSED,
                seed,
                None,
                None,
                f"perception refused: {e}",
                time.perf_counter() - t0,
                0.0,
            )
        t1 = time.perf_counter()
        plan = self.planner.plan(cloud.points, seed=seed)
        t2 = time.perf_counter()
        status = _PLAN_STATUS[plan.status]
        refusal = ""
        if status is DecisionStatus.OOD_REFUSED:
            refusal = (
                f"out of distribution: reconstruction error {plan.gate.score:.3g} m² above the stack's "
                f"threshold {plan.gate.threshold:.3g} m² — the scene does not look like the training scenes"
            )
        elif status is DecisionStatus.NO_CONVERGENCE:
            c = plan.settings.convergence
            guard = "" if c.max_step is None else f", last {c.settle_steps} steps <= {c.max_step} m"
            refusal = (
                f"no convergence within {plan.horizon} steps (thresholds: mean {c.mean_threshold} m, "
                f"std {c.std_threshold} m{guard})"
            )
        return Decision(status, seed, cloud, plan, refusal, t1 - t0, t2 - t1)
