"""``cautery move --cell sim --to X Y Z [--frame task|base] [--json]``: move the tool tip there (bring-up).

Opens the cell (the sim cell spawns the mock KUKA when none answers), waits until the arm is commandable, and
moves the tip to the target with the tool orientation held, through the executor and its safety supervisor
(dry run first: a target that would violate a limit is refused before anything is sent). Prints the final
error, measured from the arm's state at rest, in millimetres. The cautery is never energised by this command.
On a real cell the operator confirms the motion by typing ``move`` at a terminal. Ctrl-C (or SIGTERM, SIGHUP)
stops the arm the safe way (jerk-limited stop, hold); further ones are ignored until the stop has finished.

Exit codes (``runtime.cli.exit_codes.ExitCode``, as for ``cautery trial``): 0 reached within the reach
tolerance (1 mm); 2 invalid command line or configuration; 3 refused before anything was sent (the dry run
found a violation, the arm is not commandable, the cell could not be opened, the operator did not confirm);
4 aborted (Ctrl-C, SIGTERM, e-stop: the arm stopped); 5 fault (the supervisor stopped the arm, the motion did
not complete or missed the target).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import typer

from hardware.errors import HardwareError
from runtime.cli.exit_codes import ExitCode
from runtime.cli.interrupts import InterruptGuard
from runtime.cli.motion_gate import stdin_is_terminal, typed_confirmation
from runtime.errors import CauteryRuntimeError, ConfigError
from runtime.executor.executor import ExecutionResult, ExecutionStatus, Executor, Frame
from runtime.trial.operator_console import CONFIRM_WORD

__all__ = ["exit_code", "move", "result_summary"]

_STATUS_EXIT = {
    ExecutionStatus.DONE: ExitCode.FAULT,  # done but a motion missed its target (ok is False)
    ExecutionStatus.REFUSED: ExitCode.REFUSED,
    ExecutionStatus.ABORTED: ExitCode.ABORTED,
    ExecutionStatus.ESTOP: ExitCode.ABORTED,
    ExecutionStatus.STOPPED_SAFETY: ExitCode.FAULT,
    ExecutionStatus.FAULT: ExitCode.FAULT,
}


def exit_code(result: ExecutionResult) -> ExitCode:
    """The command's exit status for a motion result: OK only when every motion reached its target."""
    return ExitCode.OK if result.ok else _STATUS_EXIT[result.status]


def result_summary(
    result: ExecutionResult, target: tuple[float, float, float], frame: Frame
) -> dict[str, Any]:
    """The result as plain JSON-able data (lengths in mm, times in ms)."""
    err = result.final_tip_error
    t = result.timing
    return {
        "status": result.status.value,
        "reached": result.ok,
        "frame": frame.value,
        "target_m": list(target),
        "final_error_mm": None if not math.isfinite(err) else round(err * 1e3, 4),
        "message": result.message,
        "setpoints_sent": result.setpoints_sent,
        "events": [
            {
                "kind": ev.violation.kind.value,
                "value": ev.violation.value if math.isfinite(ev.violation.value) else None,
                "bound": ev.violation.bound if math.isfinite(ev.violation.bound) else None,
                "action": ev.action.value,
                "phase": ev.phase,
                "message": str(ev.violation),
            }
            for ev in result.events
        ],
        "timing_ms": {
            "rate_hz": t.rate_hz,
            "cycles": t.cycles,
            "compute_p50": round(t.compute_p50 * 1e3, 4),
            "compute_p999": round(t.compute_p999 * 1e3, 4),
            "period_max": round(t.period_max * 1e3, 4),
            "jitter_p99": round(t.jitter_p99 * 1e3, 4),
            "deadline_misses": t.missed,
        },
    }


def move(
    to: tuple[float, float, float] = typer.Option(..., "--to", help="target X Y Z in metres"),
    cell: str = typer.Option("sim", "--cell", help="cell config: 'sim' or a YAML file"),
    frame: Frame = typer.Option(Frame.TASK, "--frame", help="frame of the target: task or base"),
    json_out: bool = typer.Option(False, "--json", help="print the result as JSON"),
    timeout: float = typer.Option(0.0, "--timeout", help="motion timeout in seconds; 0 = from the dry run"),
) -> None:
    """Move the tool tip to X Y Z (orientation held) and report the final error in mm."""
    from runtime.cell import open_cell, rearm_hint, wait_commandable
    from runtime.cell_config import CellKind, load_cell_config

    try:
        cfg = load_cell_config(None if cell == "sim" else Path(cell))
    except ConfigError as e:
        typer.echo(str(e), err=True)
        raise typer.Exit(code=ExitCode.USAGE) from e
    if not (math.isfinite(timeout) and timeout >= 0.0):
        typer.echo(f"--timeout must be finite and >= 0 s, got {timeout}", err=True)
        raise typer.Exit(code=ExitCode.USAGE)
    if not all(math.isfinite(v) for v in to):
        typer.echo(f"--to must be 3 finite numbers [m], got {list(to)}", err=True)
        raise typer.Exit(code=ExitCode.USAGE)
    target = (float(to[0]), float(to[1]), float(to[2]))
    if cfg.kind is not CellKind.SIM:  # a real arm moves only on a word typed by the operator at a terminal
        if not stdin_is_terminal():
            typer.echo("a real cell needs the operator at a terminal to confirm the motion (no motion)", err=True)
            raise typer.Exit(code=ExitCode.USAGE)
        prompt = (
            f"Move the tool tip of cell {cfg.name!r} to {list(target)} m ({frame.value} frame)? "
            f"Type '{CONFIRM_WORD}' to move (anything else cancels): "
        )
        try:
            confirmed = typed_confirmation(input, prompt, CONFIRM_WORD)
        except KeyboardInterrupt:
            typer.echo("\nCtrl-C at the confirmation: nothing was sent", err=True)
            raise typer.Exit(code=ExitCode.ABORTED) from None
        if not confirmed:
            typer.echo("not confirmed: nothing was sent", err=True)
            raise typer.Exit(code=ExitCode.REFUSED)
    guard = InterruptGuard(lambda t: typer.echo(t, err=True))
    with guard:  # the first Ctrl-C stops the motion (the executor's safe stop); later ones cannot cut it short
        try:
            with open_cell(cfg) as c:
                wait_commandable(c.arm, hint=rearm_hint(cfg))
                with Executor.from_cell(c) as ex:
                    result = ex.move_to(target, frame, timeout=timeout or None)
        except (CauteryRuntimeError, HardwareError) as e:  # HardwareError: a device that failed to open
            typer.echo(f"move refused: {type(e).__name__}: {e}", err=True)
            raise typer.Exit(code=ExitCode.REFUSED) from e
        except KeyboardInterrupt:
            typer.echo(
                f"{guard.reason or 'interrupted'}: stopped outside the motion (before it, or after it had ended); "
                "the arm holds",
                err=True,
            )
            raise typer.Exit(code=ExitCode.ABORTED) from None
    summary = result_summary(result, target, frame)
    if json_out:
        typer.echo(json.dumps(summary, indent=2))
    else:
        err = summary["final_error_mm"]
        err_text = "unknown" if err is None else f"{err:.3f} mm"
        typer.echo(
            f"{result.status.value}: tip to {list(target)} m ({frame.value} frame), final error {err_text}; "
            f"{result.setpoints_sent} setpoints"
        )
        if result.status.value != "done":
            typer.echo(f"  {result.message}")
        for ev in summary["events"]:
            typer.echo(f"  safety event [{ev['phase']}] {ev['action']}: {ev['message']}")
    raise typer.Exit(code=exit_code(result))
