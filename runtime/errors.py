"""Root exception of the ``runtime`` package."""

from __future__ import annotations

__all__ = ["CauteryRuntimeError", "ConfigError", "OperatorInputError"]


class CauteryRuntimeError(Exception):
    """Root of every error raised by ``runtime``."""


class ConfigError(CauteryRuntimeError):
    """A cell configuration is missing, malformed, or holds a value outside what is allowed.

    The message names the field (dotted path), the offending value and what is allowed.
    """


class OperatorInputError(CauteryRuntimeError):
    """An operator input cannot be read as required (e.g. a held key without a terminal to hold it on).

    The message names the input and what it needs.
    """
