"""The whole ``cautery`` app: one sub-command group per concern, each in its own module (run by
:func:`runtime.cli.main.main`)."""

from __future__ import annotations

import typer

from runtime.cli import calibrate as calibrate_cli
from runtime.cli import estop as estop_cli
from runtime.cli import log_cli
from runtime.cli import models as models_cli
from runtime.cli import move as move_cli
from runtime.cli import plan as plan_cli
from runtime.cli import replay as replay_cli
from runtime.cli import sim as sim_cli
from runtime.cli import trial as trial_cli

__all__ = ["app"]

app = typer.Typer(
    name="cautery",
    help="Deployment runtime for the learned electrocautery method on a KUKA LBR Med cell (or the mock cell).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.add_typer(sim_cli.app, name="sim")
app.add_typer(models_cli.app, name="models")
app.add_typer(calibrate_cli.app, name="calibrate")
app.command("plan")(plan_cli.plan)
app.add_typer(log_cli.app, name="log")
app.command("trial")(trial_cli.trial)
app.command("replay")(replay_cli.replay)
app.command("move")(move_cli.move)
app.command("estop")(estop_cli.estop)
