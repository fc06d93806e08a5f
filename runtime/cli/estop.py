"""``cautery estop [--cell FILE|sim] [--reason TEXT] [--wait S]``: raise the e-stop from another terminal.

Publishes an ``EStop`` on the cell's ``<ns>/estop`` key through a client session to the cell's endpoints (on
the real cell the zenoh bridge, in the mock cell the mock KUKA process): every runtime of the cell
that is running a trial or a motion switches the cautery off, stops the arm jerk-limited and holds
(``runtime.estop_sender``). The trial's own terminal aborts the same way with Ctrl-C.

Exit codes: 0 the e-stop was published and a subscriber of the key was reachable; 2 invalid command line or
configuration; 5 the e-stop was NOT delivered to any listener (the cell could not be reached, or nothing
subscribed within ``--wait``: no trial running, or the network down) — use the cell's hardware e-stop.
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
        2.0, "--wait", min=0.0, max=30.0, help="seconds to wait for a listener of the e-stop key (0..30)"
    ),
) -> None:
    """Raise the e-stop of a running trial or motion over zenoh (cautery off, jerk-limited stop, hold)."""
    from hardware.errors import HardwareError
    from hardware.zenoh_session import ZenohEndpoints, ZenohMode
    from runtime.cell_config import load_cell_config
    from runtime.errors import ConfigError
    from runtime.estop_sender import EStopSendError, send_estop

    try:
        cfg = load_cell_config(None if cell == "sim" else Path(cell))
    except ConfigError as e:
        typer.echo(str(e), err=True)
        raise typer.Exit(ExitCode.USAGE) from e
    z, tls = cfg.zenoh, cfg.zenoh.tls
    try:
        endpoints = ZenohEndpoints(
            mode=ZenohMode.CLIENT,  # forwarded by the node it connects to (a peer's would not be)
            connect=tuple(z.connect),
            tls_root_ca=tls.root_ca if tls.enabled else None,
            tls_cert=tls.cert if tls.enabled else None,
            tls_key=tls.key if tls.enabled else None,
        )
    except HardwareError as e:
        typer.echo(f"cell {cfg.name!r}: cannot send an e-stop to it: {e}", err=True)
        raise typer.Exit(ExitCode.USAGE) from e
    try:
        report = send_estop(endpoints, cfg.robot.namespace, reason, wait_s=wait)
    except EStopSendError as e:
        typer.echo(f"{e} — use the cell's hardware e-stop", err=True)
        raise typer.Exit(ExitCode.FAULT) from e
    if not report.listener:
        typer.echo(
            f"e-stop published on {report.key!r}, but NO listener was reachable within {report.waited_s:.2f} s "
            f"(no trial or motion running on {list(z.connect)}, or the network is down): it was NOT delivered "
            "— use the cell's hardware e-stop",
            err=True,
        )
        raise typer.Exit(ExitCode.FAULT)
    typer.echo(f"e-stop published on {report.key!r} to a listening runtime ({report.published} message(s))")
