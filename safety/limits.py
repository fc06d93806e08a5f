"""The limits the supervisor enforces: joint limits, the workspace box, and the whole set of safety limits.

All are frozen dataclasses validated at construction (finite, ordered, positive); an invalid value raises
:class:`~safety.errors.LimitsError` naming the field, the value and the bound. Arrays are stored as
read-only float64 copies. Units are SI: [rad], [rad/s], [rad/s²], [rad/s³], [m], [m/s], [s].
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from safety.errors import LimitsError
from safety.numeric import as_float, real_array, safe_repr

__all__ = [
    "COMMANDING_ACTIVE",
    "CONNECTION_GOOD",
    "CONNECTION_EXCELLENT",
    "DEFAULT_STOP_JERK",
    "JointLimits",
    "WorkspaceBox",
    "SafetyLimits",
    "joint_limits_from_urdf",
]

COMMANDING_ACTIVE = 4
"""FRI ``ESessionState`` value of COMMANDING_ACTIVE (the only state in which commands are accepted)."""

CONNECTION_GOOD = 2
"""FRI ``EConnectionQuality`` value of GOOD (POOR 0, FAIR 1, GOOD 2, EXCELLENT 3): commanding needs GOOD or
better."""

CONNECTION_EXCELLENT = 3
"""FRI ``EConnectionQuality`` value of EXCELLENT, the highest: a larger value is no FRI quality at all."""

DEFAULT_STOP_JERK = 50.0
"""Default joint jerk of the supervisor's stop and of its stoppability check [rad/s³].

With the default 5 rad/s² acceleration the deceleration ramps up in 0.1 s: gentle on the tissue contact, and
a stop from 0.5 rad/s takes ≈ 0.2 s over ≈ 0.05 rad. Configurable per joint in :class:`JointLimits`.
"""

FloatArray = npt.NDArray[np.float64]


def _vector(name: str, value: object, n: int | None = None) -> FloatArray:
    """``value`` as a read-only finite float64 vector; a scalar is broadcast to ``n`` entries."""
    arr = real_array(value)  # text ("0.5" parses) and bools (True is 1.0) are not limits
    if arr is None:
        raise LimitsError(f"{name} must be numeric, got {safe_repr(value)}")
    if arr.ndim == 0 and n is not None:
        arr = np.full(n, float(arr))
    if arr.ndim != 1 or arr.size == 0 or (n is not None and arr.shape != (n,)):
        want = "a non-empty vector" if n is None else f"shape ({n},) or a scalar"
        raise LimitsError(f"{name} must be {want}, got shape {arr.shape}: {safe_repr(value)}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise LimitsError(f"{name}[{bad[0]}] must be finite, got {arr[bad[0]]}")
    arr.setflags(write=False)
    return arr


def _positive(name: str, arr: FloatArray) -> None:
    bad = np.flatnonzero(~(arr > 0.0))
    if bad.size:
        raise LimitsError(f"{name}[{bad[0]}] must be > 0, got {arr[bad[0]]}")


def _positive_scalar(name: str, value: float, *, allow_zero: bool = False) -> float:
    v = as_float(value)  # not a real number (a bool, a str, an int too large): NaN, refused below
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise LimitsError(f"{name} must be a finite number {bound}, got {safe_repr(value)}")
    return v


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits of the arm. Scalars given for ``v_max``, ``a_max``, ``j_max``, ``max_step`` are
    broadcast to every joint.

    Attributes:
        q_min: raw lower position limits [rad], shape (n,).
        q_max: raw upper position limits [rad], shape (n,).
        v_max: velocity limits [rad/s], shape (n,), > 0.
        a_max: acceleration limits [rad/s²], shape (n,), > 0.
        max_step: largest change between two consecutive setpoints [rad], shape (n,), > 0.
        j_max: jerk of the stop and of the stoppability check [rad/s³], shape (n,), > 0
            (default :data:`DEFAULT_STOP_JERK`).
        margin: distance kept from the raw position limits [rad], >= 0.
        lower: ``q_min + margin`` [rad], shape (n,) — the bound actually enforced.
        upper: ``q_max - margin`` [rad], shape (n,) — the bound actually enforced.
        n: number of joints.
    """

    q_min: FloatArray
    q_max: FloatArray
    v_max: FloatArray
    a_max: FloatArray
    max_step: FloatArray
    j_max: FloatArray = field(default_factory=lambda: np.asarray(DEFAULT_STOP_JERK))
    margin: float = 0.0
    lower: FloatArray = field(init=False, repr=False, compare=False)
    upper: FloatArray = field(init=False, repr=False, compare=False)
    n: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        q_min = _vector("q_min", self.q_min)
        n = q_min.size
        q_max = _vector("q_max", self.q_max, n)
        margin = _positive_scalar("margin", self.margin, allow_zero=True)
        fields = {"q_min": q_min, "q_max": q_max}
        for name in ("v_max", "a_max", "max_step", "j_max"):
            arr = _vector(name, getattr(self, name), n)
            _positive(name, arr)
            fields[name] = arr
        lower = q_min + margin
        upper = q_max - margin
        bad = np.flatnonzero(~(lower < upper))
        if bad.size:
            i = int(bad[0])
            raise LimitsError(
                f"joint {i}: q_min + margin ({q_min[i]} + {margin} rad) must be < q_max - margin "
                f"({q_max[i]} - {margin} rad)"
            )
        lower.setflags(write=False)
        upper.setflags(write=False)
        for name, arr in fields.items():
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "margin", margin)
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)
        object.__setattr__(self, "n", n)


