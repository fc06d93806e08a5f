"""Root exception of the ``safety`` package.

Every error raised by ``safety`` derives from :class:`SafetyError`, so a caller can fail closed on all of
them with one ``except``. Limit *violations* at run time are not exceptions: they are
:class:`~safety.violation.Violation` values returned by the checks and the supervisor. Exceptions are for
programming and configuration errors (invalid limits, an unusable robot description, a stop that cannot be
planned, an e-stop reset without acknowledgement).
"""

from __future__ import annotations

__all__ = ["SafetyError", "LimitsError", "KinematicsError", "StopPlanningError", "EStopError"]


class SafetyError(Exception):
    """Root of every error raised by ``safety``."""


class LimitsError(SafetyError):
    """Limits given at construction are invalid (non-finite, unordered, non-positive, wrong shape).

    The message names the field, the offending value and the bound it breaks.
    """


class KinematicsError(SafetyError):
    """The robot description cannot be used (bad URDF, unknown frame, joint count mismatch)."""


class StopPlanningError(SafetyError):
    """A stop trajectory could not be planned (bad input state, or ruckig reported an error)."""


class EStopError(SafetyError):
    """An e-stop operation was refused (e.g. a reset without an operator acknowledgement)."""
