"""Pure clamps for the executor: bring a command inside its limits without changing its direction."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from safety.errors import SafetyError

__all__ = ["scale_to_velocity_limits"]

FloatArray = npt.NDArray[np.float64]


def scale_to_velocity_limits(qdot: npt.ArrayLike, v_max: npt.ArrayLike) -> tuple[FloatArray, float]:
    """Scale a joint velocity uniformly so that every joint is within its limit, keeping the direction.

    Args:
        qdot: joint velocity [rad/s], shape (n,).
        v_max: velocity limits [rad/s], shape (n,) or scalar, finite and > 0.

    Returns:
        ``(qdot_scaled, factor)`` with ``qdot_scaled = factor · qdot``, ``factor`` in [0, 1] the largest
        value with ``|qdot_scaled| <= v_max``. Fails closed: any non-finite entry of ``qdot`` gives zeros
        and factor 0 (no motion).

    Raises:
        SafetyError: ``v_max`` is not finite and positive, or the shapes differ.
    """
    qd = np.asarray(qdot, dtype=np.float64)
    if qd.ndim != 1:
        raise SafetyError(f"qdot must be a vector (n,), got shape {qd.shape}")
    vm = np.asarray(v_max, dtype=np.float64)
    try:
        vm = np.broadcast_to(vm, qd.shape)
    except ValueError as e:
        raise SafetyError(f"v_max shape {vm.shape} does not match qdot shape {qd.shape}") from e
    if not np.all(np.isfinite(vm) & (vm > 0.0)):
        raise SafetyError(f"v_max must be finite and > 0 rad/s, got {vm.tolist()}")
    if not np.all(np.isfinite(qd)):
        return np.zeros_like(qd), 0.0
    speed = np.abs(qd)
    if np.all(speed <= vm):
        return qd.copy(), 1.0
    factor = float(np.min(vm / np.maximum(speed, np.finfo(np.float64).tiny)))
    factor = min(max(factor, 0.0), 1.0)
    scaled = qd * factor
    # Rounding may leave a joint a hair above its limit: clip it without changing direction noticeably.
    scaled = np.clip(scaled, -vm, vm)
    return scaled, factor
