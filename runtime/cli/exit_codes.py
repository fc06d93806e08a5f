"""Exit statuses of the ``cautery`` commands (documented in the README)."""

from __future__ import annotations

from enum import IntEnum

__all__ = ["ExitCode"]


class ExitCode(IntEnum):
    """What a command's exit status tells.

    OK: the command did what was asked (a trial: the cut was done and the arm retracted).
    USAGE: bad command line or configuration (nothing was started).
    REFUSED: a check refused to go on (preflight, calibration, model stack, perception, the out-of-distribution
        gate, no convergence, the operator declined) — no motion happened after the refusal.
    ABORTED: the operator aborted (Ctrl-C, e-stop) — the cautery was switched off and the arm stopped.
    FAULT: a safety violation or a device fault stopped the trial — the cautery off, the arm stopped.
    LOG_INCOMPLETE: a trial that would have exited OK whose log is not whole (a disk error, dropped messages):
        the motion succeeded, the record of it did not (the file keeps what was flushed).
    """

    OK = 0
    USAGE = 2
    REFUSED = 3
    ABORTED = 4
    FAULT = 5
    LOG_INCOMPLETE = 6
