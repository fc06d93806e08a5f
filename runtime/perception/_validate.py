"""Small validators shared by the perception settings (private)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from runtime.perception.errors import InvalidPerceptionSettings

__all__ = ["as_float", "as_int", "as_vec3", "check_keys"]


def as_float(field: str, value: object, lo: float, hi: float, *, lo_open: bool = False) -> float:
    """``value`` as a finite float in [lo, hi] (or (lo, hi] with ``lo_open``); refuses bools and strings."""
    left = "(" if lo_open else "["
    allowed = f"a finite number in {left}{lo}, {hi}]"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InvalidPerceptionSettings(field, value, allowed)
    v = float(value)
    if not math.isfinite(v) or v > hi or v < lo or (lo_open and v == lo):
        raise InvalidPerceptionSettings(field, value, allowed)
    return v


def as_int(field: str, value: object, lo: int, hi: int) -> int:
    """``value`` as an int in [lo, hi]; refuses bools, floats and strings."""
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise InvalidPerceptionSettings(field, value, f"an integer in [{lo}, {hi}]")
    return int(value)


def as_vec3(field: str, value: object, bound: float) -> tuple[float, float, float]:
    """``value`` as three finite floats, each in [-bound, bound] [m]."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 3:
        raise InvalidPerceptionSettings(field, value, f"3 finite numbers in [-{bound}, {bound}]")
    x, y, z = (as_float(f"{field}[{i}]", v, -bound, bound) for i, v in enumerate(value))
    return (x, y, z)


def check_keys(where: str, d: object, required: Sequence[str]) -> Mapping[str, object]:
    """``d`` as a mapping holding exactly ``required`` (string keys); names missing and unknown keys."""
    if not isinstance(d, Mapping):
        raise InvalidPerceptionSettings(where, d, f"a mapping with keys {', '.join(required)}")
    keys = set(d)
    missing = [k for k in required if k not in keys]
    unknown = sorted(str(k) for k in keys if k not in required)
    if missing or unknown:
        raise InvalidPerceptionSettings(
            where,
            f"missing {missing}, unknown {unknown}",
            f"exactly the keys {', '.join(required)}",
        )
    return d
