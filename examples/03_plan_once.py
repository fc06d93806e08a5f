"""Example 3: capture one frame of a seeded sim scene and plan with the shipped model stack (no motion).

python examples/03_plan_once.py [--seed N] [--models DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from models.errors import ModelError
from models.stack import DEFAULT_STACK_DIR, load_stack
from runtime.cell import open_camera
from runtime.cell_config import load_cell_config
from runtime.decision import DecisionPipeline


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--models", type=Path, default=DEFAULT_STACK_DIR)
    args = ap.parse_args()
    cfg = load_cell_config("sim").with_overrides(sim={"seed": args.seed})
    try:
        stack = load_stack(args.models)
    except ModelError as e:  # not a stack, a stack that fails its manifest: said, not a traceback
        raise SystemExit(f"--models {args.models}: {e}") from e
    camera, frames, truth = open_camera(cfg)
    with camera:
        frame = camera.read()
    decision = DecisionPipeline(stack, frames.T_task_camera).decide(frame, seed=args.seed)
    print(f"decision: {decision.status.value} {decision.refusal}")
    if decision.plan is not None:
        g = decision.plan.gate
        print(
            f"gate {g.score:.3g} m² (threshold {g.threshold:.3g}); chosen rollout #{decision.plan.chosen_index} "
            f"of {decision.plan.n_rollouts}, truncated at step {decision.plan.truncation_index}"
        )
    if decision.attachment is not None and truth is not None:
        err = float(np.linalg.norm(decision.attachment - truth.attachment_task))
        print(
            f"estimated attachment {np.round(decision.attachment, 4)} m, truth {np.round(truth.attachment_task, 4)} m:"
            f" {err * 1000:.1f} mm apart"
        )


if __name__ == "__main__":
    main()
