"""Inverse kinematics of the flange pose (6-D) for calibration motions: damped least squares on ``log6``.

Pinocchio's documented DLS scheme: the error is ``log6(oMf⁻¹ · oMdes)`` (the desired pose seen from the current
flange frame, a 6-vector [m, rad]), the Jacobian the flange's LOCAL Jacobian mapped through ``Jlog6``; each
iteration solves ``(J Jᵀ + λ I) e`` and integrates the joint step. The 7th degree of freedom is used to stay
near the start configuration (null-space pull), and every iterate is clamped inside the joint limits shrunk by
a margin, so a solution never lies outside what the safety supervisor accepts.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from hardware.kinematics import RobotKinematics
from runtime.calibration_routines.errors import IKFailed

__all__ = ["solve_flange_ik"]

FloatArray = npt.NDArray[np.float64]


def solve_flange_ik(
    kin: RobotKinematics,
    T_base_flange: npt.ArrayLike,
    q0: npt.ArrayLike,
    *,
    margin: float = math.radians(5.0),
    tol_position: float = 1e-7,
    tol_rotation: float = 1e-7,
    max_iterations: int = 300,
    damping: float = 1e-8,
    null_gain: float = 0.1,
) -> FloatArray:
    """Joint positions [rad], shape (7,), that put ``link_ee`` at ``T_base_flange``, starting from ``q0``.

    Args:
        kin: the arm's kinematics (only its flange frame is used; the tool does not matter).
        T_base_flange: desired flange pose in the base frame, shape (4, 4) [m].
        q0: start configuration [rad], shape (7,) (normally the current setpoint).
        margin: distance kept from the joint position limits [rad].
        tol_position, tol_rotation: convergence tolerances [m], [rad].
        max_iterations: iteration cap.
        damping: λ of the damped least squares [-].
        null_gain: pull towards ``q0`` in the null space of the task [-].

    Raises:
        IKFailed: not converged within tolerance (unreachable, or only beyond the joint limits).
    """
    T = np.asarray(T_base_flange, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise IKFailed(math.inf, math.inf, (tol_position, tol_rotation), f"target must be a finite 4x4, got {T.shape}")
    model, data, fid = kin.model, kin.data, kin.flange_id
    q_start = np.array(q0, dtype=np.float64)
    lo = kin.q_lower + margin
    hi = kin.q_upper - margin
    if q_start.shape != (model.nq,) or not np.all(np.isfinite(q_start)):
        raise IKFailed(math.inf, math.inf, (tol_position, tol_rotation), f"q0 must be finite ({model.nq},)")
    q = np.clip(q_start, lo, hi)
    R = T[:3, :3]
    U, _, Vt = np.linalg.svd(R)
    oMdes = pin.SE3(U @ Vt, T[:3, 3].copy())
    err = np.full(6, math.inf)
    eye6 = np.eye(6)
    for _ in range(max_iterations):
        pin.framesForwardKinematics(model, data, q)
        iMd = data.oMf[fid].actInv(oMdes)
        err = np.asarray(pin.log6(iMd).vector, dtype=np.float64)
        if np.linalg.norm(err[:3]) < tol_position and np.linalg.norm(err[3:]) < tol_rotation:
            return q
        J = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL)
        J = -np.asarray(pin.Jlog6(iMd.inverse()), dtype=np.float64) @ J
        JJt = J @ J.T + damping * eye6
        v = -J.T @ np.linalg.solve(JJt, err)
        J_pinv = J.T @ np.linalg.inv(JJt)
        v += (np.eye(model.nv) - J_pinv @ J) @ (null_gain * (q_start - q))
        q = np.clip(np.asarray(pin.integrate(model, q, v), dtype=np.float64), lo, hi)
    raise IKFailed(
        float(np.linalg.norm(err[:3])),
        float(np.linalg.norm(err[3:])),
        (tol_position, tol_rotation),
        f"not converged in {max_iterations} iterations within the joint limits (margin {margin:.3f} rad)",
    )
