"""``cautery plan``: capture one depth frame, plan, print the decision (no motion, ever).

Prints the chosen end point (the estimated attachment, task frame), the truncation index, the predicted
return, the out-of-distribution gate's score and threshold, and timings; in the sim cell also the true
attachment and the distance to it. ``--png`` draws the rollouts, the chosen one and the convergence curves.
Exit status: 0 planned, 3 refused (the camera, the model stack, perception, out of distribution, no
convergence), 4 Ctrl-C, 2 bad input.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import typer

from runtime.cli.exit_codes import ExitCode
from runtime.cli.output_paths import check_output_file
from runtime.cli.seed_options import PLAN_SEED_MAX, seed_option, seeded_cell

__all__ = ["plan", "decision_summary"]


def decision_summary(decision: Any, truth_task: np.ndarray | None, capture_s: float) -> dict[str, Any]:
    """A JSON-able summary of a :class:`~runtime.decision.Decision` (plus the sim truth when given)."""
    plan = decision.plan
    out: dict[str, Any] = {
        "status": decision.status.value,
        "refusal": decision.refusal,
        "seed": decision.seed,
        "timings_s": {
            "capture": capture_s,
            "perception": decision.perception_s,
            "planning": decision.planning_s,
            **({f"plan_{k}": v for k, v in vars(plan.timings).items()} if plan is not None else {}),
        },
    }
    if decision.cloud is not None:
        out["cloud_counts"] = {k: int(v) for k, v in vars(decision.cloud.counts).items()}
    if plan is not None:
        out.update(
            rollouts=plan.n_rollouts,
            horizon=plan.horizon,
            chosen_index=int(plan.chosen_index),
            predicted_return=float(plan.predicted_return),
            truncation_index=plan.truncation_index,
            gate={"score": plan.gate.score, "threshold": plan.gate.threshold, "accepted": plan.gate.accepted},
            model_hashes=dict(plan.model_hashes),
        )
    end = decision.attachment
    out["end_point_task"] = None if end is None else [float(v) for v in end]
    if truth_task is not None:
        out["true_attachment_task"] = [float(v) for v in truth_task]
        out["distance_to_truth_m"] = None if end is None else float(np.linalg.norm(end - truth_task))
    return out


def _print_human(s: dict[str, Any]) -> None:
    print(f"decision: {s['status'].upper()}" + (f" — {s['refusal']}" if s["refusal"] else ""))
    if "gate" in s:
        g = s["gate"]
        verdict = "accepted" if g["accepted"] else "REFUSED"
        print(f"  gate (reconstruction Chamfer): {g['score']:.3g} m² vs threshold {g['threshold']:.3g} m² → {verdict}")
        chosen = "chosen" if s["status"] == "planned" else "best (not used: no plan)"
        print(f"  rollouts {s['rollouts']} × {s['horizon']} steps, {chosen} #{s['chosen_index']}, "
              f"predicted return {s['predicted_return']:.4g}")
    if s["end_point_task"] is not None:
        x, y, z = s["end_point_task"]
        print(f"  end point (task frame): ({x:+.4f}, {y:+.4f}, {z:+.4f}) m, truncated at step {s['truncation_index']}")
    if "true_attachment_task" in s:
        x, y, z = s["true_attachment_task"]
        d = s["distance_to_truth_m"]
        print(f"  true attachment (sim):  ({x:+.4f}, {y:+.4f}, {z:+.4f}) m"
              + (f", distance {d * 1000:.1f} mm" if d is not None else ""))
    t = s["timings_s"]
    print(f"  timings: capture {t['capture'] * 1e3:.1f} ms, perception {t['perception'] * 1e3:.1f} ms, "
          f"planning {t['planning'] * 1e3:.1f} ms")
    if "png" in s:
        print(f"  wrote {s['png']}")


def plan(
    cell: str = typer.Option("sim", "--cell", help="cell config: 'sim' or a YAML file"),
    seed: int | None = seed_option(),
    plan_seed: int | None = typer.Option(
        None, "--plan-seed", min=0, max=PLAN_SEED_MAX, help="planner seed (default: --seed; < 2**64)"
    ),
    models: Path | None = typer.Option(None, "--models", help="model stack folder (default: the cell's)"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
    png: Path | None = typer.Option(
        None, "--png", help="PNG file: rollouts, chosen trajectory (task frame, m), convergence curves"
    ),
    threads: int = typer.Option(
        1,
        "--threads",
        min=1,
        max=64,
        help="onnxruntime threads; k > 1 plans the rollouts in k concurrent blocks (same plan to 1e-6 m, "
        "repeatable for a given k). A trial always plans on 1, leaving a core to the control loop",
    ),
) -> None:
    """Capture a frame and plan, without moving anything."""
    from models.errors import ModelError
    from models.stack import DEFAULT_STACK_DIR, load_stack
    from runtime.cell import CellError, open_camera
    from runtime.cell_config import load_cell_config
    from runtime.decision import DecisionPipeline, DecisionStatus, planner_settings
    from runtime.errors import CauteryRuntimeError, ConfigError

    if png is not None:
        check_output_file(png, "--png", (".png",))
    try:
        cfg = load_cell_config(None if cell == "sim" else Path(cell))
        cfg, seed = seeded_cell(cfg, seed)
    except ConfigError as e:
        print(str(e), file=sys.stderr)
        raise typer.Exit(ExitCode.USAGE) from e
    stack_dir = models or cfg.models.stack or DEFAULT_STACK_DIR
    try:
        stack = load_stack(stack_dir, intra_op_threads=threads)
    except ModelError as e:
        print(f"model stack refused: {e}", file=sys.stderr)
        raise typer.Exit(ExitCode.REFUSED) from e
    try:
        camera, frames, truth = open_camera(cfg)
    except CellError as e:
        print(f"cell refused: {e}", file=sys.stderr)
        raise typer.Exit(ExitCode.REFUSED) from e
    try:
        try:
            t0 = time.perf_counter()
            frame = camera.read(timeout_s=5.0)
            capture_s = time.perf_counter() - t0
        except Exception as e:  # noqa: BLE001 - HardwareError (a frame timeout), a recording that ended, ...
            print(f"camera refused: {type(e).__name__}: {e}", file=sys.stderr)
            raise typer.Exit(ExitCode.REFUSED) from e
        finally:
            camera.disconnect()
        try:
            pipeline = DecisionPipeline(stack, frames.T_task_camera, planner_settings(cfg.models))
            decision = pipeline.decide(frame, seed=seed if plan_seed is None else plan_seed)
        except CauteryRuntimeError as e:  # PlannerError: N·(T+1) too large, a network that fails; PerceptionError
            print(f"model stack refused: {e}", file=sys.stderr)
            raise typer.Exit(ExitCode.REFUSED) from e
    except KeyboardInterrupt:  # nothing moves in a plan: Ctrl-C ends it with the abort's status
        print("plan aborted (Ctrl-C): nothing was planned", file=sys.stderr)
        raise typer.Exit(ExitCode.ABORTED) from None
    summary = decision_summary(decision, None if truth is None else truth.attachment_task, capture_s)
    summary["threads"] = threads
    if png is not None and decision.plan is not None:
        from runtime.planner import plot_plan

        m = stack.manifest
        plot_plan(decision.plan, png, truth=None if truth is None else truth.attachment_task,
                  box=(m.action_box.min, m.action_box.max))
        summary["png"] = str(png)
    if as_json:
        print(json.dumps(summary, indent=2))
    else:
        _print_human(summary)
    if decision.status is not DecisionStatus.PLANNED:
        raise typer.Exit(ExitCode.REFUSED)
