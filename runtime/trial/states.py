"""The states of a trial and how it can end."""

from __future__ import annotations

from enum import Enum

__all__ = ["TrialState", "TrialOutcome"]


class TrialState(str, Enum):
    """preflight → capture → plan → review → approach → cut → retract → done; abort/fault from any state."""

    PREFLIGHT = "preflight"
    CAPTURE = "capture"
    PLAN = "plan"
    REVIEW = "review"
    APPROACH = "approach"
    CUT = "cut"
    RETRACT = "retract"
    DONE = "done"
    SAFE_STOP = "safe_stop"
    REFUSED = "refused"
    ABORTED = "aborted"
    FAULT = "fault"


class TrialOutcome(str, Enum):
    """How a trial ended (the exit status of ``cautery trial`` follows it)."""

    SUCCESS = "success"
    """The cut was executed and the arm retracted, with no safety event."""
    REFUSED = "refused"
    """A check refused to go on before any motion (preflight, perception, gate, convergence, operator)."""
    ABORTED = "aborted"
    """The operator aborted (Ctrl-C, e-stop): cautery off, arm stopped."""
    FAULT = "fault"
    """A safety violation or device fault: cautery off, arm stopped."""
