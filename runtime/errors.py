"""Root exception of the ``runtime`` package."""

from __future__ import annotations

__all__ = ["CauteryRuntimeError", "ConfigError"]


class CauteryRuntimeError(Exception):
    """Root of every error raised by ``runtime``."""


class ConfigError(CauteryRuntimeError):
    """A cell configuration is missing, malformed, or holds a value outside what is allowed.

    The message names the field (dotted path), the offending value and what is allowed.
    """
