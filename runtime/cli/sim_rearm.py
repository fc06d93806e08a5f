"""``cautery sim rearm [--cell sim|FILE] [--wait S]``: restart a mock KUKA's commanding session.

The mock KUKA leaves commanding when the command stream stops (its command watchdog, as the arm's FRI session
does): after a ``cautery move`` or a trial against a mock that keeps running (``cautery sim kuka`` in another
terminal), the next command finds the arm MONITORING_READY and refuses to start. On the real arm the operator
restarts the application on the pendant; this command is the mock's pendant: it sends the sim-only ``rearm``
control on the cell's endpoints and waits until the arm reports COMMANDING_ACTIVE. Only a sim cell's mock has
that key — a real cell is refused.

Exit codes: 0 the arm commands (it already did, or it was rearmed); 2 bad command line or config, a real
cell, or a cell with no connect endpoint; 5 no mock answered (or its TLS files failed), or it did not command
within ``--wait``.
"""

from __future__ import annotations

from pathlib import Path

import typer

from runtime.cli.exit_codes import ExitCode

__all__ = ["rearm"]


def rearm(
    cell: str = typer.Option("sim", "--cell", help="a sim cell: 'sim' or a YAML file (a real cell is refused)"),
    wait: float = typer.Option(
        5.0, "--wait", min=0.1, max=60.0, help="seconds to wait for the arm to command (0.1..60)"
    ),
) -> None:
    """Restart the mock KUKA's commanding session (the mock's pendant), after a motion ended it."""
    import time

    from hardware.errors import HardwareError
    from hardware.ros_messages import MsgType, encode, header, new
    from hardware.wire_keys import ProjectTopic, WireKeys
    from hardware.zenoh_arm import ZenohArm
    from hardware.zenoh_session import open_session, put_blocking
    from runtime.cell import CellError, wait_commandable
    from runtime.cell_config import CellKind, load_cell_config
    from runtime.errors import ConfigError
    from runtime.zenoh_endpoints import client_endpoints

    try:
        cfg = load_cell_config(None if cell == "sim" else Path(cell))
    except ConfigError as e:
        typer.echo(str(e), err=True)
        raise typer.Exit(ExitCode.USAGE) from e
    if cfg.kind is not CellKind.SIM:
        typer.echo(
            f"cell {cfg.name!r} is a real cell: only a mock KUKA takes a rearm (restart the real arm's application "
            "on its pendant)",
            err=True,
        )
        raise typer.Exit(ExitCode.USAGE)
    z = cfg.zenoh
    if not z.connect:  # a cell whose runtime only listens: no endpoint to reach its mock on
        typer.echo(f"cell {cfg.name!r} has no zenoh connect endpoint (listen only: {list(z.listen)}): nothing to "
                   "rearm from here", err=True)  # fmt: skip
        raise typer.Exit(ExitCode.USAGE)
    try:
        endpoints = client_endpoints(z)
        session = open_session(endpoints)
    except HardwareError as e:  # a TLS file gone since the file was written; nothing listening
        typer.echo(f"no mock KUKA answers on {list(z.connect)}: cannot open a zenoh session: {e}", err=True)
        raise typer.Exit(ExitCode.FAULT) from e
    try:
        arm = ZenohArm(session=session, namespace=cfg.robot.namespace, connect_timeout_s=min(wait, 3.0))
        try:
            arm.connect()
        except HardwareError as e:
            typer.echo(f"no mock KUKA answers on {list(z.connect)}: {e}", err=True)
            raise typer.Exit(ExitCode.FAULT) from e
        try:
            st = arm.wait_for_state(timeout_s=min(wait, 3.0))
            if st.commandable:
                typer.echo(f"the arm already commands ({st.session_state.name}): nothing to rearm")
                return
            keys = WireKeys(cfg.robot.namespace)
            msg = new(MsgType.SIM_CONTROL, header=header(time.time()), action="rearm")
            put_blocking(session, keys.project(ProjectTopic.SIM_CONTROL), encode(MsgType.SIM_CONTROL, msg))
            wait_commandable(arm, wait)
        except (HardwareError, CellError) as e:
            typer.echo(f"the mock KUKA was not rearmed: {e}", err=True)
            raise typer.Exit(ExitCode.FAULT) from e
        finally:
            arm.disconnect()
        typer.echo(f"rearmed: the arm commands again (was {st.session_state.name})")
    finally:
        session.close()  # type: ignore[no-untyped-call]
