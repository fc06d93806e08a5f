"""The trial: state machine, preflight, operator console."""

from runtime.trial.operator_console import OperatorConsole, PreapprovedOperator, TerminalOperator
from runtime.trial.preflight import PreflightCheck, PreflightRefused, check_log_dir
from runtime.trial.runner import FRAMES_ATTACHMENT, TrialOptions, TrialResult, TrialRunner
from runtime.trial.states import TrialOutcome, TrialState

__all__ = [
    "FRAMES_ATTACHMENT",
    "OperatorConsole",
    "PreapprovedOperator",
    "PreflightCheck",
    "PreflightRefused",
    "TerminalOperator",
    "TrialOptions",
    "TrialOutcome",
    "TrialResult",
    "TrialRunner",
    "TrialState",
    "check_log_dir",
]
