"""Parameters of one tissue scene of the mock cell, validated at construction."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from sim_mock.cell_geometry import (
    ATTACHMENT_X_RANGE,
    ATTACHMENT_Y_RANGE,
    LIFT_HEIGHT,
    TISSUE_CENTRE_X,
    TISSUE_NEAR_EDGE_Y,
    TISSUE_SIZE,
    tissue_centre,
)
from sim_mock.errors import SimError

__all__ = [
    "SceneParams",
    "SEED_MAX",
    "TISSUE_SIZE_MIN",
    "TISSUE_SIZE_MAX",
    "STIFFNESS_RANGE",
    "LIFT_HEIGHT_RANGE",
    "ATTACHMENT_EDGE_MARGIN",
]

SEED_MAX = 2**31 - 1
"""Largest accepted seed (inclusive)."""
TISSUE_SIZE_MAX = 0.5
"""Largest tissue extent per axis [m]."""
ATTACHMENT_EDGE_MARGIN = 0.01
"""Smallest distance from an attachment point to a tissue edge [m]."""
TISSUE_SIZE_MIN = (
    2 * max(abs(ATTACHMENT_X_RANGE[0] - TISSUE_CENTRE_X), abs(ATTACHMENT_X_RANGE[1] - TISSUE_CENTRE_X))
    + 2 * ATTACHMENT_EDGE_MARGIN,
    TISSUE_NEAR_EDGE_Y - ATTACHMENT_Y_RANGE[0] + ATTACHMENT_EDGE_MARGIN,
)
"""Smallest tissue extent (x, y) [m] that still holds the whole attachment rectangle with the margin."""
STIFFNESS_RANGE = (0.01, 100.0)
"""Accepted relative stiffness [-] (1 = nominal tissue)."""
LIFT_HEIGHT_RANGE = (0.0, 0.2)
"""Accepted lift of the far edge [m]."""


@dataclass(frozen=True)
class SceneParams:
    """What defines one scene; everything else follows deterministically.

    Attributes:
        seed: scene seed (draws the attachment point when ``attachment`` is None), in [0, 2**31 − 1].
        tissue_size: tissue extent (x, y) [m]; the near edge stays at y = −0.35, centred on x = 0.
        stiffness: relative stiffness [-] scaling the stretch and bending response (1 = nominal).
        attachment: override of the attachment point (x, y) [m], task frame; None samples it from the seed in
            the 5 cm × 2.5 cm rectangle (``ATTACHMENT_X_RANGE`` × ``ATTACHMENT_Y_RANGE``).
        lift_height: lift of the grasped far edge [m].
    """

    seed: int = 0
    tissue_size: tuple[float, float] = TISSUE_SIZE
    stiffness: float = 1.0
    attachment: tuple[float, float] | None = None
    lift_height: float = LIFT_HEIGHT

    def __post_init__(self) -> None:
        if (
            isinstance(self.seed, bool)
            or not isinstance(self.seed, numbers.Integral)
            or not 0 <= self.seed <= SEED_MAX
        ):
            raise SimError(f"scene seed must be an int in [0, {SEED_MAX}], got {self.seed!r}")
        object.__setattr__(self, "seed", int(self.seed))
        size = tuple(float(s) for s in self.tissue_size)
        if len(size) != 2:
            raise SimError(f"tissue_size must be (x, y) [m], got {self.tissue_size!r}")
        for axis, s, lo in zip("xy", size, TISSUE_SIZE_MIN, strict=True):
            if not (math.isfinite(s) and lo <= s <= TISSUE_SIZE_MAX):
                raise SimError(
                    f"tissue_size.{axis} must lie in [{lo:.4f}, {TISSUE_SIZE_MAX}] m "
                    f"(must hold the attachment rectangle), got {s}"
                )
        object.__setattr__(self, "tissue_size", (size[0], size[1]))
        lo, hi = STIFFNESS_RANGE
        if not (math.isfinite(self.stiffness) and lo <= self.stiffness <= hi):
            raise SimError(f"stiffness must lie in [{lo}, {hi}] (relative), got {self.stiffness}")
        lo, hi = LIFT_HEIGHT_RANGE
        if not (math.isfinite(self.lift_height) and lo <= self.lift_height <= hi):
            raise SimError(f"lift_height must lie in [{lo}, {hi}] m, got {self.lift_height}")
        if self.attachment is not None:
            att = tuple(float(a) for a in self.attachment)
            if len(att) != 2 or not all(math.isfinite(a) for a in att):
                raise SimError(f"attachment must be a finite (x, y) [m], got {self.attachment!r}")
            (x_lo, x_hi), (y_lo, y_hi) = self.attachment_bounds()
            if not (x_lo <= att[0] <= x_hi and y_lo <= att[1] <= y_hi):
                raise SimError(
                    f"attachment {att} m must lie on the tissue at least {ATTACHMENT_EDGE_MARGIN} m from its "
                    f"edges: x in [{x_lo:.4f}, {x_hi:.4f}], y in [{y_lo:.4f}, {y_hi:.4f}] m"
                )
            object.__setattr__(self, "attachment", (att[0], att[1]))

    def attachment_bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """Where an attachment override may lie: ((x_min, x_max), (y_min, y_max)) [m], task frame."""
        cx, cy = tissue_centre(self.tissue_size)
        hx, hy = (
            self.tissue_size[0] / 2 - ATTACHMENT_EDGE_MARGIN,
            self.tissue_size[1] / 2 - ATTACHMENT_EDGE_MARGIN,
        )
        return (cx - hx, cx + hx), (cy - hy, cy + hy)
