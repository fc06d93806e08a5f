"""Numbers at the package's boundary: conversions that never raise, and parameter checks that raise only
:class:`~safety.errors.SafetyError`.

A control-path input (a time, a distance) that is not a number becomes NaN, which every check of this
package treats as a violation; a construction parameter that is not a finite number in its range raises
``SafetyError`` naming the parameter, the value and the bound (never ``TypeError``/``OverflowError``).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from safety.errors import SafetyError

__all__ = ["as_float", "real_array", "safe_repr", "require_number"]

_REAL_KINDS = "iuf"  # numpy dtype kinds that are numbers: signed, unsigned, floating (not bool, text, object)
_NOT_NUMBERS = (bool, np.bool_, str, bytes, bytearray, memoryview)
_NOT_ARRAYS = (*_NOT_NUMBERS, dict)
_F64 = np.dtype(np.float64)


def as_float(x: object) -> float:
    """``float(x)``, or NaN when ``x`` is not a real number (never raises: a bool or numpy bool, a complex, a
    string or bytes or a numpy text array — ``float("0")`` would parse them —, an int too large for a double,
    an object whose ``__float__`` fails all give NaN)."""
    if type(x) is float:  # the control loop's clock: no further look
        return x
    if isinstance(x, _NOT_NUMBERS):
        return math.nan
    if isinstance(x, (np.ndarray, np.generic)) and x.dtype.kind not in _REAL_KINDS:
        return math.nan  # a numpy bool, or a 0-d text array ("0.5" parses too)
    try:
        return float(x)  # type: ignore[arg-type]
    except Exception:  # TypeError, ValueError, OverflowError, or whatever a hostile __float__ raises
        return math.nan


def real_array(x: object) -> npt.NDArray[np.float64] | None:
    """``x`` as a new float64 array, or None when it is not an array of real numbers: text (numpy parses
    ``"0.5"``), bools (``True`` would be 1.0), objects, complex, ints too large for a double — never raises.

    A float64 ``ndarray`` (what the control loop passes) is copied without looking at its elements.
    """
    if type(x) is np.ndarray:
        if x.dtype is _F64:  # the control loop's setpoints and measured joints
            return x.copy()
        if x.dtype.kind not in _REAL_KINDS:
            return None
        try:
            return np.array(x, dtype=np.float64)
        except Exception:  # noqa: BLE001 - an int too large for a double
            return None
    if isinstance(x, _NOT_ARRAYS):
        return None
    try:
        a = np.asarray(x)
    except Exception:  # noqa: BLE001 - a ragged list, a hostile __array__ or __len__
        return None
    if a.dtype.kind not in _REAL_KINDS:
        return None
    if isinstance(x, (list, tuple)) and any(isinstance(e, _NOT_NUMBERS) for e in _leaves(x)):
        return None  # a bool among numbers becomes 1 without changing the dtype: the elements themselves tell
    try:
        return np.array(a, dtype=np.float64)
    except Exception:  # noqa: BLE001
        return None


def _leaves(items: object) -> list[object]:
    """The non-sequence elements of a nested list / tuple (the caller's own elements, before numpy)."""
    out: list[object] = []
    stack = [items]
    while stack:
        cur = stack.pop()
        if isinstance(cur, (list, tuple)):
            stack.extend(cur)
        else:
            out.append(cur)
    return out


def safe_repr(x: object, limit: int = 200) -> str:
    """``repr(x)`` cut to ``limit`` characters; a placeholder when ``repr`` itself fails (never raises)."""
    try:
        text = repr(x)
    except Exception:
        return f"<unprintable {type(x).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def require_number(
    name: str,
    value: object,
    unit: str,
    *,
    low: float = -math.inf,
    high: float = math.inf,
    low_open: bool = False,
    error: type[SafetyError] = SafetyError,
) -> float:
    """``value`` as a finite float in ``[low, high]`` (``(low, high]`` with ``low_open``), else ``error``.

    Args:
        name: the parameter's name, for the message.
        value: what was given.
        unit: its unit, for the message (``"s"``, ``"m"``).
        low, high: the bounds, in ``unit``.
        low_open: exclude ``low`` itself (``> low`` instead of ``>= low``).
        error: the exception class raised (a :class:`SafetyError` subclass).
    """
    v = as_float(value)
    above_low = v > low if low_open else v >= low
    if not (math.isfinite(v) and above_low and v <= high):
        lo = f"({low}" if low_open else f"[{low}"
        raise error(f"{name} must be a finite number in {lo}, {high}] {unit}, got {safe_repr(value)}")
    return v
