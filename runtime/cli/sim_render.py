"""``cautery sim render``: render one scene of the mock cell to a point cloud."""

from __future__ import annotations

import typer


def render() -> None:
    """Render a mock-cell scene (placeholder)."""
    raise typer.Exit(code=2)
