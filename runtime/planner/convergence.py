"""The paper's convergence rule for an open-loop trajectory (paper §V, "To compute convergence …").

At each step t the component-wise mean m_t and standard deviation s_t of the tip positions 0..t (start
included) are computed; the trajectory has converged at the first t ≥ 1 where
``‖m_t − m_{t−1}‖ ≤ mean_threshold`` and ``‖s_t − s_{t−1}‖ ≤ std_threshold`` (paper: 0.005 m and 0.001 m).
The standard deviation is the population one (``ddof=0``, numpy's default, as the authors compute it).
The plan is truncated there: waypoints 0..k, and position k is the estimated attachment point.
If no step converges within the horizon there is no plan (the authors' script crashes there; we return a
typed result and the caller refuses, re-plans or asks).

Settle guard (ours, on by default — a safety choice): the running mean and std of *all* positions 0..t change
by roughly (P_t − mean)/(t+1), so for any trajectory bounded in the paper's box the paper's rule eventually
fires even when the tip still jumps about (measured: a corner-to-corner oscillation "converges" at k = 23
of 30). Position k is where the electrode will be energised, so we also require the last ``settle_steps``
steps into k to be at most ``max_step`` long — the authors' commented alternative rule ("step size ≤ 0.015
twice in a row"). ``max_step=None`` gives the paper's rule alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
import numpy.typing as npt

from runtime.errors import CauteryRuntimeError

__all__ = [
    "ConvergenceStatus",
    "ConvergenceSettings",
    "ConvergenceResult",
    "running_mean_std_deltas",
    "find_convergence",
]


class ConvergenceStatus(str, Enum):
    CONVERGED = "converged"
    NOT_CONVERGED = "not_converged"


@dataclass(frozen=True)
class ConvergenceSettings:
    """Thresholds of the rule [m]. Paper: mean 0.005, std 0.001; settle guard: 2 steps of at most 0.015."""

    mean_threshold: float = 0.005
    std_threshold: float = 0.001
    max_step: float | None = 0.015
    settle_steps: int = 2

    def __post_init__(self) -> None:
        for name in ("mean_threshold", "std_threshold"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 < v < 1.0):
                raise CauteryRuntimeError(f"convergence {name} must be in (0, 1) m, got {v!r}")
        if self.max_step is not None and not (
            isinstance(self.max_step, (int, float))
            and math.isfinite(self.max_step)
            and 0.0 < self.max_step < 1.0
        ):
            raise CauteryRuntimeError(
                f"convergence max_step must be None or in (0, 1) m, got {self.max_step!r}"
            )
        if (
            isinstance(self.settle_steps, bool)
            or not isinstance(self.settle_steps, int)
            or not 1 <= self.settle_steps <= 10
        ):
            raise CauteryRuntimeError(
                f"convergence settle_steps must be an int in [1, 10], got {self.settle_steps!r}"
            )


@dataclass(frozen=True)
class ConvergenceResult:
    """Outcome of the rule on one trajectory.

    Attributes:
        status: converged or not.
        index: truncation index k (waypoints 0..k are executed); None when not converged.
        end_point: position k [m], shape (3,) — the estimated attachment point; None when not converged.
        mean_deltas, std_deltas: ‖m_t − m_{t−1}‖ and ‖s_t − s_{t−1}‖ for t = 1..T [m], shape (T,).
    """

    status: ConvergenceStatus
    index: int | None
    end_point: npt.NDArray[np.float64] | None
    mean_deltas: npt.NDArray[np.float64] = field(repr=False)
    std_deltas: npt.NDArray[np.float64] = field(repr=False)

    @property
    def converged(self) -> bool:
        return self.status is ConvergenceStatus.CONVERGED


def running_mean_std_deltas(
    positions: npt.NDArray[np.floating],
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Norms of successive running-mean and running-std differences.

    Args:
        positions: tip positions 0..T [m], shape (T+1, 3) (row 0 is the start).

    Returns:
        (mean_deltas, std_deltas), each shape (T,): entry t−1 is ‖m_t − m_{t−1}‖, ‖s_t − s_{t−1}‖ [m].
    """
    P = np.asarray(positions, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2:
        raise CauteryRuntimeError(f"positions must have shape (T+1 >= 2, 3), got {P.shape}")
    if not np.all(np.isfinite(P)):
        bad = int(np.argwhere(~np.isfinite(P))[0, 0])
        raise CauteryRuntimeError(f"positions must be finite; row {bad} is {P[bad].tolist()}")
    n = np.arange(1, P.shape[0] + 1, dtype=np.float64)[:, None]
    mean = np.cumsum(P, axis=0) / n
    # population variance by the running second moment, clipped at 0 against round-off
    var = np.maximum(np.cumsum(P * P, axis=0) / n - mean * mean, 0.0)
    std = np.sqrt(var)
    return (
        np.linalg.norm(np.diff(mean, axis=0), axis=1),
        np.linalg.norm(np.diff(std, axis=0), axis=1),
    )


def find_convergence(
    positions: npt.NDArray[np.floating], settings: ConvergenceSettings | None = None
) -> ConvergenceResult:
    """Apply the convergence rule to one trajectory.

    Args:
        positions: tip positions 0..T [m], shape (T+1, 3), start first.
        settings: thresholds; the paper's when None.
    """
    s = settings or ConvergenceSettings()
    P = np.asarray(positions, dtype=np.float64)
    dm, ds = running_mean_std_deltas(P)
    ok = (dm <= s.mean_threshold) & (ds <= s.std_threshold)
    if s.max_step is not None:
        step = np.linalg.norm(np.diff(P, axis=0), axis=1)  # step into t, for t = 1..T
        small = step <= s.max_step
        settled = small.copy()
        for j in range(1, s.settle_steps):  # the j-th previous step too, where it exists
            settled[j:] &= small[:-j]
        ok &= settled
    if not ok.any():
        return ConvergenceResult(ConvergenceStatus.NOT_CONVERGED, None, None, dm, ds)
    k = int(np.argmax(ok)) + 1
    return ConvergenceResult(ConvergenceStatus.CONVERGED, k, P[k].copy(), dm, ds)
