"""``cautery sim …``: the mock cell's processes and renders."""

from __future__ import annotations

import typer

app = typer.Typer(help="Mock cell: mock KUKA process, scene renders.", no_args_is_help=True)
