"""The trial: state machine, preflight, operator console (typed confirmations, the held cautery enable)."""

from runtime.trial.key_hold import KeyHold, KeyHoldTiming
from runtime.trial.operator_console import HeldInput, OperatorConsole, PreapprovedOperator, TerminalOperator
from runtime.trial.preflight import PreflightCheck, PreflightRefused, check_log_dir
from runtime.trial.runner import FRAMES_ATTACHMENT, TrialOptions, TrialResult, TrialRunner
from runtime.trial.states import TrialOutcome, TrialState
from runtime.trial.terminal_hold_key import TerminalHoldKey

__all__ = [
    "FRAMES_ATTACHMENT",
    "HeldInput",
    "KeyHold",
    "KeyHoldTiming",
    "OperatorConsole",
    "PreapprovedOperator",
    "PreflightCheck",
    "PreflightRefused",
    "TerminalHoldKey",
    "TerminalOperator",
    "TrialOptions",
    "TrialOutcome",
    "TrialResult",
    "TrialRunner",
    "TrialState",
    "check_log_dir",
]
