"""Numbers at the package's boundary: conversions that never raise, and parameter checks that raise only
:class:`~safety.errors.SafetyError`.

A control-path input (a time, a distance) that is not a number becomes NaN, which every check of this
package treats as a violation; a construction parameter that is not a finite number in its range raises
``SafetyError`` naming the parameter, the value and the bound (never ``TypeError``/``OverflowError``).
"""

from __future__ import annotations

import math

from safety.errors import SafetyError

__all__ = ["as_float", "safe_repr", "require_number"]


def as_float(x: object) -> float:
    """``float(x)``, or NaN when ``x`` is not a real number (never raises: a bool, a complex, a string or
    bytes — ``float("0")`` would parse them —, an int too large for a double, an object whose ``__float__``
    fails all give NaN)."""
    if isinstance(x, (bool, str, bytes, bytearray, memoryview)):
        return math.nan
    try:
        return float(x)  # type: ignore[arg-type]
    except Exception:  # TypeError, ValueError, OverflowError, or whatever a hostile __float__ raises
        return math.nan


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
