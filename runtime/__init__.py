"""Perception, planner, convergence, executor, trial state machine, MCAP logging, replay, CLI, cell config."""

from runtime.errors import CauteryRuntimeError, ConfigError

__all__ = ["CauteryRuntimeError", "ConfigError"]
