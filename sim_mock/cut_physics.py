"""Cut physics of the mock cell: when does the energised tip count as having cut the attachment?

Rule (documented defaults): the attachment counts as cut once the tip, **energised**, has been within
``radius`` = 3 mm of the attachment point for ``dwell`` = 1.0 s, the time being summed over the samples of
one continuous energised burst (``DwellMode.PER_BURST``, default). Leaving the radius pauses the count (the
cutting motion oscillates ±4 mm about the point, so the tip crosses the radius every stroke); switching the
energy off resets it. ``DwellMode.CONTINUOUS`` is stricter: leaving the radius resets too.

Time between two samples counts only if both samples are inside and energised and the gap is at most
``max_gap`` (a stalled state stream proves nothing). Once registered, the cut stays registered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np
import numpy.typing as npt

from sim_mock.errors import SimError

__all__ = ["DEFAULT_CUT_RADIUS", "DEFAULT_CUT_DWELL", "DwellMode", "CutState", "CutTracker"]

DEFAULT_CUT_RADIUS = 0.003
"""[m] the energised tip must be within this distance of the attachment."""
DEFAULT_CUT_DWELL = 1.0
"""[s] for this long."""


class DwellMode(str, Enum):
    """How time inside the radius adds up (see module docstring)."""

    PER_BURST = "per_burst"
    CONTINUOUS = "continuous"


@dataclass(frozen=True)
class CutState:
    """State of the tracker after the latest sample.

    Attributes:
        time: time of the latest sample [s] (nan before the first).
        distance: tip-to-attachment distance at the latest sample [m] (nan before the first).
        inside: the latest sample was energised and within the radius.
        dwell: time accumulated towards the cut [s].
        cut: the cut is registered.
        cut_time: time at which it was registered [s] (nan before).
    """

    time: float
    distance: float
    inside: bool
    dwell: float
    cut: bool
    cut_time: float


class CutTracker:
    """Decides when the attachment is cut.

    Args:
        attachment: attachment point [m], shape (3,), in the frame of the tip positions fed later.
        radius: [m], in (0, 0.05].
        dwell: [s], in (0, 60].
        mode: see :class:`DwellMode`.
        max_gap: longest sample gap that still counts [s], > 0.
    """

    def __init__(
        self,
        attachment: npt.ArrayLike,
        radius: float = DEFAULT_CUT_RADIUS,
        dwell: float = DEFAULT_CUT_DWELL,
        mode: DwellMode = DwellMode.PER_BURST,
        max_gap: float = 0.1,
    ) -> None:
        a = np.asarray(attachment, dtype=np.float64)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise SimError(f"attachment must be a finite 3-vector [m], got {a.tolist()}")
        if not (math.isfinite(radius) and 0.0 < radius <= 0.05):
            raise SimError(f"cut radius must lie in (0, 0.05] m, got {radius}")
        if not (math.isfinite(dwell) and 0.0 < dwell <= 60.0):
            raise SimError(f"cut dwell must lie in (0, 60] s, got {dwell}")
        if not (math.isfinite(max_gap) and max_gap > 0.0):
            raise SimError(f"max_gap must be finite and > 0 s, got {max_gap}")
        try:
            self.mode = DwellMode(mode)
        except ValueError:
            raise SimError(
                f"dwell mode {mode!r} is not valid; valid: {[m.value for m in DwellMode]}"
            ) from None
        self.attachment = a
        self.radius = float(radius)
        self.dwell = float(dwell)
        self.max_gap = float(max_gap)
        self._state = CutState(math.nan, math.nan, False, 0.0, False, math.nan)

    @property
    def state(self) -> CutState:
        return self._state

    def update(self, t: float, tip: npt.ArrayLike, energised: bool) -> CutState:
        """Feed one sample: time ``t`` [s] (non-decreasing), tip position [m] shape (3,), energy on/off."""
        p = np.asarray(tip, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise SimError(f"tip position must be a finite 3-vector [m], got {p.tolist()}")
        if not math.isfinite(t):
            raise SimError(f"sample time must be finite, got {t}")
        prev = self._state
        if not math.isnan(prev.time) and t < prev.time:
            raise SimError(f"sample time went backwards: {t} s after {prev.time} s")
        distance = float(np.linalg.norm(p - self.attachment))
        inside = bool(energised) and distance <= self.radius
        dwell = prev.dwell
        if not energised:
            dwell = 0.0
        elif not inside and self.mode == DwellMode.CONTINUOUS:
            dwell = 0.0
        elif inside and prev.inside and (t - prev.time) <= self.max_gap:
            dwell += t - prev.time
        cut, cut_time = prev.cut, prev.cut_time
        if not cut and dwell >= self.dwell:
            cut, cut_time = True, t
        self._state = CutState(float(t), distance, inside, dwell, cut, cut_time)
        return self._state
