"""The supervisor's own kinematics: tool tip position and manipulability from a URDF string.

Independent of the executor's kinematics on purpose: the supervisor builds its own Pinocchio model from the
URDF text it is given and computes the tip of every setpoint itself.

Two implementations of the same numbers: Pinocchio's Python bindings (the reference) and the compiled kernel
``safety._check_kernel`` (the same Pinocchio algorithm on its C++ templates, rebuilt from a flat description
of the Python model, without the per-call binding overhead). The kernel is used when it imports and agrees
with the Python model at probe configurations across the joint ranges (tip within 1e-12 m, manipulability
within 1e-12 relative); otherwise the Python path is used and a warning logged. Either way every caller of
one instance — the supervisor's reference path and its fused pass alike — gets its numbers from one function.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from safety.errors import KinematicsError

try:
    from safety import _check_kernel
except ImportError as _e:  # not built: the Python path (said once per instance, see ToolKinematics)
    _check_kernel = None  # type: ignore[assignment]
    _KERNEL_IMPORT_ERROR = f"{type(_e).__name__}: {_e}"
else:
    _KERNEL_IMPORT_ERROR = ""

__all__ = ["ToolKinematics", "chain_description", "NATIVE_TIP_TOLERANCE", "NATIVE_W_TOLERANCE"]

FloatArray = npt.NDArray[np.float64]

_log = logging.getLogger(__name__)

NATIVE_TIP_TOLERANCE = 1e-12
"""[m] largest tip difference between the kernel and the Python model accepted at the probe configurations."""
NATIVE_W_TOLERANCE = 1e-12
"""[-] largest relative manipulability difference accepted at the probe configurations."""

_JOINT_TYPES = {"JointModelRX": 0, "JointModelRY": 1, "JointModelRZ": 2, "JointModelRevoluteUnaligned": 3}
_PROBES = 8
_PROBE_MAX_COND = 50.0  # probe only away from singularities, where both determinant routines keep their digits


def chain_description(model: pin.Model, frame_id: int) -> tuple[FloatArray, FloatArray]:
    """The flat description of a Pinocchio model that ``safety._check_kernel.Kinematics`` rebuilds.

    Args:
        model: a Pinocchio model whose joints are all RX, RY, RZ or RevoluteUnaligned.
        frame_id: index of the tool frame in ``model.frames``.

    Returns:
        ``joints`` float64 shape (n, 17): per joint ``[type, parent, ax, ay, az, R (9, row-major), t (3)]``
        (type 0 = RX, 1 = RY, 2 = RZ, 3 = RevoluteUnaligned about the axis; parent = parent joint index,
        0 = universe; R [-], t [m] = ``model.jointPlacements[i]``); ``frame`` float64 shape (13,):
        ``[parent joint, R (9), t [m] (3)]`` = ``model.frames[frame_id].placement``.

    Raises:
        KinematicsError: a joint of another type (its type and the supported ones named).
    """
    rows: list[list[float]] = []
    for i in range(1, model.njoints):
        joint = model.joints[i]
        name = joint.shortname()
        kind = _JOINT_TYPES.get(name)
        if kind is None:
            raise KinematicsError(
                f"joint {model.names[i]!r} is a {name}; the compiled kernel supports {sorted(_JOINT_TYPES)}"
            )
        axis = np.asarray(joint.extract().axis, dtype=np.float64) if kind == 3 else np.zeros(3)
        M = model.jointPlacements[i]
        rows.append([float(kind), float(model.parents[i]), *axis.tolist(), *M.rotation.ravel().tolist(),
                     *M.translation.tolist()])  # fmt: skip
    frame = model.frames[frame_id]
    P = frame.placement
    joints = np.array(rows, dtype=np.float64).reshape(-1, 17)
    frame_row = np.array([float(frame.parentJoint), *P.rotation.ravel().tolist(), *P.translation.tolist()])
    return joints, frame_row


class ToolKinematics:
    """Tip position and manipulability of one frame of a URDF arm.

    Args:
        urdf: URDF text (every joint 1-DoF).
        tcp_frame: name of the tool tip frame in the URDF (default ``"tcp"``).

    Attributes:
        native: True when the compiled kernel computes the numbers (see the module docstring).

    Not thread-safe (Pinocchio's ``Data`` is scratch memory, the kernel's too): one instance per thread.
    """

    def __init__(self, urdf: str, tcp_frame: str = "tcp") -> None:
        try:
            self._model = pin.buildModelFromXML(urdf)
        except Exception as e:  # pinocchio raises plain RuntimeError/ValueError
            raise KinematicsError(f"pinocchio could not build a model from the URDF: {e}") from e
        if self._model.nq != self._model.nv:
            raise KinematicsError(f"every joint must be 1-DoF (nq == nv), got nq={self._model.nq}, nv={self._model.nv}")
        if not self._model.existFrame(tcp_frame):
            names = [f.name for f in self._model.frames]
            raise KinematicsError(f"frame {tcp_frame!r} is not in the URDF; valid frames: {names}")
        self._data = self._model.createData()
        self._fid = self._model.getFrameId(tcp_frame)
        self.tcp_frame = tcp_frame
        self._n = int(self._model.nq)
        self._kernel: _check_kernel.Kinematics | None = None
        reason = self._load_kernel()
        if reason:
            _log.warning("ToolKinematics(%r): the Python Pinocchio path is used: %s", tcp_frame, reason)
        self.native = self._kernel is not None

    def _load_kernel(self) -> str:
        """Build and probe the kernel; '' when it is in use, else why not."""
        if _check_kernel is None:
            return f"the compiled kernel safety._check_kernel is not built ({_KERNEL_IMPORT_ERROR})"
        try:
            joints, frame = chain_description(self._model, self._fid)
            kernel = _check_kernel.Kinematics(joints, frame)
        except (KinematicsError, TypeError, ValueError, RuntimeError) as e:
            return f"the kernel cannot represent the model: {e}"
        disagreement = self._disagreement(kernel)
        if disagreement:
            return f"the kernel disagrees with the Python model: {disagreement}"
        self._kernel = kernel
        return ""

    def _disagreement(self, kernel: _check_kernel.Kinematics) -> str:
        """'' when the kernel reproduces the Python model at the probe configurations: seeded, uniform over the
        joint ranges (±π where a range is unbounded), away from singularities (cond(J) <= 50); else the first
        difference found."""
        lo = np.clip(np.asarray(self._model.lowerPositionLimit, dtype=np.float64), -math.pi, math.pi)
        hi = np.clip(np.asarray(self._model.upperPositionLimit, dtype=np.float64), -math.pi, math.pi)
        rng = np.random.default_rng(20261215)
        p = np.empty(3)
        probed = 0
        for _ in range(64 * _PROBES):
            if probed == _PROBES:
                break
            q = rng.uniform(lo, hi)
            J = pin.computeFrameJacobian(self._model, self._data, q, self._fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            if not np.linalg.cond(J) <= _PROBE_MAX_COND:
                continue
            probed += 1
            p_ref, w_ref = self._python_tip_and_manipulability(q)
            w = kernel.tip_and_manipulability(q, p)
            dp = float(np.max(np.abs(p - p_ref)))
            if not dp <= NATIVE_TIP_TOLERANCE:
                return f"tip differs by {dp:.3g} m (tolerance {NATIVE_TIP_TOLERANCE:g} m) at q={q.tolist()}"
            if not abs(w - w_ref) <= NATIVE_W_TOLERANCE * abs(w_ref):
                return f"manipulability {w!r} vs {w_ref!r} (relative {NATIVE_W_TOLERANCE:g}) at q={q.tolist()}"
            kernel.tip(q, p)
            dp = float(np.max(np.abs(p - self._python_tip(q))))
            if not dp <= NATIVE_TIP_TOLERANCE:
                return f"tip() differs by {dp:.3g} m (tolerance {NATIVE_TIP_TOLERANCE:g} m) at q={q.tolist()}"
        if probed < _PROBES:
            return f"only {probed} of {_PROBES} probe configurations away from singularities found"
        return ""

    @property
    def nq(self) -> int:
        """Number of joints."""
        return self._n

    @property
    def native_kinematics(self) -> _check_kernel.Kinematics | None:
        """The kernel's kinematics object in use (for the supervisor's fused pass), or None on the Python
        path."""
        return self._kernel

    def _as_q(self, q: FloatArray) -> FloatArray:
        """``q`` as a C-contiguous float64 vector of n values (any numeric array of n values; else raises
        TypeError / ValueError, as Pinocchio's bindings did)."""
        if not isinstance(q, np.ndarray):
            raise TypeError(f"q must be a numpy array of {self._n} joint positions [rad], got {type(q).__name__}")
        if q.size != self._n:
            raise ValueError(f"q must hold {self._n} joint positions [rad], got shape {q.shape}")
        return np.ascontiguousarray(q, dtype=np.float64).reshape(self._n)

    def tip_and_manipulability(self, q: FloatArray) -> tuple[FloatArray, float]:
        """Tip position in the base frame [m], shape (3,), and sqrt(det(J Jᵀ)) [-] of the 6×n tip Jacobian.

        One forward kinematics pass and one Jacobian (LOCAL_WORLD_ALIGNED). ``q`` [rad], shape (n,), must be
        finite (the caller checks): a NaN gives NaN results, never an exception. det <= 0 gives w = 0.
        """
        kernel = self._kernel
        if kernel is None:
            return self._python_tip_and_manipulability(q)
        p = np.empty(3)
        try:
            w = kernel.tip_and_manipulability(q, p)
        except (TypeError, ValueError):  # not a C-contiguous float64 (n,) array: convert, or raise as before
            w = kernel.tip_and_manipulability(self._as_q(q), p)
        return p, w

    def tip(self, q: FloatArray) -> FloatArray:
        """Tip position in the base frame [m], shape (3,), at joint positions ``q`` [rad], shape (n,)."""
        kernel = self._kernel
        if kernel is None:
            return self._python_tip(q)
        p = np.empty(3)
        try:
            kernel.tip(q, p)
        except (TypeError, ValueError):
            kernel.tip(self._as_q(q), p)
        return p

    def _python_tip_and_manipulability(self, q: FloatArray) -> tuple[FloatArray, float]:
        J = pin.computeFrameJacobian(self._model, self._data, q, self._fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        p = np.array(self._data.oMf[self._fid].translation, dtype=np.float64)
        det = float(np.linalg.det(J @ J.T))
        w = math.sqrt(det) if det > 0.0 else (0.0 if det <= 0.0 else math.nan)
        return p, w

    def _python_tip(self, q: FloatArray) -> FloatArray:
        pin.framesForwardKinematics(self._model, self._data, q)
        return np.array(self._data.oMf[self._fid].translation, dtype=np.float64)
