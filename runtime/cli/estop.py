"""``cautery estop [--cell FILE|sim] [--reason TEXT] [--wait S]``: raise the e-stop from another terminal.

Publishes an ``EStop`` on the cell's ``<ns>/estop`` key through a client session to the cell's endpoints (on
the real cell the zenoh bridge, in the mock cell the mock KUKA process): every runtime of the cell
that is running a trial or a motion switches the cautery off, stops the arm jerk-limited and holds
(``runtime.estop_sender``). The trial's own terminal aborts the same way with Ctrl-C.

Each runtime answers a query on ``<ns>/estop/latch`` once its e-stop latch holds (its control loop then
switches the cautery off and stops the arm on its next cycle); the command waits up to ``--wait`` for an
answer and lists the runtimes that answered.

Exit codes: 0 at least one runtime acknowledged the latched e-stop; 2 invalid command line or configuration;
5 no runtime acknowledged it (the cell could not be reached, or none answered within ``--wait``: no trial or
motion running, or the network down) — the e-stop must be taken as NOT delivered: use the cell's hardware
e-stop.
"""

from __future__ import annotations

from pathlib import Path

import typer

from runtime.cli.exit_codes import ExitCode

__all__ = ["estop"]


def estop(
    cell: str = typer.Option("sim", "--cell", help="cell config: 'sim' or a YAML file"),
    reason: str = typer.Option("operator e-stop from the command line", "--reason", help="logged by the receivers"),
    wait: float = typer.Option(
        2.0, "--wait", min=0.0, max=30.0, help="seconds to wait for a runtime to acknowledge the e-stop (0..30)"
    ),
) -> None:
    """Raise the e-stop of a running trial or motion over zenoh (cautery off, jerk-limited stop, hold)."""
    from hardware.errors import HardwareError
    from runtime.cell_config import load_cell_config
    from runtime.errors import ConfigError
    from runtime.estop_sender import EStopSendError, send_estop
    from runtime.zenoh_endpoints import client_endpoints

    try:
        cfg = load_cell_config(None if cell == "sim" else Path(cell))
    except ConfigError as e:
        typer.echo(str(e), err=True)
        raise typer.Exit(ExitCode.USAGE) from e
    z = cfg.zenoh
    if not z.connect:  # a valid cell whose runtime only listens: nothing to connect to, so nothing sent
        typer.echo(
            f"cell {cfg.name!r} has no zenoh connect endpoint (listen only: {list(z.listen)}): the e-stop was NOT "
            "sent — use the cell's hardware e-stop",
            err=True,
        )
        raise typer.Exit(ExitCode.FAULT)
    try:
        endpoints = client_endpoints(z)
    except HardwareError as e:  # e.g. a TLS file gone since the config was written
        typer.echo(f"cell {cfg.name!r}: the e-stop was NOT sent: {e} — use the cell's hardware e-stop", err=True)
        raise typer.Exit(ExitCode.FAULT) from e
    try:
        report = send_estop(endpoints, cfg.robot.namespace, reason, wait_s=wait)
    except EStopSendError as e:
        typer.echo(f"{e} — use the cell's hardware e-stop", err=True)
        raise typer.Exit(ExitCode.FAULT) from e
    except Exception as e:  # noqa: BLE001 - whatever failed, the operator must read "NOT sent", not a traceback
        typer.echo(
            f"cell {cfg.name!r}: the e-stop was NOT sent: {type(e).__name__}: {e} — use the cell's hardware e-stop",
            err=True,
        )
        raise typer.Exit(ExitCode.FAULT) from e
    if not report.delivered:
        seen = "a subscriber of the key was reachable, but " if report.subscriber_matched else ""
        typer.echo(
            f"e-stop published on {report.key!r}, but {seen}NO runtime acknowledged it within "
            f"{report.waited_s:.2f} s (no trial or motion running on {list(z.connect)}, or the network is down): "
            "take it as NOT delivered — use the cell's hardware e-stop",
            err=True,
        )
        raise typer.Exit(ExitCode.FAULT)
    n = len(report.acknowledged)
    typer.echo(f"e-stop latched by {n} runtime(s), acknowledged within {report.waited_s:.2f} s (their loops stop):")
    for ack in report.acknowledged:
        typer.echo(f"  {ack}")