def _rigid(name: str, value: object) -> FloatArray:
    T = real_array(value)
    if T is None:
        raise LimitsError(f"{name} must be a numeric 4x4 matrix, got {safe_repr(value)}")
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise LimitsError(f"{name} must be a finite 4x4 matrix, got shape {T.shape}: {safe_repr(value)}")
    R = T[:3, :3]
    err = float(np.max(np.abs(R @ R.T - np.eye(3))))
    if err > 1e-6 or np.linalg.det(R) <= 0.0:
        raise LimitsError(f"{name}: rotation block is not a proper rotation (|R Rᵀ - I| = {err:.2e} > 1e-6)")
    if not np.allclose(T[3], (0.0, 0.0, 0.0, 1.0), atol=1e-12):
        raise LimitsError(f"{name}: last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    T.setflags(write=False)
    return T


@dataclass(frozen=True)
class WorkspaceBox:
    """An oriented box the tool tip must stay inside.

    Attributes:
        T_base_box: pose of the box centre frame in the base frame [m], shape (4, 4), rigid.
        half_extents: half side lengths along the box axes [m], shape (3,), > 0.
    """

    T_base_box: FloatArray
    half_extents: FloatArray
    R_box_base: FloatArray = field(init=False, repr=False, compare=False)
    t_base_box: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        T = _rigid("T_base_box", self.T_base_box)
        h = _vector("half_extents", self.half_extents, 3)
        _positive("half_extents", h)
        R_box_base = np.ascontiguousarray(T[:3, :3].T)
        t = np.ascontiguousarray(T[:3, 3])
        R_box_base.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "T_base_box", T)
        object.__setattr__(self, "half_extents", h)
        object.__setattr__(self, "R_box_base", R_box_base)
        object.__setattr__(self, "t_base_box", t)

    @classmethod
    def from_corners(
        cls,
        lo: npt.ArrayLike,
        hi: npt.ArrayLike,
        T_base_frame: npt.ArrayLike | None = None,
    ) -> WorkspaceBox:
        """The box ``lo <= p <= hi`` (per axis) in a frame given by ``T_base_frame`` (e.g. ``T_base_task``).

        Args:
            lo: minimum corner in that frame [m], shape (3,).
            hi: maximum corner in that frame [m], shape (3,), each entry > ``lo``.
            T_base_frame: pose of that frame in the base frame [m], shape (4, 4); identity when None.
        """
        lo_v = _vector("lo", lo, 3)
        hi_v = _vector("hi", hi, 3)
        bad = np.flatnonzero(~(lo_v < hi_v))
        if bad.size:
            i = int(bad[0])
            raise LimitsError(f"workspace corner axis {'xyz'[i]}: lo {lo_v[i]} m must be < hi {hi_v[i]} m")
        T_frame = _rigid("T_base_frame", np.eye(4) if T_base_frame is None else T_base_frame)
        T_frame_box = np.eye(4)
        centre = 0.5 * (lo_v + hi_v)
        T_frame_box[:3, 3] = centre
        # the half-extents as the very differences contains() computes (in the box's own frame): 0.5 (hi - lo)
        # can round one ulp below hi - centre, and the box would not contain its own corner
        half = np.maximum(hi_v - centre, centre - lo_v)
        return cls(T_base_box=T_frame @ T_frame_box, half_extents=half)

    def to_box(self, p_base: npt.ArrayLike) -> FloatArray:
        """Coordinates in the box centre frame [m], shape (3,), of a base-frame point [m], shape (3,)."""
        return np.asarray(self.R_box_base @ (np.asarray(p_base, dtype=np.float64) - self.t_base_box))

    def contains(self, p_base: npt.ArrayLike) -> bool:
        """True when the base-frame point [m], shape (3,), is inside or on the box; False for NaN."""
        return bool(np.all(np.abs(self.to_box(p_base)) <= self.half_extents))


