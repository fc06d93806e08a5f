"""Vocabulary of the mock cell's wire: ``SimControl.action`` and ``SimEvent.kind`` values."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

__all__ = ["SimControlAction", "SimEventKind", "SimEventRecord"]


class SimControlAction(str, Enum):
    """Actions accepted on ``<prefix>/sim/control``.

    REARM: leave a watchdog/rejection/fault stop and start commanding again (the ESU clears its fault too).
    HOME: put the arm back at its home joints (ends commanding; REARM to command again).
    FAULT: simulate a robot-side fault: session IDLE, connection POOR, ESU output off with a fault.
    """

    REARM = "rearm"
    HOME = "home"
    FAULT = "fault"


class SimEventKind(str, Enum):
    """Kinds published on ``<prefix>/sim/events``."""

    SESSION_STATE = "session_state"
    COMMAND_REJECTED = "command_rejected"
    WATCHDOG = "watchdog"
    REARMED = "rearmed"
    HOMED = "homed"
    FAULT = "fault"
    CONTROL_REFUSED = "control_refused"
    ESU_OUTPUT = "esu_output"
    ESU_WATCHDOG = "esu_watchdog"
    ESU_COMMAND_REFUSED = "esu_command_refused"
    TRUTH = "truth"
    CUT_REGISTERED = "cut_registered"


@dataclass(frozen=True)
class SimEventRecord:
    """Something a mock node did, to be published as a ``SimEvent`` (value in the unit the detail names)."""

    kind: SimEventKind
    detail: str
    value: float = 0.0
