"""``cautery sim …``: the mock cell's processes and renders."""

from __future__ import annotations

import typer

from runtime.cli import sim_kuka, sim_rearm, sim_render

app = typer.Typer(help="Mock cell: mock KUKA process (and its pendant: rearm), scene renders.", no_args_is_help=True)
app.command("kuka")(sim_kuka.kuka)
app.command("render")(sim_render.render)
app.command("rearm")(sim_rearm.rearm)
