"""Type stub of the compiled kernel ``safety._check_kernel`` (source ``safety/check_kernel.cpp``).

Every array argument is a buffer (typed here as a float64 numpy array): float64, C-contiguous, of exactly
the stated shape (TypeError for a non-buffer or another dtype, ValueError for another shape, a non-contiguous
or — outputs — a read-only one).
"""

import numpy as np
import numpy.typing as npt

_F64 = npt.NDArray[np.float64]

class Kinematics:
    """A serial arm's tool tip and manipulability on Pinocchio's C++ templates.

    Args:
        joints: float64 (n, 17), per joint ``[type, parent, ax, ay, az, R (9, row-major), t [m] (3)]``;
            type 0 = RX, 1 = RY, 2 = RZ, 3 = revolute about the unit axis; parent 0 = universe.
        frame: float64 (13,), ``[parent joint, R (9), t [m] (3)]`` of the tool frame.
    """

    def __init__(self, joints: _F64, frame: _F64) -> None: ...
    @property
    def nq(self) -> int:
        """Number of joints n."""
    def tip(self, q: _F64, p_out: _F64, /) -> None:
        """The tool tip [m] at joints q [rad] (n,) into p_out (3,)."""
    def tip_and_manipulability(self, q: _F64, p_out: _F64, /) -> float:
        """The tip [m] into p_out (3,); returns sqrt(det(J Jᵀ)) [-] (det <= 0 → 0.0, NaN → NaN)."""

class FusedCheck:
    """``FusedRunningCheck.joints`` + ``.cartesian`` + the tip and manipulability in one call.

    Args:
        kinematics: the arm (the very object the reference path computes the tip with).
        joint_bounds: float64 (n, 12), per joint (lower, upper, v_max, a_max, max_step, a_stop, 2·j,
            2·a_stop, j, v_bound, lower_slack, upper_slack) [rad, rad/s, rad/s², rad/s³].
        timing: float64 (4,), (dt [s], dt·dt [s²], 0.5·dt [s], max_tracking [rad]).
        cartesian: float64 (17,), (R_box_base (9), t_base_box [m] (3), half extents − margin [m] (3),
            tool speed bound [m/s], w_min [-]).
    """

    def __init__(self, kinematics: Kinematics, joint_bounds: _F64, timing: _F64, cartesian: _F64) -> None: ...
    @property
    def n(self) -> int:
        """Number of joints n."""
    @property
    def kinematics(self) -> Kinematics:
        """The kinematics the pass computes the tip with."""
    def running(
        self,
        q: _F64,
        q1: _F64,
        q2: _F64,
        q_meas: _F64 | None,
        p1: _F64,
        v_est: _F64,
        a_fd: _F64,
        p: _F64,
        /,
    ) -> float | None:
        """The fused RUNNING pass: q, q1, q2 [rad] (n,), q_meas [rad] (n,) or None (no tracking check), p1 [m]
        (3,). Returns the manipulability w [-] when every check passes with nothing to report (then v_est
        [rad/s] (n,), a_fd [rad/s²] (n,) and the tip p [m] (3,) are written), None for "don't know" (the
        outputs are then unspecified)."""
