"""The ``--seed`` options' bounds, checked on the command line before anything opens.

A planner seed is a uint64 (:data:`runtime.planner.settings.SEED_MAX`); in the sim cell the seed is also the
scene's (``sim.seed``: a non-negative int32). A seed outside them is a usage error naming the option — not a
fault found after the cell opened and a frame was captured.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from runtime.cell_config import CellConfig

__all__ = ["PLAN_SEED_MAX", "SIM_SEED_MAX", "seed_option", "seeded_cell"]

PLAN_SEED_MAX = 2**64 - 1
"""Largest planner seed (equals ``runtime.planner.settings.SEED_MAX``; kept here so the CLI parses without
importing the planner)."""

SIM_SEED_MAX = 2**31 - 1
"""Largest scene seed of the sim cell (``sim.seed``)."""


def seed_option() -> Any:
    """The ``--seed`` option of ``trial`` and ``plan`` (a fresh ``typer.Option`` for each command)."""
    import typer

    return typer.Option(
        None,
        "--seed",
        min=0,
        max=PLAN_SEED_MAX,
        help="planner seed; in the sim cell also the scene seed (< 2**31). Default: the sim cell's sim.seed "
        "(0 in the built-in cell), 0 on a real cell",
    )


def seeded_cell(cfg: CellConfig, seed: int | None, option: str = "--seed") -> tuple[CellConfig, int]:
    """(``cfg`` with the sim scene seeded by ``seed`` (given as ``option``), the seed in effect).

    ``seed`` None keeps the cell's own: a sim cell file's ``sim.seed`` (the scene it describes — a calibration
    made in it fits only that scene), and 0 on a real cell. A real cell is returned unchanged.

    Raises:
        ConfigError: a sim cell and a seed outside [0, SIM_SEED_MAX], naming the option; or a seed other than
            the file's ``sim.seed`` for a sim cell whose frames are perturbed (``sim.perturb_frames``) and that
            names a calibration file: the seed draws that scene's true frames, so the calibration made in the
            file's scene would not fit the new one (the arm would move, and cut, with the wrong frames).
    """
    from runtime.cell_config import CellKind
    from runtime.errors import ConfigError

    if cfg.kind is not CellKind.SIM or cfg.sim is None:
        return cfg, 0 if seed is None else seed
    if seed is None:
        return cfg, cfg.sim.seed
    if not 0 <= seed <= SIM_SEED_MAX:
        raise ConfigError(
            f"{option} {seed}: in the sim cell the seed is also the scene seed (sim.seed), an int within "
            f"[0, {SIM_SEED_MAX}]"
        )
    if seed != cfg.sim.seed and cfg.sim.perturb_frames and cfg.calibration.file is not None:
        raise ConfigError(
            f"{option} {seed}: this sim cell's frames are perturbed by its scene seed (sim.seed {cfg.sim.seed}) and "
            f"its calibration file {cfg.calibration.file} was made in that scene; another seed draws other true "
            f"frames the calibration does not fit. Use {option} {cfg.sim.seed} (or leave it out), or calibrate "
            "a cell file with the new sim.seed"
        )
    return cfg.with_overrides(sim={"seed": seed}), seed
