"""Numbers at the mock cell's boundary: a parameter that is not a finite number in range raises
:class:`~sim_mock.errors.SimError` naming it, the value and the bounds (never ``TypeError``/``ValueError``)."""

from __future__ import annotations

import math

import numpy as np

from sim_mock.errors import SimError

__all__ = ["real_in"]


def real_in(name: str, value: object, low: float, high: float, unit: str = "") -> float:
    """``value`` as a float in ``[low, high]`` (an int or float, numpy scalars too; not a bool or a str)."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    try:
        v = float(value) if ok else math.nan  # type: ignore[arg-type]
    except OverflowError:
        v = math.nan
    if not (math.isfinite(v) and low <= v <= high):
        raise SimError(f"{name} must be a finite number in [{low}, {high}] {unit}, got {value!r}".rstrip())
    return v
