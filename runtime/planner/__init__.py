"""The decision half of a trial: rollouts from the policy, learned-return argmax, convergence, OOD gate.

``plot_plan`` (matplotlib) is imported lazily, on first use, so importing the planner stays light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from runtime.planner.convergence import (
    ConvergenceResult,
    ConvergenceSettings,
    ConvergenceStatus,
    find_convergence,
    running_mean_std_deltas,
)
from runtime.planner.errors import (
    InvalidPlannerInput,
    InvalidPlannerSettings,
    PlannerError,
    PlannerModelError,
    RewriteParityError,
)
from runtime.planner.gate import GateResult, evaluate_gate
from runtime.planner.ort_fast_path import OrtFastPath
from runtime.planner.planner import Planner, PlanResult, PlanStatus, PlanTimings
from runtime.planner.rollouts import (
    RolloutScores,
    choose_rollout,
    draw_noise,
    sample_rollouts,
    score_rollouts,
)
from runtime.planner.settings import GateMode, PlannerSettings, SeedPolicy

if TYPE_CHECKING:
    from runtime.planner.plot import plot_plan

__all__ = [
    "ConvergenceResult",
    "ConvergenceSettings",
    "ConvergenceStatus",
    "find_convergence",
    "running_mean_std_deltas",
    "InvalidPlannerInput",
    "InvalidPlannerSettings",
    "PlannerError",
    "PlannerModelError",
    "RewriteParityError",
    "GateResult",
    "evaluate_gate",
    "OrtFastPath",
    "Planner",
    "PlanResult",
    "PlanStatus",
    "PlanTimings",
    "RolloutScores",
    "choose_rollout",
    "draw_noise",
    "sample_rollouts",
    "score_rollouts",
    "GateMode",
    "PlannerSettings",
    "SeedPolicy",
    "plot_plan",
]


def __getattr__(name: str) -> Any:
    if name == "plot_plan":
        from runtime.planner.plot import plot_plan

        return plot_plan
    raise AttributeError(f"module 'runtime.planner' has no attribute {name!r}")
