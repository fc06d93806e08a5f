"""The bare Ruckig and Pinocchio calls the executor benchmarks compare the control cycle against.

Shared by ``executor_loop.py`` (back to back and paced like the loop) and ``executor_cycle_cost.py``, so
that every ratio they print has the same denominator.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import ruckig
from scipy.linalg import lapack

__all__ = ["BarePinocchio", "BareRuckig7"]

_TWIST = (0.01, -0.01, 0.005, 0.0, 0.0, 0.0)  # [m/s, rad/s] a small tip twist, base frame


class BarePinocchio:
    """The Pinocchio work of one resolved-rate step, bare: ``computeJointJacobians`` +
    ``updateFramePlacements`` + ``getFrameJacobian`` (LOCAL_WORLD_ALIGNED) and the 6×6 damped least-squares
    solve ``Jᵀ (J Jᵀ + λ² I)⁻¹ twist``.

    Args:
        model: the arm's Pinocchio model (a private ``Data`` is made).
        frame_id: the tool-tip frame.
        damping: λ² of the solve.
    """

    def __init__(self, model: pin.Model, frame_id: int, damping: float = 1e-4) -> None:
        self._model = model
        self._data = model.createData()
        self._frame = frame_id
        self._reg = damping * np.eye(6)
        self._twist = np.array(_TWIST)
        self._lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """Joint velocities [rad/s], shape (7,), for the fixed twist at joints ``q`` [rad], shape (7,)."""
        model, data = self._model, self._data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J = pin.getFrameJacobian(model, data, self._frame, self._lwa)
        _, y, _ = lapack.dposv(J @ J.T + self._reg, self._twist)
        return J.T @ y


class BareRuckig7:
    """A 7-DoF Ruckig whose every :meth:`new_target` computes a trajectory (FACTS: ≈ 20 µs), from rest at 0
    rad to one of 64 seeded random targets in [-1, 1] rad, under 1 rad/s, 5 rad/s², 50 rad/s³."""

    def __init__(self, dt: float, rng: np.random.Generator) -> None:
        self._otg = ruckig.Ruckig(7, dt)
        self._inp, self._out = ruckig.InputParameter(7), ruckig.OutputParameter(7)
        self._inp.current_position = [0.0] * 7
        self._inp.max_velocity = [1.0] * 7
        self._inp.max_acceleration = [5.0] * 7
        self._inp.max_jerk = [50.0] * 7
        self._targets = rng.uniform(-1.0, 1.0, (64, 7)).tolist()
        self._inp.target_position = self._targets[0]

    def new_target(self, k: int) -> ruckig.Result:
        """Aim at target ``k`` (mod 64) and update once: a trajectory calculation."""
        self._inp.target_position = self._targets[k % 64]
        return self.sample()

    def sample(self) -> ruckig.Result:
        """One update toward the current target (only sampling when the target is unchanged)."""
        res = self._otg.update(self._inp, self._out)
        self._out.pass_to_input(self._inp)
        return res

    def restart_if_finished(self, res: ruckig.Result) -> None:
        """Back to rest at 0 rad once a target was reached, so that the next targets are computed anew."""
        if res == ruckig.Result.Finished:
            self._inp.current_position = [0.0] * 7
            self._inp.current_velocity = [0.0] * 7
            self._inp.current_acceleration = [0.0] * 7
