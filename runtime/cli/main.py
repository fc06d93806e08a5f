"""The ``cautery`` command line: one sub-command group per concern, each in its own module."""

from __future__ import annotations

import faulthandler
import signal
import sys

import typer

from runtime.cli import calibrate as calibrate_cli
from runtime.cli import log_cli
from runtime.cli import models as models_cli
from runtime.cli import move as move_cli
from runtime.cli import plan as plan_cli
from runtime.cli import replay as replay_cli
from runtime.cli import sim as sim_cli
from runtime.cli import trial as trial_cli
from runtime.cli.usage_errors import run_app

__all__ = ["app", "main"]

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


def main() -> None:
    """Console-script entry point.

    ``kill -USR1 <pid>`` prints every thread's Python stack to stderr (a hung process can be diagnosed
    without stopping it; the process goes on).
    """
    if hasattr(signal, "SIGUSR1"):
        faulthandler.register(signal.SIGUSR1, file=sys.stderr, all_threads=True)
    run_app(app)  # Typer's standalone mode, with the value given in a bad option's message


if __name__ == "__main__":
    main()
