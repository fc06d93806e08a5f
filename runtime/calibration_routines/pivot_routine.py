"""Tool tip (pivot) in the cell: the tip held in a divot while the tool tilts; least squares; save.

Each pose ``k`` is reached by the :class:`~runtime.calibration_routines.positioner.Positioner` (the operator's
hand guiding on a real cell, the arm driven to the stand-in's poses in the sim) and read from the measured
joints. ``calibration.fit_pivot`` solves ``R_k p_tip + t_k = p_pivot`` for the tip in the flange frame and the
divot in the base frame; the per-pose residual is checked against its bounds. A pivot observes the tip's
POSITION only: the tool's orientation in ``T_flange_tcp`` stays the nominal one (``tcp_rpy`` of the config).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import numpy.typing as npt

from calibration import (
    CalibratedTransform,
    CalibrationMethod,
    PivotResult,
    ResidualBounds,
    TooFewPoses,
    TransformName,
    fit_pivot,
    save_fit_data,
)
from calibration.pivot import DEFAULT_PIVOT_BOUNDS
from runtime.calibration_routines.positioner import Positioner
from runtime.calibration_routines.session import OperatorSession, Step

__all__ = ["PivotOutcome", "run_pivot"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PivotOutcome:
    """What the pivot routine produced.

    Attributes:
        transform: ``T_flange_tcp`` (fitted tip, nominal tool orientation) with its provenance.
        result: the fit (tip in the flange frame, divot in the base frame, residuals, orientation spread).
    """

    transform: CalibratedTransform
    result: PivotResult


def run_pivot(
    positioner: Positioner,
    R_flange_tcp: npt.ArrayLike,
    data_path: str | Path,
    *,
    min_poses: int = 8,
    min_orientation_spread: float = 0.1,
    bounds: ResidualBounds = DEFAULT_PIVOT_BOUNDS,
    session: OperatorSession | None = None,
    now: datetime | None = None,
) -> PivotOutcome:
    """Collect ``positioner.count`` pivot poses, fit the tip, save the data to ``data_path`` (``.npz``).

    Args:
        positioner: brings the tool to each orientation with the tip in the divot, reads the flange pose.
        R_flange_tcp: the tool's (nominal) orientation in the flange frame, shape (3, 3).
        data_path: where the poses and the fit are saved.
        min_poses: fewest poses accepted (checked before anything moves).
        min_orientation_spread: see ``calibration.fit_pivot``.
        bounds: per-pose residual bounds [m].
        session: operator prompts (automatic when None).
        now: the calibration's date (UTC now when None).

    Raises:
        TooFewPoses: fewer poses planned than ``min_poses``.
        DegenerateData, ResidualTooLarge: from the fit (orientations too alike; the tip slipped).
        MotionRefused, MotionFault, IKFailed, OperatorAborted: from the cell.
    """
    ses = session if session is not None else OperatorSession.auto()
    K = positioner.count
    if K < min_poses:
        raise TooFewPoses("pivot poses", K, min_poses)
    ses.guide(Step.PIVOT)
    poses: list[FloatArray] = []
    for k in range(K):
        positioner.place(k, "tip in the divot, tool tilted to a new orientation, arm still")
        poses.append(positioner.flange_pose())
    positioner.finish()
    P = np.stack(poses)
    res = fit_pivot(P, min_poses=min_poses, min_orientation_spread=min_orientation_spread, bounds=bounds)
    path = Path(data_path)
    sha = save_fit_data(path, res.data_arrays())
    transform = CalibratedTransform(
        name=TransformName.T_FLANGE_TCP,
        matrix=res.T_flange_tcp(R_flange_tcp),
        method=CalibrationMethod.PIVOT,
        date=now if now is not None else datetime.now(timezone.utc),
        residuals=res.residuals,
        bounds=bounds,
        data_path=path,
        data_sha256=sha,
    )
    ses.say(
        f"T_flange_tcp: tip {np.round(res.tip_flange * 1e3, 3).tolist()} mm, residual RMS "
        f"{res.residuals.rms * 1e3:.3f} mm over {K} poses (orientation spread {res.orientation_spread:.3f})"
    )
    return PivotOutcome(transform=transform, result=res)
