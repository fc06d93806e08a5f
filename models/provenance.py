"""Provenance helpers: the code version (``git describe``) and a UTC timestamp for a manifest."""

from __future__ import annotations

import subprocess
from datetime import datetime, timezone
from pathlib import Path

__all__ = ["code_version", "utc_now_iso"]

_REPO = Path(__file__).resolve().parent.parent


def code_version(repo: Path = _REPO) -> str:
    """``git describe --always --dirty --tags`` of ``repo``; ``"unknown"`` without git or a repo."""
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"],
            cwd=repo,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def utc_now_iso() -> str:
    """The current time as an ISO 8601 string in UTC with offset, seconds precision."""
    return datetime.now(timezone.utc).replace(microsecond=0).isoformat()
