"""The ``--seed`` options' bounds, checked on the command line before anything opens.

A planner seed is a uint64 (:data:`runtime.planner.settings.SEED_MAX`); in the sim cell the seed is also the
scene's (``sim.seed``: a non-negative int32). A seed outside them is a usage error naming the option — not a
fault found after the cell opened and a frame was captured.
"""

from __future__ import annotations

__all__ = ["PLAN_SEED_MAX", "SIM_SEED_MAX", "sim_seed_problem"]

PLAN_SEED_MAX = 2**64 - 1
"""Largest planner seed (equals ``runtime.planner.settings.SEED_MAX``; kept here so the CLI parses without
importing the planner)."""

SIM_SEED_MAX = 2**31 - 1
"""Largest scene seed of the sim cell (``sim.seed``)."""


def sim_seed_problem(option: str, seed: int) -> str | None:
    """Why ``seed`` given as ``option`` cannot seed the sim cell's scene, or None when it can."""
    if 0 <= seed <= SIM_SEED_MAX:
        return None
    return (
        f"{option} {seed}: in the sim cell the seed is also the scene seed (sim.seed), an int within "
        f"[0, {SIM_SEED_MAX}]"
    )
