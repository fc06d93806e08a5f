"""Type stub of the compiled kernel ``runtime.executor._rate_kernel`` (source ``runtime/executor/rate_kernel.cpp``).

Every array argument is a buffer (typed here as a float64 numpy array): C-contiguous and, for outputs,
writable (else TypeError); float64 with exactly the stated number of values (else ValueError) — the count is
checked, not the shape: a (9,) ``R_ref`` is read row-major as (3, 3). The Python reference is
:mod:`runtime.executor.resolved_rate` + :mod:`runtime.executor.acceleration_governor`;
:func:`runtime.executor.rate_kernel.native_rate_step` checks the two agree before the kernel is used.
"""

import numpy as np
import numpy.typing as npt

_F64 = npt.NDArray[np.float64]

class RateKernel:
    """One resolved-rate step plus the joint acceleration governor, for a serial arm.

    Args (the scalars and arrays by name; a missing, extra or mistyped one: TypeError / ValueError):
        joints: float64 (n, 17), the chain description of :func:`safety.tool_kinematics.chain_description`.
        frame: float64 (13,), the tool frame of the same description.
        dt: control period [s]; kp, kr: position and orientation feedback gains [1/s];
        lambda_floor2, lambda_max2: squared damping floor and maximum [-]; w0: the manipulability below which
            damping rises [-]; rho: the null-space activation fraction of each joint's half range [-];
            null_gain [rad/s]: the joint-limit null-space gain;
        q_mid [rad], inv_half [1/rad], band_lo, band_hi [rad], inv_qdot_max [s/rad]: per joint, shape (n,);
        inv_dv: the governor's inverse velocity step per joint [s/rad], shape (n,).
    """

    def __init__(self, joints: _F64, frame: _F64, **law: float | _F64) -> None: ...  # also positional, in order
    @property
    def nq(self) -> int:
        """Number of joints n."""
    def step(self, q_cmd: _F64, p_ref: _F64, v_ref: _F64, R_ref: _F64, out: _F64, /) -> float:
        """The governed setpoint [rad] into ``out`` (n,) from the commanded joints ``q_cmd`` [rad] (n,), the
        reference position ``p_ref`` [m] (3,), velocity ``v_ref`` [m/s] (3,) and orientation ``R_ref`` (3, 3);
        returns the commanded position error [m] (>= 0), -1.0 for a non-finite input or result, -2.0 for a
        singular damped system (a NaN that reaches the factorisation can also give -2.0)."""
    def reset(self) -> None:
        """Forget the governor's last output (the next step starts from rest)."""