@dataclass(frozen=True)
class SafetyLimits:
    """Every limit the setpoint supervisor enforces.

    Attributes:
        joints: joint position (with margin), velocity, acceleration, step and stop-jerk limits.
        workspace: the box the tool tip must stay in (base frame).
        max_tool_speed: tool tip speed limit [m/s], > 0.
        min_manipulability: lowest allowed sqrt(det(J Jᵀ)) of the 6×n tip Jacobian [-], >= 0 (0 disables).
        state_timeout: largest allowed age of the newest arm state [s], > 0.
        max_tracking_error: largest allowed |last accepted command − measured| per joint [rad], > 0.
        cautery_max_distance: largest tip-to-target distance with energy on [m], > 0.
        commandable_states: arm session-state values in which setpoints may be sent
            (default {4} = FRI COMMANDING_ACTIVE); non-empty.
        min_connection_quality: lowest arm connection-quality value in which setpoints may be sent (default
            2 = FRI GOOD, what the controller itself needs to command), 2 or 3: never lower.
    """

    joints: JointLimits
    workspace: WorkspaceBox
    max_tool_speed: float
    min_manipulability: float
    state_timeout: float
    max_tracking_error: float
    cautery_max_distance: float
    commandable_states: frozenset[int] = frozenset({COMMANDING_ACTIVE})
    min_connection_quality: int = CONNECTION_GOOD

    def __post_init__(self) -> None:
        if not isinstance(self.joints, JointLimits):
            raise LimitsError(f"joints must be a JointLimits, got {type(self.joints).__name__}")
        if not isinstance(self.workspace, WorkspaceBox):
            raise LimitsError(f"workspace must be a WorkspaceBox, got {type(self.workspace).__name__}")
        for name in ("max_tool_speed", "state_timeout", "max_tracking_error", "cautery_max_distance"):
            object.__setattr__(self, name, _positive_scalar(name, getattr(self, name)))
        object.__setattr__(
            self,
            "min_manipulability",
            _positive_scalar("min_manipulability", self.min_manipulability, allow_zero=True),
        )
        states = self.commandable_states
        if isinstance(states, (str, bytes)) or not isinstance(states, Iterable):
            raise LimitsError(f"commandable_states must be a set of ints, got {safe_repr(states)}")
        items = tuple(states)
        if not items or not all(isinstance(s, int) and not isinstance(s, bool) for s in items):
            raise LimitsError(f"commandable_states must be a non-empty set of ints, got {safe_repr(states)}")
        object.__setattr__(self, "commandable_states", frozenset(items))
        mq = self.min_connection_quality
        if isinstance(mq, bool) or not isinstance(mq, int) or not CONNECTION_GOOD <= mq <= CONNECTION_EXCELLENT:
            raise LimitsError(
                f"min_connection_quality must be {CONNECTION_GOOD} (GOOD) or {CONNECTION_EXCELLENT} (EXCELLENT): "
                f"the FRI controller commands only from GOOD on; got {safe_repr(mq)}"
            )


def joint_limits_from_urdf(
    urdf: str,
    *,
    margin: float,
    velocity_scale: float,
    a_max: float | npt.ArrayLike,
    max_step: float | npt.ArrayLike,
    j_max: float | npt.ArrayLike = DEFAULT_STOP_JERK,
) -> JointLimits:
    """:class:`JointLimits` from a URDF's position and velocity limits.

    Args:
        urdf: URDF text of the arm (all joints 1-DoF).
        margin: distance kept from the URDF position limits [rad], >= 0.
        velocity_scale: fraction of the URDF velocity limits allowed, in (0, 1].
        a_max: acceleration limit [rad/s²], scalar or shape (n,).
        max_step: per-setpoint step limit [rad], scalar or shape (n,).
        j_max: stop jerk [rad/s³], scalar or shape (n,).
    """
    scale = _positive_scalar("velocity_scale", velocity_scale)
    if scale > 1.0:
        raise LimitsError(f"velocity_scale must be in (0, 1], got {velocity_scale}")
    try:
        model = pin.buildModelFromXML(urdf)
    except Exception as e:  # pinocchio raises plain RuntimeError/ValueError
        raise LimitsError(f"pinocchio could not build a model from the URDF: {e}") from e
    if model.nq != model.nv:
        raise LimitsError(f"URDF joints must all be 1-DoF (nq == nv), got nq={model.nq}, nv={model.nv}")
    v = np.asarray(model.velocityLimit, dtype=np.float64) * scale
    return JointLimits(
        q_min=np.asarray(model.lowerPositionLimit, dtype=np.float64),
        q_max=np.asarray(model.upperPositionLimit, dtype=np.float64),
        v_max=v,
        a_max=np.asarray(a_max, dtype=np.float64),
        max_step=np.asarray(max_step, dtype=np.float64),
        j_max=np.asarray(j_max, dtype=np.float64),
        margin=margin,
    )
