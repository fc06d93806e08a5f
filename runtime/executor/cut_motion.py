"""The heuristic cutting motion: left/right oscillation about the estimated attachment point; the retract.

The paper's real-robot trials end with "a heuristic cutting motion oscillating left and right on the
attachment point" (FACTS §1). Here the oscillation is along the TASK frame's x axis ("left/right" as seen from
the robot), about the cut centre (the last planned waypoint, lowered by ``CutConfig.depth``):

    x(t) = A · E(t) · sin(2π f t),    0 ≤ t ≤ D,

with a Tukey (raised-cosine tapered) envelope E: it rises as ``(1 − cos(π t / T_r)) / 2`` over the ramp
``T_r = min(1 / f, D / 2)`` (one oscillation period), is 1 in between, and falls symmetrically at the end.
So the tip starts and ends at the centre, at rest, with zero acceleration (E, E' vanish at both ends and
sin(0) = 0), and the position, velocity and acceleration are continuous. Before ``t = 0`` and after ``D`` the
path holds the centre. Defaults (``CutConfig``): A = 4 mm half stroke, f = 1 Hz, D = 3 s, which peak at about
0.025 m/s, 0.16 m/s², 1.0 m/s³ in the flat part (``A·2πf``, ``A·(2πf)²``, ``A·(2πf)³``).

The retract is a single waypoint straight up (task +z) from the cut centre, for the Cartesian reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from runtime.cell_config import CutConfig
from runtime.executor.errors import ExecutorError
from runtime.executor.frames import check_transform, transform_points, transform_vectors

__all__ = ["CutMotion", "retract_waypoint"]

_X_TASK = np.array([1.0, 0.0, 0.0])


def _point(value: npt.ArrayLike, name: str) -> npt.NDArray[np.float64]:
    try:
        p = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ExecutorError(f"{name} must be a 3-vector of floats [m], got {value!r}") from e
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ExecutorError(f"{name} must be finite with shape (3,) [m], got {p.tolist()}")
    return p


@dataclass(frozen=True)
class CutMotion:
    """Time-parametrised left/right cut about ``center_task``.

    Attributes:
        center_task: cut centre in the TASK frame [m], shape (3,).
        amplitude: half stroke A [m], in (0, 0.02].
        frequency: oscillation frequency f [Hz], in (0, 5].
        duration: D [s], in (0, 30].
        T_base_task: calibration transform, shape (4, 4); the path is returned in the BASE frame.
    """

    center_task: npt.NDArray[np.float64]
    amplitude: float
    frequency: float
    duration: float
    T_base_task: npt.NDArray[np.float64] = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_task", _point(self.center_task, "center_task"))
        object.__setattr__(self, "T_base_task", check_transform(self.T_base_task, "T_base_task"))
        for name, value, high in (
            ("amplitude [m]", self.amplitude, 0.02),
            ("frequency [Hz]", self.frequency, 5.0),
            ("duration [s]", self.duration, 30.0),
        ):
            if not (math.isfinite(value) and 0.0 < value <= high):
                raise ExecutorError(f"cut {name} must be within (0, {high}], got {value!r}")

    @classmethod
    def from_config(
        cls, attachment_task: npt.ArrayLike, cut: CutConfig, T_base_task: npt.ArrayLike
    ) -> CutMotion:
        """The cut of the cell config about the planned end point, lowered by ``cut.depth`` (task −z)."""
        centre = _point(attachment_task, "attachment_task") - np.array([0.0, 0.0, cut.depth])
        return cls(
            centre, cut.amplitude, cut.frequency, cut.duration, np.array(T_base_task, dtype=np.float64)
        )

    @property
    def ramp(self) -> float:
        """Envelope ramp time T_r [s]: one period, at most half the duration."""
        return min(1.0 / self.frequency, 0.5 * self.duration)

    @property
    def center_base(self) -> npt.NDArray[np.float64]:
        """Cut centre in the BASE frame [m], shape (3,)."""
        return transform_points(self.T_base_task, self.center_task)

    def _envelope(self, t: float) -> tuple[float, float, float]:
        """E, dE/dt [1/s], d²E/dt² [1/s²] at time t [s]."""
        tr = self.ramp
        if t <= 0.0 or t >= self.duration:
            return 0.0, 0.0, 0.0
        sign = 1.0
        tau = t
        if t > self.duration - tr:
            tau = self.duration - t
            sign = -1.0
        if tau >= tr:
            return 1.0, 0.0, 0.0
        k = math.pi / tr
        return (
            0.5 * (1.0 - math.cos(k * tau)),
            sign * 0.5 * k * math.sin(k * tau),
            0.5 * k * k * math.cos(k * tau),
        )

    def offset(self, t: float) -> tuple[float, float, float]:
        """Task-x offset from the centre at time t [s]: (x [m], dx/dt [m/s], d²x/dt² [m/s²])."""
        if not math.isfinite(t):
            raise ExecutorError(f"cut time must be finite, got {t!r}")
        e, de, dde = self._envelope(t)
        w = 2.0 * math.pi * self.frequency
        s, c = math.sin(w * t), math.cos(w * t)
        a = self.amplitude
        x = a * e * s
        v = a * (de * s + e * w * c)
        acc = a * (dde * s + 2.0 * de * w * c - e * w * w * s)
        return x, v, acc

    def cut_path_task(self, t: float) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Tip position [m] and velocity [m/s] in the TASK frame at time t [s], each shape (3,)."""
        x, v, _ = self.offset(t)
        return self.center_task + x * _X_TASK, v * _X_TASK

    def cut_path(self, t: float) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Tip position [m] and velocity [m/s] in the BASE frame at time t [s], each shape (3,).

        Holds the centre (zero velocity) for t ≤ 0 and t ≥ duration.
        """
        p, v = self.cut_path_task(t)
        return transform_points(self.T_base_task, p), transform_vectors(self.T_base_task, v)

    def peak_speed(self, samples: int = 2000) -> float:
        """Largest tip speed along the cut [m/s], sampled at ``samples`` points."""
        ts = np.linspace(0.0, self.duration, samples)
        return max(abs(self.offset(float(t))[1]) for t in ts)

    def peak_acceleration(self, samples: int = 2000) -> float:
        """Largest tip acceleration along the cut [m/s²], sampled at ``samples`` points."""
        ts = np.linspace(0.0, self.duration, samples)
        return max(abs(self.offset(float(t))[2]) for t in ts)


def retract_waypoint(center_task: npt.ArrayLike, retract_height: float) -> npt.NDArray[np.float64]:
    """The retract target straight up from the cut centre: ``center + (0, 0, retract_height)``, TASK frame.

    Args:
        center_task: cut centre, task frame [m], shape (3,).
        retract_height: ``ControlConfig.retract_height`` [m], in (0, 0.3].

    Returns:
        Waypoint in the task frame [m], shape (3,) (feed it to the Cartesian reference with ``T_base_task``).
    """
    c = _point(center_task, "center_task")
    if not (math.isfinite(retract_height) and 0.0 < retract_height <= 0.3):
        raise ExecutorError(f"retract_height must be within (0, 0.3] m, got {retract_height!r}")
    out: npt.NDArray[np.float64] = c + np.array([0.0, 0.0, retract_height])
    return out
