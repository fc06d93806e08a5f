"""``cautery sim kuka``: run the mock KUKA node (its own process) on zenoh."""

from __future__ import annotations

import typer


def kuka() -> None:
    """Run the mock KUKA LBR Med node over zenoh (placeholder)."""
    raise typer.Exit(code=2)
