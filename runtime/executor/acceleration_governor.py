"""The joint acceleration governor between the resolved-rate controller and the supervisor."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from runtime.executor.errors import ExecutorError

__all__ = ["JointAccelerationGovernor"]

FloatArray = npt.NDArray[np.float64]


class JointAccelerationGovernor:
    """Bounds the joint acceleration between consecutive setpoints of the executor's sources.

    The resolved-rate controller limits joint *speed* by uniform scaling but not acceleration; where the
    scaling switches on or off — close to a singularity, where the joint speed a Cartesian motion needs grows
    — the commanded joint velocity can change by more than the supervisor's acceleration limit allows in one
    cycle, and the supervisor would stop the arm. The governor scales the change of joint velocity uniformly
    so that no joint accelerates faster than ``a_max``: ``v = v_prev + s·(v_des − v_prev)``, ``s ≤ 1``; the
    tip then lags its reference briefly and the controller's feedback catches up.

    With ``a_max`` well below the supervisor's limit and the controller's speed bound at 90 % of the
    supervisor's, the supervisor's stoppability bound ``|v| + a²/(2·j) < v_limit`` also holds.

    Args:
        a_max: joint acceleration bound [rad/s²], shape (7,) or scalar, > 0.
        dt: control period [s].
    """

    def __init__(self, a_max: npt.ArrayLike, dt: float) -> None:
        a = np.broadcast_to(np.asarray(a_max, dtype=np.float64), (7,)).copy()
        if not (np.all(np.isfinite(a)) and np.all(a > 0.0)):
            raise ExecutorError(f"governor a_max must be finite and > 0 rad/s², got {a.tolist()}")
        a.setflags(write=False)
        self.a_max = a
        """[rad/s²] per joint, shape (7,)."""
        self._inv_dv = 1.0 / (a * dt)
        self._inv_dv.setflags(write=False)
        self.dt = float(dt)
        self._q_out: FloatArray | None = None
        self._q_out_list: list[float] | None = None  # _q_out.tolist(): the "is q_cmd my output" test
        self._v = np.zeros(7)
        self._zero = np.zeros(7)
        self._zero.setflags(write=False)

    @property
    def inverse_step(self) -> FloatArray:
        """1 / (a_max·dt) [s/rad] per joint, shape (7,): the bound's scale on a change of joint velocity (what
        :meth:`__call__` multiplies by; read-only)."""
        return self._inv_dv

    def __call__(self, q_cmd: FloatArray, q_next: FloatArray) -> FloatArray:
        """The governed setpoint [rad], shape (7,), from the last commanded ``q_cmd`` and the wanted one.

        The previous velocity is the governor's own last output when ``q_cmd`` is that output, else zero
        (a motion starting from rest).
        """
        dt = self.dt
        last = self._q_out_list
        # np.array_equal semantics (NaN never equal) for a fraction of its cost
        v_prev = self._v if last is not None and last == q_cmd.tolist() else self._zero
        v_des = (q_next - q_cmd) / dt
        dv = v_des - v_prev
        r = max(map(abs, (dv * self._inv_dv).tolist()))
        if r > 1.0:
            v = v_prev + dv / r
            out: FloatArray = q_cmd + v * dt
        else:
            v = v_des
            out = q_next
        self._q_out = out
        self._q_out_list = out.tolist()
        self._v = v
        return out
