"""The compiled resolved-rate step (``runtime.executor._rate_kernel``, ``rate_kernel.cpp``): one call per
control cycle for :meth:`ResolvedRateController.step` followed by :class:`JointAccelerationGovernor`.

The Python classes stay the reference. :func:`native_rate_step` builds the kernel from a controller and a
governor (their Pinocchio model, gains and bounds) and accepts it only after it reproduced them to 1e-12 rad
on probe steps that exercise every branch: the floor damping, the singularity damping, the null-space term,
the uniform velocity scaling and the governor's acceleration bound. A kernel that is missing (not built) or
that disagrees is not used: the caller keeps the Python path, and a warning says why (the Python path is
the same law, only slower; the tests require the kernel).
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from runtime.executor.acceleration_governor import JointAccelerationGovernor
from runtime.executor.errors import ExecutorError
from runtime.executor.resolved_rate import ResolvedRateController
from safety import KinematicsError
from safety.tool_kinematics import chain_description

__all__ = ["PARITY_TOLERANCE", "NativeRateStep", "native_rate_step"]

FloatArray = npt.NDArray[np.float64]

PARITY_TOLERANCE = 1e-12
"""[rad] the kernel's setpoints must equal the Python reference's within this on every probe step."""

try:  # the compiled module is built by `pip install` (setup.py); absent in a source tree that was not built
    from runtime.executor import _rate_kernel
except ImportError as e:  # pragma: no cover - exercised only without a build
    _rate_kernel = None  # type: ignore[assignment]  # checked before every use (NativeRateStep)
    _IMPORT_ERROR: str = (
        "no compiled module runtime/executor/_rate_kernel*.so next to rate_kernel.py"
        if importlib.util.find_spec("runtime.executor._rate_kernel") is None
        else f"{type(e).__name__}: {e}"
    )
else:
    _IMPORT_ERROR = ""


@dataclass(frozen=True)
class _Probe:
    q: tuple[float, ...]
    dp: tuple[float, float, float]  # [m] reference offset from the tip
    v: tuple[float, float, float]  # [m/s]


class NativeRateStep:
    """The kernel with the controller's diagnostics: :meth:`step` = controller step + governor.

    Args:
        controller: the reference controller (its model, gains, speed bound and ``dt``).
        governor: the reference governor (its acceleration bound; its state is not shared: the kernel keeps
            its own).

    Raises:
        ExecutorError: the kernel is not built, or refused the description (naming why).
    """

    def __init__(self, controller: ResolvedRateController, governor: JointAccelerationGovernor) -> None:
        if _rate_kernel is None:
            raise ExecutorError(f"the compiled rate kernel is not built ({_IMPORT_ERROR}); run pip install")
        if abs(governor.dt - controller.dt) > 1e-15:
            raise ExecutorError(f"governor dt {governor.dt} s != controller dt {controller.dt} s")
        kin = controller.kinematics
        try:  # the description format both kernels read (the supervisor's own, checked by its own probes)
            joints, frame = chain_description(kin.model, kin.tcp_id)
        except KinematicsError as e:
            raise ExecutorError(f"the rate kernel cannot represent the arm: {e}") from e
        try:  # the controller's and the governor's own numbers, not a second derivation of them
            self._k = _rate_kernel.RateKernel(
                joints, frame, **controller.law_parameters(), inv_dv=governor.inverse_step
            )
        except (TypeError, ValueError) as e:
            raise ExecutorError(f"the rate kernel refused the controller's model: {e}") from e
        self.controller = controller
        self._n = int(kin.model.nq)

    def reset(self) -> None:
        """Forget the governor's last output: the next step starts from rest."""
        self._k.reset()

    def step(
        self, q_cmd: FloatArray, p_ref: FloatArray, v_ref: FloatArray, R_ref: FloatArray
    ) -> tuple[FloatArray, float]:
        """(governed setpoint [rad] shape (7,), commanded position error [m]) for the reference ``p_ref`` [m],
        ``v_ref`` [m/s] (float64, shape (3,)) and the orientation ``R_ref`` (C-contiguous float64 (3, 3)).

        Raises:
            ExecutorError: a non-finite input or result, a singular damped system, or a wrong array (fail
                closed; the message names the input, as the Python controller's does).
        """
        out = np.empty(self._n)
        try:
            e = self._k.step(q_cmd, p_ref, v_ref, R_ref, out)
        except (TypeError, ValueError) as err:
            raise ExecutorError(f"rate kernel: {err}") from err
        if e >= 0.0:
            return out, e
        qa = np.asarray(q_cmd, dtype=np.float64)
        if e == -2.0:
            raise ExecutorError(f"singular J Jᵀ + λ² I at q={qa.tolist()}")
        raise ExecutorError(self.controller._diagnose(qa, p_ref, v_ref, R_ref, None))


