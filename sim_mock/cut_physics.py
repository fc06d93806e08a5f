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

__all__ = ["DEFAULT_CUT_RADIUS", "DEFAULT_CUT_DWELL", "DwellMode", "CutState", "BurstSummary", "CutTracker"]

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


@dataclass(frozen=True)
class BurstSummary:
    """What the tracker saw during the latest energised burst (the samples from energy on to energy off):
    why a cut did or did not register.

    Attributes:
        samples: energised samples fed.
        energised_time: time from the burst's first energised sample to its latest [s].
        inside_time: time counted towards the dwell over the whole burst (not reset by leaving the radius in
            ``CONTINUOUS`` mode) [s].
        min_distance: closest tip-to-attachment distance of an energised sample [m] (nan before one).
        longest_gap: longest gap between two consecutive energised samples [s] (0 with fewer than two).
    """

    samples: int
    energised_time: float
    inside_time: float
    min_distance: float
    longest_gap: float

    def describe(self, radius: float, dwell: float, max_gap: float) -> str:
        """One line for an operator or a test failure: what the burst had against what a cut needs (the
        tracker's ``radius`` [m], ``dwell`` [s] and ``max_gap`` [s])."""
        return (
            f"energised {self.energised_time:.3f} s over {self.samples} tip samples; within "
            f"{radius * 1e3:.1f} mm for {self.inside_time:.3f} s (a cut needs {dwell:.3f} s); closest "
            f"{self.min_distance * 1e3:.2f} mm; longest sample gap {self.longest_gap:.3f} s (counts up to "
            f"{max_gap:.3f} s)"
        )


_NO_BURST = BurstSummary(0, 0.0, 0.0, math.nan, 0.0)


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
        self._burst = _NO_BURST
        self._energised = False  # the latest sample was energised and no end_burst() came since
        self._burst_start = math.nan

    @property
    def state(self) -> CutState:
        return self._state

    @property
    def burst(self) -> BurstSummary:
        """The latest energised burst (the current one while energised); all zero before the first."""
        return self._burst

    def end_burst(self) -> BurstSummary | None:
        """The energy went off (the unit's output switched off, whether or not a sample saw it): the burst
        ends here — the dwell resets and the next energised sample starts a new burst, even when no
        unenergised sample came in between. Returns the burst that ended, or None when none was open (no
        energised sample since the last end)."""
        if not self._energised:
            return None
        self._energised = False
        st = self._state
        self._state = CutState(st.time, st.distance, False, 0.0, st.cut, st.cut_time)
        return self._burst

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
        counted = inside and prev.inside and (t - prev.time) <= self.max_gap
        if not energised:
            dwell = 0.0
        elif not inside and self.mode == DwellMode.CONTINUOUS:
            dwell = 0.0
        elif counted:
            dwell += t - prev.time
        cut, cut_time = prev.cut, prev.cut_time
        if not cut and dwell >= self.dwell:
            cut, cut_time = True, t
        if energised:
            self._note_burst(float(t), prev, distance, counted)
        self._energised = bool(energised)
        self._state = CutState(float(t), distance, inside, dwell, cut, cut_time)
        return self._state

    def _note_burst(self, t: float, prev: CutState, distance: float, counted: bool) -> None:
        """Add one energised sample at ``t`` [s], ``distance`` [m] from the attachment, to the burst."""
        b = self._burst
        if not self._energised:  # energy just came on: a new burst
            self._burst_start = t
            self._burst = BurstSummary(1, 0.0, 0.0, distance, 0.0)
            return
        self._burst = BurstSummary(
            b.samples + 1,
            t - self._burst_start,
            b.inside_time + (t - prev.time if counted else 0.0),
            min(b.min_distance, distance),
            max(b.longest_gap, t - prev.time),
        )
