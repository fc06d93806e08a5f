"""``cautery sim …``: the mock cell's processes and renders."""

from __future__ import annotations

import typer

from runtime.cli import sim_kuka, sim_render

app = typer.Typer(help="Mock cell: mock KUKA process, scene renders.", no_args_is_help=True)
app.command("kuka")(sim_kuka.kuka)
app.command("render")(sim_render.render)