def _probes(controller: ResolvedRateController) -> list[_Probe]:
    kin = controller.kinematics
    lo, hi = kin.q_lower, kin.q_upper
    mid = 0.5 * (lo + hi)
    near_limit = mid + 0.93 * (hi - mid) * np.array([1, -1, 1, -1, 1, -1, 1])[: kin.model.nq]
    home = np.array([0.0, 0.7034, 0.0, -1.7907, 0.0, 0.6475, 0.0])[: kin.model.nq]
    stretched = np.zeros(kin.model.nq)
    stretched[1] = 0.05  # close to the straight-arm singularity: the damping rises
    return [
        _Probe(tuple(home.tolist()), (0.001, -0.0005, 0.0008), (0.02, -0.01, 0.015)),
        _Probe(tuple(home.tolist()), (0.05, 0.04, -0.03), (0.5, 0.4, -0.3)),  # fast: the scaling and governor
        _Probe(tuple(near_limit.tolist()), (0.0005, 0.0005, -0.0005), (0.0, 0.01, 0.0)),  # null-space term
        _Probe(tuple(stretched.tolist()), (0.002, 0.0, -0.001), (0.01, 0.0, 0.0)),  # singularity damping
    ]


def native_rate_step(
    controller: ResolvedRateController, governor: JointAccelerationGovernor
) -> tuple[NativeRateStep | None, str]:
    """(the kernel, "") when it is built and reproduces the Python controller + governor on the probes;
    (None, why) otherwise. Each probe runs three chained steps (the governor's memory included)."""
    try:
        native = NativeRateStep(controller, governor)
    except ExecutorError as e:
        return None, str(e)
    reference_gov = JointAccelerationGovernor(governor.a_max, governor.dt)
    tip_data = controller.kinematics.model.createData()
    model, tcp = controller.kinematics.model, controller.kinematics.tcp_id
    worst = 0.0  # [rad] setpoints
    worst_e = 0.0  # [m] commanded position errors
    try:
        for probe in _probes(controller):
            q_ref = np.array(probe.q)
            q_nat = q_ref.copy()
            pin.framesForwardKinematics(model, tip_data, q_ref)
            M = tip_data.oMf[tcp]
            R = np.ascontiguousarray(M.rotation, dtype=np.float64)
            p = np.array(M.translation) + np.array(probe.dp)
            v = np.array(probe.v)
            for _ in range(3):
                cmd = controller.step(q_ref, p, v, R)
                q_ref_next = reference_gov(q_ref, cmd.q_next)
                q_nat_next, e_nat = native.step(q_nat, p, v, R)
                # np.maximum, not max(): a NaN difference must survive to the comparison below
                worst = float(np.maximum(worst, np.abs(q_ref_next - q_nat_next).max()))
                worst_e = float(np.maximum(worst_e, abs(e_nat - cmd.position_error)))
                q_ref, q_nat = q_ref_next, q_nat_next
                p = p + v * controller.dt
    except ExecutorError as err:  # either side refused a probe: the two do not agree
        return None, f"the rate kernel could not be compared on its probes: {err}"
    native.reset()
    if not (worst <= PARITY_TOLERANCE and worst_e <= PARITY_TOLERANCE):  # NaN fails too
        return None, (
            f"the rate kernel differs from the Python controller by {worst:.3g} rad in the setpoint and "
            f"{worst_e:.3g} m in the position error (tolerance {PARITY_TOLERANCE} each)"
        )
    return native, ""
