"""Resolved-rate control of the tool tip on Pinocchio: damped least squares with singularity-aware damping,
joint-limit avoidance in the null space and uniform velocity scaling; integrated to joint position setpoints.

Per cycle, at joint positions ``q`` [rad] (measured or last commanded) and the reference for the time
``t + dt`` at which ``q_next`` is meant to be reached:

1. one ``computeFrameJacobian`` gives the tip pose ``(p, R)`` and the 6×7 LOCAL_WORLD_ALIGNED Jacobian ``J``
   (rows: linear velocity [m/s], angular velocity [rad/s]);
2. the pose error is taken against the reference at ``t``, extrapolated back to first order:
   ``e_p = p_ref − v_ref·dt − p`` [m], ``e_R = log3(R_ref Rᵀ)`` [rad] (world-aligned axis-angle);
   twist ``ξ = [v_ref + Kp·e_p, ω_ref + Kr·e_R]``. With ``Kp = 1/dt`` this is the one-step (dead-beat) law
   ``p(q_next) ≈ p_ref``; smaller gains converge geometrically with ratio ``1 − Kp·dt`` per cycle;
3. Yoshikawa manipulability ``w = sqrt(det(J Jᵀ))``; damping (Nakamura & Hanafusa 1986, Chiaverini 1997)
   ``λ² = λ_floor² + λ_max²·(1 − (w/w0)²)`` for ``w < w0``, else ``λ_floor²``;
4. joint-limit avoidance (gradient projection, Liégeois 1977) with an activation band: with the normalised
   joint position ``x_i = (q_i − q_mid_i) / ((q_max_i − q_min_i)/2)`` (±1 at the limits),
   ``z_i = −k_null · sign(x_i) · max(|x_i| − ρ, 0) / (1 − ρ)`` [rad/s], i.e. ``z = −∇H`` for
   ``H = Σ k_null·h_i/(2(1 − ρ)) · max(|x_i| − ρ, 0)²`` (``h_i`` the half range). Zero inside the band
   ``|x| ≤ ρ`` (no null-space drift in normal operation), rising linearly to ``k_null`` at a limit: unlike the
   plain quadratic ``Σ x_i²``, joints near the middle do not pull against the one near its limit.
   ``z`` is projected into the null space of the damped inverse ``J# = Jᵀ(J Jᵀ + λ² I)⁻¹``:
   ``q̇ = J# ξ + (I − J# J) z = J#(ξ − J z) + z`` — one 6×6 solve;
5. uniform scaling: ``s = min(1, min_i q̇max_i / |q̇_i|)``, ``q̇ ← s·q̇`` (direction kept, so the tip
   stays on its path; the feedback term catches up afterwards). ``q̇max`` defaults to
   ``velocity_scale · v_max`` (data-sheet limits);
6. ``q_next = q + q̇·dt``.

Joint positions are not clamped here: a ``q_next`` outside the margins is the safety supervisor's to refuse.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pinocchio as pin
from scipy.linalg import lapack

from hardware.kinematics import RobotKinematics
from runtime.cell_config import SafetyLimitsConfig
from runtime.executor.errors import ExecutorError

__all__ = [
    "RateGains",
    "RateCommand",
    "ResolvedRateController",
    "joint_speed_bound",
]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_dpotrf = lapack.dpotrf  # Cholesky, upper
_dposv = lapack.dposv  # SPD solve


def _check(name: str, value: float, low: float, high: float, low_open: bool = False) -> None:
    ok = math.isfinite(value) and (value > low if low_open else value >= low) and value <= high
    if not ok:
        bracket = "(" if low_open else "["
        raise ExecutorError(f"{name} must be within {bracket}{low}, {high}], got {value!r}")


@dataclass(frozen=True)
class RateGains:
    """Gains of the resolved-rate controller.

    Attributes:
        kp: position feedback gain [1/s]; ``kp·dt`` must be in (0, 1].
        kr: orientation feedback gain [1/s]; ``kr·dt`` must be in [0, 1].
        lambda_max: damping at zero manipulability [-] (mixed m/rad units of the 6-D Jacobian).
        w0: manipulability below which damping starts [-]; the Med 7 at the sim home pose has w ≈ 0.088,
            the sim cell's supervisor refuses w < 0.02 (``safety.min_manipulability``).
        lambda_floor: damping applied everywhere [-] (keeps the 6×6 solve well posed).
        k_null: joint-limit avoidance speed requested at a joint limit [rad/s] (0 disables it).
        null_activation: ρ, fraction of the half range from the middle beyond which avoidance acts, in [0, 1).
        velocity_scale: fraction of the data-sheet joint speed limits the command may use, in (0, 1];
            default 0.45 = 90 % of the sim cell's ``safety.joint_velocity_scale`` (0.5).
    """

    kp: float = 20.0
    kr: float = 20.0
    lambda_max: float = 0.05
    w0: float = 0.03
    lambda_floor: float = 1e-4
    k_null: float = 0.3
    null_activation: float = 0.5
    velocity_scale: float = 0.45

    def __post_init__(self) -> None:
        _check("kp [1/s]", self.kp, 0.0, 1e4, low_open=True)
        _check("kr [1/s]", self.kr, 0.0, 1e4)
        _check("lambda_max", self.lambda_max, 0.0, 1.0)
        _check("w0", self.w0, 0.0, 1.0, low_open=True)
        _check("lambda_floor", self.lambda_floor, 0.0, 0.1)
        _check("k_null [rad/s]", self.k_null, 0.0, 10.0)
        _check("null_activation", self.null_activation, 0.0, 0.95)
        _check("velocity_scale", self.velocity_scale, 0.0, 1.0, low_open=True)


@dataclass(frozen=True)
class RateCommand:
    """One cycle's output of the controller.

    Attributes:
        q_next: joint position setpoint for ``t + dt`` [rad], shape (7,).
        qdot: joint velocity used [rad/s], shape (7,) (after scaling).
        manipulability: ``sqrt(det(J Jᵀ))`` at ``q`` [-].
        damping: λ [-] used in the damped least squares.
        scale: uniform velocity scale factor applied, in (0, 1].
        position_error: ``‖e_p‖`` [m] (reference at ``t`` minus tip position at ``q``).
        orientation_error: ``‖log3(R_ref Rᵀ)‖`` [rad].
    """

    q_next: npt.NDArray[np.float64]
    qdot: npt.NDArray[np.float64]
    manipulability: float
    damping: float
    scale: float
    position_error: float
    orientation_error: float

    def __post_init__(self) -> None:
        # Cheap on purpose (per-cycle path): shapes and one finiteness test.
        if self.q_next.shape != self.qdot.shape or self.q_next.ndim != 1:
            raise ExecutorError(
                f"q_next {self.q_next.shape} and qdot {self.qdot.shape} must be equal 1-D shapes"
            )
        total = (
            sum(self.q_next.tolist()) + sum(self.qdot.tolist()) + self.position_error + self.orientation_error
        )
        if not math.isfinite(total):
            raise ExecutorError(
                f"rate command not finite: q_next={self.q_next}, qdot={self.qdot}, "
                f"errors {self.position_error} m, {self.orientation_error} rad"
            )


def joint_speed_bound(
    kinematics: RobotKinematics, dt: float, safety: SafetyLimitsConfig, margin: float = 0.9
) -> npt.NDArray[np.float64]:
    """Per-joint speed bound for the controller that keeps every setpoint inside the supervisor's limits.

    ``margin · min(joint_velocity_scale · v_max, max_step / dt)``: both the joint speed limit and the
    per-setpoint step limit of the safety section, with a margin so that the supervisor is never the one that
    limits a nominal motion.

    Args:
        kinematics: gives the data-sheet ``v_max`` [rad/s], shape (7,).
        dt: control period [s].
        safety: the cell's safety limits.
        margin: in (0, 1].

    Returns:
        [rad/s], shape (7,), to pass as ``qdot_max``.
    """
    _check("margin", margin, 0.0, 1.0, low_open=True)
    _check("dt [s]", dt, 1e-4, 0.1)
    v = np.minimum(safety.joint_velocity_scale * kinematics.v_max, safety.max_step / dt)
    out: npt.NDArray[np.float64] = margin * v
    return out


class ResolvedRateController:
    """Resolved-rate tip controller (see the module docstring for the law).

    Args:
        kinematics: the arm with its tool (its Pinocchio model and a private ``Data`` are used).
        dt: control period [s], in [1e-4, 0.1].
        gains: controller gains.
        qdot_max: per-joint speed bound [rad/s], shape (7,); default ``gains.velocity_scale · v_max``. Pass a
            tighter bound to respect e.g. the supervisor's per-setpoint step (``max_step / dt``).

    Not thread-safe (owns Pinocchio scratch data).
    """

    def __init__(
        self,
        kinematics: RobotKinematics,
        dt: float,
        gains: RateGains | None = None,
        qdot_max: npt.ArrayLike | None = None,
    ) -> None:
        if not (math.isfinite(dt) and 1e-4 <= dt <= 0.1):
            raise ExecutorError(f"dt must be within [1e-4, 0.1] s, got {dt!r}")
        g = RateGains() if gains is None else gains
        if g.kp * dt > 1.0 or g.kr * dt > 1.0:
            raise ExecutorError(
                f"gains too high for dt={dt} s: kp·dt={g.kp * dt:.3g}, kr·dt={g.kr * dt:.3g}; "
                "each must be ≤ 1"
            )
        self.kinematics = kinematics
        self.dt = float(dt)
        self.gains = g
        self._model = kinematics.model
        self._data = self._model.createData()
        self._tcp = kinematics.tcp_id
        self.nq = int(self._model.nq)
        lo, hi = kinematics.q_lower, kinematics.q_upper
        self._q_mid = 0.5 * (lo + hi)
        self._inv_half = 2.0 / (hi - lo)
        self._rho = g.null_activation
        self._null_gain = -g.k_null / (1.0 - g.null_activation)
        if qdot_max is None:
            self.qdot_max = g.velocity_scale * kinematics.v_max
        else:
            qm = np.array(qdot_max, dtype=np.float64)
            if qm.shape != (self.nq,) or not np.all(np.isfinite(qm)) or np.any(qm <= 0.0):
                raise ExecutorError(f"qdot_max must be positive and finite with shape ({self.nq},), got {qm}")
            if np.any(qm > kinematics.v_max):
                raise ExecutorError(f"qdot_max {qm} exceeds the data-sheet limits {kinematics.v_max} rad/s")
            self.qdot_max = qm
        self._inv_qdot_max = 1.0 / self.qdot_max
        self._q_shape = (self.nq,)
        self._lam_floor2 = g.lambda_floor**2
        self._lam_max2 = g.lambda_max**2
        self._w0 = g.w0
        self._kp = float(g.kp)
        self._kr = float(g.kr)
        self._floor_eye = self._lam_floor2 * np.eye(6)
        # the activation band |x_i| <= ρ in joint space (x_i = (q_i − q_mid_i)/half_i): a cheap per-cycle
        # test of whether the null-space term can be non-zero (the term itself is computed from x exactly)
        half = 1.0 / self._inv_half
        self._band: list[tuple[float, float]] = list(
            zip((self._q_mid - self._rho * half).tolist(), (self._q_mid + self._rho * half).tolist(), strict=True)
        )

    def law_parameters(self) -> dict[str, float | npt.NDArray[np.float64]]:
        """The very numbers :meth:`step` computes with, named as the compiled kernel takes them: ``dt`` [s],
        ``kp``, ``kr`` [1/s], ``lambda_floor2``, ``lambda_max2``, ``w0``, ``rho`` [-], ``null_gain`` [rad/s],
        and per joint, shape (n,): ``q_mid`` [rad], ``inv_half`` [1/rad], ``band_lo``, ``band_hi`` [rad] (the
        null-space activation band), ``inv_qdot_max`` [s/rad]."""
        lo, hi = zip(*self._band, strict=True)
        return {
            "dt": self.dt,
            "kp": self._kp,
            "kr": self._kr,
            "lambda_floor2": self._lam_floor2,
            "lambda_max2": self._lam_max2,
            "w0": self._w0,
            "rho": self._rho,
            "null_gain": self._null_gain,
            "q_mid": self._q_mid,
            "inv_half": self._inv_half,
            "band_lo": np.array(lo),
            "band_hi": np.array(hi),
            "inv_qdot_max": self._inv_qdot_max,
        }

    def _check_q(self, q: npt.ArrayLike) -> npt.NDArray[np.float64]:
        qa = np.asarray(q, dtype=np.float64)
        if qa.shape != (self.nq,) or not math.isfinite(float(qa.sum())):
            raise ExecutorError(f"q must be finite with shape ({self.nq},) [rad], got {qa!r}")
        return qa

    def jacobian(self, q: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """The Jacobian the controller uses: tip, LOCAL_WORLD_ALIGNED, rows (v [m/s], ω [rad/s]), (6, 7)."""
        qa = self._check_q(q)
        return np.array(pin.computeFrameJacobian(self._model, self._data, qa, self._tcp, _LWA))

    def damping_squared(self, w: float) -> float:
        """λ² [-] for manipulability ``w`` [-]: rises from the floor as ``w`` falls below ``w0``."""
        lam2 = self._lam_floor2
        if w < self._w0:
            r = w / self._w0
            lam2 += self._lam_max2 * (1.0 - r * r)
        return lam2

    def null_space_velocity(self, q: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Unprojected joint-limit avoidance velocity ``z = −k_null ∇H(q)`` [rad/s], shape (7,)."""
        return self._null(self._check_q(q))

    def _null(self, q: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        x = (q - self._q_mid) * self._inv_half
        return self._null_gain * np.sign(x) * np.maximum(np.abs(x) - self._rho, 0.0)

    def step(
        self,
        q: npt.ArrayLike,
        p_ref: npt.NDArray[np.float64],
        v_ref: npt.NDArray[np.float64],
        R_ref: npt.NDArray[np.float64],
        omega_ref: npt.NDArray[np.float64] | None = None,
    ) -> RateCommand:
        """One control cycle.

        Args:
            q: joint positions at ``t`` [rad], shape (7,).
            p_ref: tip reference position at ``t + dt``, base frame [m], shape (3,).
            v_ref: tip reference velocity at ``t + dt`` [m/s], shape (3,).
            R_ref: reference tool orientation, base frame, shape (3, 3) (held constant during a motion).
            omega_ref: reference angular velocity [rad/s], shape (3,); zero when None.

        Returns:
            The command; ``q_next`` is the setpoint for ``t + dt``.

        Raises:
            ExecutorError: ``q`` not finite or wrongly shaped, or a non-finite result (fail closed).
        """
        qa = np.asarray(q, dtype=np.float64)
        if qa.shape != self._q_shape:
            raise ExecutorError(f"q must be finite with shape ({self.nq},) [rad], got shape {qa.shape}")
        model, data, tcp = self._model, self._data, self._tcp
        dt = self.dt
        J = pin.computeFrameJacobian(model, data, qa, tcp, _LWA)  # forward kinematics + tip Jacobian, one call
        M = data.oMf[tcp]  # updated by computeFrameJacobian
        e_p = p_ref - v_ref * dt - M.translation
        e_r = pin.log3(R_ref @ M.rotation.T)
        # the twist from Python floats (the same IEEE operations as numpy's element-wise ones, without the
        # per-call overhead of five small-array operations and two slice assignments)
        ex, ey, ez = e_p.tolist()
        rx, ry, rz = e_r.tolist()
        vx, vy, vz = v_ref.tolist()
        kp, kr = self._kp, self._kr
        if omega_ref is None:
            tw = np.array((vx + kp * ex, vy + kp * ey, vz + kp * ez, kr * rx, kr * ry, kr * rz))
        else:
            ox, oy, oz = np.asarray(omega_ref, dtype=np.float64).tolist()
            tw = np.array((vx + kp * ex, vy + kp * ey, vz + kp * ez, ox + kr * rx, oy + kr * ry, oz + kr * rz))
        A = J @ J.T
        # Manipulability from the Cholesky factor of J Jᵀ: w = sqrt(det) = Π diag(U). LAPACK directly: the
        # numpy.linalg wrappers cost ~5 µs each on 6×6 (benchmarks/executor_cycle_cost.py).
        U, info = _dpotrf(A)
        w = math.prod(U.ravel()[::7].tolist()) if info == 0 else 0.0
        if w < self._w0:
            lam2 = self.damping_squared(w)
            A.ravel()[::7] += lam2
        else:
            lam2 = self._lam_floor2
            A += self._floor_eye
        outside = False
        for qi, (lo, hi) in zip(qa.tolist(), self._band, strict=True):
            if not lo <= qi <= hi:
                outside = True
                break
        if outside:
            x = (qa - self._q_mid) * self._inv_half
            ax = np.abs(x)
            z = self._null_gain * np.sign(x) * np.maximum(ax - self._rho, 0.0)
            _, y, info = _dposv(A, tw - J @ z)
            qdot = J.T @ y + z
        else:  # every joint inside the band: no null-space term
            _, y, info = _dposv(A, tw)
            qdot = J.T @ y
        if info != 0:  # only reachable with lambda_floor = 0 at an exact singularity
            raise ExecutorError(f"singular J Jᵀ + λ² I at q={qa.tolist()} (w={w:.3g}, λ²={lam2:.3g})")
        # Uniform scaling, inlined: the semantics of safety.clamps.scale_to_velocity_limits (checked equal in
        # tests) at a fraction of its per-call validation cost; a non-finite qdot fails in RateCommand.
        ratio = max(map(abs, (qdot * self._inv_qdot_max).tolist()))
        s = 1.0
        if ratio > 1.0:
            s = 1.0 / ratio
            qdot *= s
        try:
            return RateCommand(
                q_next=qa + qdot * dt,
                qdot=qdot,
                manipulability=w,
                damping=math.sqrt(lam2),
                scale=s,
                position_error=math.hypot(ex, ey, ez),
                orientation_error=math.hypot(rx, ry, rz),
            )
        except ExecutorError as e:  # fail closed, naming the input that was not finite
            raise ExecutorError(self._diagnose(qa, p_ref, v_ref, R_ref, omega_ref)) from e

    def _diagnose(self, q: npt.NDArray[np.float64], *refs: npt.NDArray[np.float64] | None) -> str:
        names = ("p_ref [m]", "v_ref [m/s]", "R_ref", "omega_ref [rad/s]")
        if not np.all(np.isfinite(q)):
            return f"q must be finite with shape ({self.nq},) [rad], got {q.tolist()}"
        for name, r in zip(names, refs, strict=True):
            if r is not None and not np.all(np.isfinite(r)):
                return f"{name} must be finite, got {np.asarray(r).tolist()}"
        return f"rate command not finite at q={q.tolist()}"
