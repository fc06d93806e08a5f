"""Electrosurgical unit interface: the cautery enable line and its state."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Protocol, runtime_checkable

import numpy as np

from hardware.device import Device
from hardware.errors import HardwareError
from hardware.value_checks import enum_member, real, safe_repr

__all__ = ["CauteryMode", "CauteryState", "CauteryUnit"]


class CauteryMode(str, Enum):
    """Output mode of the electrosurgical unit."""

    OFF = "off"
    CUT = "cut"
    COAG = "coag"


@dataclass(frozen=True)
class CauteryState:
    """State of the electrosurgical unit (validated at construction: ``HardwareError`` names the field).

    Attributes:
        enabled: energy is being delivered (a bool).
        mode: output mode (a :class:`CauteryMode` or its value); energy on with mode OFF is contradictory
            and refused. Energy off with a mode selected is allowed (the unit's selected output).
        stamp: local monotonic time of this state [s], finite.
        fault: a unit-side fault description, or "" when healthy.
    """

    enabled: bool
    mode: CauteryMode
    stamp: float
    fault: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, (bool, np.bool_)):
            raise HardwareError(f"cautery state: enabled must be a bool, got {safe_repr(self.enabled)}")
        object.__setattr__(self, "enabled", bool(self.enabled))
        object.__setattr__(self, "mode", enum_member("cautery state: mode", self.mode, CauteryMode))
        if self.enabled and self.mode is CauteryMode.OFF:
            raise HardwareError(
                "cautery state: enabled with mode 'off' is contradictory; an energised unit reports "
                f"{[m.value for m in CauteryMode if m is not CauteryMode.OFF]}"
            )
        object.__setattr__(self, "stamp", real("cautery state: stamp", self.stamp, "s"))
        if not isinstance(self.fault, str):
            raise HardwareError(f"cautery state: fault must be a str, got {safe_repr(self.fault)}")


@runtime_checkable
class CauteryUnit(Device, Protocol):
    """The cautery enable line. ``disconnect`` always leaves the output off."""

    def enable(self, mode: CauteryMode = CauteryMode.CUT) -> None:
        """Energise the electrode. Only the executor calls this, after the safety interlock allowed it."""
        ...

    def disable(self) -> None:
        """De-energise the electrode. Must never raise and must be safe to call at any time, repeatedly."""
        ...

    def state(self) -> CauteryState: ...
