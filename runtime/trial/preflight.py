"""Preflight: the checks a trial must pass before it may capture, plan or move.

Each failed check is a :class:`PreflightRefused` naming the check and the reason. Refusals happen before
any motion; the trial log is kept (when the log directory itself is the problem, the refusal is printed).
"""

from __future__ import annotations

import os
import shutil
import uuid
from enum import Enum
from pathlib import Path

from runtime.errors import CauteryRuntimeError

__all__ = ["PreflightCheck", "PreflightRefused", "check_log_dir"]


class PreflightCheck(str, Enum):
    LOG_DIR = "log_dir"
    DISK_SPACE = "disk_space"
    MODEL_STACK = "model_stack"
    CALIBRATION = "calibration"
    CELL = "cell"
    ARM = "arm"
    CAMERA = "camera"
    OPERATOR = "operator"


class PreflightRefused(CauteryRuntimeError):
    """A preflight check failed; ``check`` says which, the message why."""

    def __init__(self, check: PreflightCheck, reason: str) -> None:
        super().__init__(f"preflight refused ({check.value}): {reason}")
        self.check = check
        self.reason = reason


def check_log_dir(path: Path, min_free_mb: float) -> Path:
    """Create ``path`` if needed, prove it is writable and has ``min_free_mb`` free [MB]; return it resolved."""
    if path.exists() and not path.is_dir():  # mkdir's answer would be "File exists"
        raise PreflightRefused(
            PreflightCheck.LOG_DIR,
            f"log directory {str(path)!r} is a file, not a directory: give a folder for the logs",
        )
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".write-probe-{uuid.uuid4().hex}"
        with probe.open("wb") as f:
            f.write(b"ok")
            f.flush()
            os.fsync(f.fileno())
        probe.unlink()
    except OSError as e:
        raise PreflightRefused(
            PreflightCheck.LOG_DIR, f"log directory {str(path)!r} cannot be written: {e.strerror or e}"
        ) from e
    free_mb = shutil.disk_usage(path).free / 1e6
    if free_mb < min_free_mb:
        raise PreflightRefused(
            PreflightCheck.DISK_SPACE,
            f"log directory {str(path)!r} has {free_mb:.0f} MB free, needs at least {min_free_mb:.0f} MB "
            "(log.min_free_mb)",
        )
    return path.resolve()
