"""A planner result ↔ the log: the messages that log one plan, and where a re-run plan differs from them.

Works on any object shaped like :class:`runtime.planner.PlanResult` (``status``, ``rollouts``,
``step_rewards``, ``returns``, ``chosen_index``, ``convergence`` with ``index``/``mean_deltas``/
``std_deltas``, ``gate`` with ``score``/``threshold``/``accepted``/``mode``/``refuses``, ``seed``,
``model_hashes``, ``timings.total``, ``settings``, ``waypoints``, ``truncation_index``,
``predicted_return``); it reads attributes only, so the log does not depend on the planner's internals.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from runtime.trial_log.builders import gate_msg, path_msg, plan_summary_msg, rollouts_msg
from runtime.trial_log.decision import LoggedDecision
from runtime.trial_log.topics import LogTopic

__all__ = ["plan_messages", "decision_differences"]


def _value(v: Any) -> Any:
    return getattr(v, "value", v)


def plan_messages(
    result: Any,
    *,
    t: float,
    plan_id: str,
    input_stamp: float,
    distance_from_tool: float | None = None,
) -> list[tuple[LogTopic, Any]]:
    """The ``(topic, message)`` pairs that log one plan: rollouts, gate, summary, and the path when planned.

    Args:
        result: the planner's result.
        t: time of the plan [s] (stamps all four messages; the path is matched to the plan by it).
        plan_id: links the messages.
        input_stamp: timestamp [s] of the depth frame / cloud the plan was made from.
        distance_from_tool: tool tip to the end point [m], if known.
    """
    conv = result.convergence
    k = result.truncation_index
    out: list[tuple[LogTopic, Any]] = [
        (
            LogTopic.ROLLOUTS,
            rollouts_msg(
                t,
                plan_id,
                int(result.seed),
                result.rollouts,
                result.returns,
                int(result.chosen_index),
                k,
                conv.mean_deltas,
                conv.std_deltas,
                _value(result.status),
                step_rewards=result.step_rewards,
            ),
        ),
        (
            LogTopic.GATE,
            gate_msg(
                t,
                plan_id,
                float(result.gate.score),
                float(result.gate.threshold),
                bool(result.gate.accepted),
                _value(result.gate.mode),
                bool(result.gate.refuses),
            ),
        ),
        (
            LogTopic.PLAN_SUMMARY,
            plan_summary_msg(
                t,
                plan_id,
                _value(result.status),
                int(result.seed),
                int(result.rollouts.shape[0]),
                int(result.rollouts.shape[1] - 1),
                int(result.chosen_index),
                k,
                float(result.predicted_return),
                None if result.waypoints is None else result.waypoints[-1],
                input_stamp,
                dict(result.model_hashes),
                result.settings,
                float(result.timings.total),
                distance_from_tool,
            ),
        ),
    ]
    if result.waypoints is not None:
        out.append((LogTopic.PLAN, path_msg(result.waypoints, t)))
    return out


def _array_diff(name: str, logged: Any, fresh: Any) -> str | None:
    a, b = np.ascontiguousarray(logged), np.ascontiguousarray(fresh)
    if a.shape != b.shape:
        return f"{name}: shape {a.shape} logged, {b.shape} now"
    if a.dtype != b.dtype:
        return f"{name}: dtype {a.dtype} logged, {b.dtype} now"
    if a.size == 0:
        return None
    bits = f"u{a.itemsize}"
    neq = np.flatnonzero(a.view(bits).ravel() != b.view(bits).ravel())
    if neq.size == 0:
        return None
    first = tuple(int(i) for i in np.unravel_index(int(neq[0]), a.shape))
    return (
        f"{name}: {neq.size} of {a.size} values differ bit-wise, first at {first}: "
        f"{a[first]!r} logged, {b[first]!r} now"
    )


def decision_differences(logged: LoggedDecision, result: Any) -> list[str]:
    """Where ``result`` (a plan re-run from the logged inputs) differs from the logged decision, bit for bit.

    Returns an empty list when the decision is reproduced exactly: status, seed, chosen index, truncation,
    rollouts (float32), step rewards, returns and deltas (float64), compared by their bytes.
    """
    diffs: list[str] = []
    scalars: tuple[tuple[str, object, object], ...] = (
        ("status", logged.status, _value(result.status)),
        ("seed", logged.seed, int(result.seed)),
        ("chosen", logged.chosen, int(result.chosen_index)),
        ("truncation_index", logged.truncation_index, result.truncation_index),
    )
    for name, a, b in scalars:
        if a != b:
            diffs.append(f"{name}: {a!r} logged, {b!r} now")
    pairs: list[tuple[str, Any, Any]] = [
        ("rollouts", logged.rollouts, result.rollouts),
        ("returns", logged.returns, result.returns),
        ("mean_deltas", logged.mean_deltas, result.convergence.mean_deltas),
        ("std_deltas", logged.std_deltas, result.convergence.std_deltas),
    ]
    if logged.step_rewards is not None:
        pairs.append(("step_rewards", logged.step_rewards, result.step_rewards))
    for name, a, b in pairs:
        d = _array_diff(name, a, b)
        if d is not None:
            diffs.append(d)
    return diffs
