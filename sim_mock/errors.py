"""Root exception of the ``sim_mock`` package."""

from __future__ import annotations

__all__ = ["SimError"]


class SimError(Exception):
    """Root of every error raised by the mock cell (bad scene parameters, mock node faults, ...)."""
