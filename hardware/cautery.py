"""Electrosurgical unit interface: the cautery enable line and its state."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Protocol, runtime_checkable

from hardware.device import Device

__all__ = ["CauteryMode", "CauteryState", "CauteryUnit"]


class CauteryMode(str, Enum):
    """Output mode of the electrosurgical unit."""

    OFF = "off"
    CUT = "cut"
    COAG = "coag"


@dataclass(frozen=True)
class CauteryState:
    """State of the electrosurgical unit.

    Attributes:
        enabled: energy is being delivered.
        mode: output mode.
        stamp: local monotonic time of this state [s].
        fault: a unit-side fault description, or "" when healthy.
    """

    enabled: bool
    mode: CauteryMode
    stamp: float
    fault: str = ""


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
