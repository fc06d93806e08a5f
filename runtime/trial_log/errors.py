"""Errors of the trial log (root: :class:`TrialLogError`, itself a ``runtime.errors.CauteryRuntimeError``)."""

from __future__ import annotations

from runtime.errors import CauteryRuntimeError

__all__ = ["TrialLogError", "InvalidLogInput", "UnknownTopic", "LogReadError"]


class TrialLogError(CauteryRuntimeError):
    """Root of every error raised by ``runtime.trial_log``."""


class InvalidLogInput(TrialLogError):
    """A value handed to a message builder or to the writer is wrong.

    Attributes:
        name: the argument (or field) at fault.
        found: what was found (shape, dtype, the offending value).
        expected: what is allowed.
    """

    def __init__(self, name: str, found: str, expected: str) -> None:
        self.name = name
        self.found = found
        self.expected = expected
        super().__init__(f"trial log: {name}: {found}; expected {expected}")


class UnknownTopic(TrialLogError):
    """A topic that is not in the log's topic table (and was not added to the writer)."""

    def __init__(self, topic: str, valid: list[str]) -> None:
        self.topic = topic
        self.valid = valid
        super().__init__(f"trial log: unknown topic {topic!r}; valid topics: {valid}")


class LogReadError(TrialLogError):
    """A file is not a readable trial log (names the path and what is wrong with it)."""

    def __init__(self, path: str, detail: str) -> None:
        self.path = path
        self.detail = detail
        super().__init__(f"trial log {path}: {detail}")
