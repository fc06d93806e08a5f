"""``cautery calibrate …``: intrinsics, hand–eye, pivot, task frame, check."""

from __future__ import annotations

import typer

app = typer.Typer(help="Calibration routines of a cell.", no_args_is_help=True)
