"""Resumable training state: atomic ``torch.save`` of a dict per stage in the run's work dir."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

from models.errors import CheckpointError

__all__ = ["save_checkpoint", "load_checkpoint"]


def save_checkpoint(path: str | Path, state: dict[str, Any]) -> None:
    """Write ``state`` to ``path`` atomically (temp file + rename): a kill never leaves half a checkpoint."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, p)


def load_checkpoint(path: str | Path) -> dict[str, Any] | None:
    """The saved state at ``path``, or None when there is none yet."""
    p = Path(path)
    if not p.exists():
        return None
    try:
        state = torch.load(p, map_location="cpu", weights_only=False)
    except Exception as e:  # a corrupt file: say which, do not silently restart
        raise CheckpointError(f"cannot read checkpoint {p}: {e}; delete it to restart that stage") from e
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {p} holds {type(state).__name__}, expected a dict")
    return state
