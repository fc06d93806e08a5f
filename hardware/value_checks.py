"""Checks of the values at the package's boundary, raising only :class:`~hardware.errors.HardwareError`.

The dataclasses of ``hardware`` (states, intrinsics, frames) validate in ``__post_init__`` with these, so
that a value that is not a number, is out of range or has the wrong type is refused with a message naming
the field, the value and the expected bounds or options — never a bare ``TypeError``/``OverflowError``.
"""

from __future__ import annotations

import math
from enum import Enum
from typing import TypeVar

import numpy as np

from hardware.errors import HardwareError

__all__ = ["safe_repr", "real", "integer", "enum_member"]

E = TypeVar("E", bound=Enum)


def safe_repr(x: object, limit: int = 200) -> str:
    """``repr(x)`` cut to ``limit`` characters; a placeholder when ``repr`` itself fails (never raises)."""
    try:
        text = repr(x)
    except Exception:
        return f"<unprintable {type(x).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def real(
    name: str,
    value: object,
    unit: str,
    *,
    low: float = -math.inf,
    high: float = math.inf,
    low_open: bool = False,
    high_open: bool = False,
    finite: bool = True,
) -> float:
    """``value`` as a float within its bounds, else ``HardwareError`` naming ``name``, the value and the bounds.

    Args:
        name: the field, for the message (``"arm state: stamp"``).
        value: an int or float (numpy scalars too; not a bool, not a string).
        unit: its unit, for the message.
        low, high: bounds in ``unit``; ``low_open``/``high_open`` exclude them.
        finite: refuse NaN and ±inf.
    """
    ok_type = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    try:
        v = float(value) if ok_type else math.nan  # type: ignore[arg-type]
    except OverflowError:
        ok_type, v = False, math.nan
    in_low = v > low if low_open else v >= low
    in_high = v < high if high_open else v <= high
    if not ok_type or (finite and not math.isfinite(v)) or (not math.isnan(v) and not (in_low and in_high)):
        lo = f"({low}" if low_open else f"[{low}"
        hi = f"{high})" if high_open else f"{high}]"
        kind = "a finite number" if finite else "a number"
        raise HardwareError(f"{name} must be {kind} in {lo}, {hi} {unit}, got {safe_repr(value)}")
    return v


def integer(name: str, value: object, *, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an int (numpy integers too; not a bool, not a float) within ``[low, high]``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise HardwareError(f"{name} must be an integer, got {safe_repr(value)}")
    v = int(value)
    if (low is not None and v < low) or (high is not None and v > high):
        raise HardwareError(f"{name} must lie in [{low}, {high}], got {v}")
    return v


def enum_member(name: str, value: object, enum: type[E]) -> E:
    """``value`` as a member of ``enum`` (a member, or its value), else ``HardwareError`` listing the options."""
    if isinstance(value, enum):
        return value
    if not isinstance(value, (bool, np.bool_)):
        if isinstance(value, np.integer):
            value = int(value)
        try:
            return enum(value)
        except Exception:  # ValueError, TypeError (unhashable), or whatever the value's __repr__ raises
            pass
    options = [f"{m.value!r} {m.name}" for m in enum]
    raise HardwareError(f"{name} {safe_repr(value)} is not valid; valid: {', '.join(options)}")
