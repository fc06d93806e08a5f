"""``cautery trial``: one whole trial, with progress, the plan review, the operator's confirmation.

Exit status (``runtime.cli.exit_codes.ExitCode``): 0 success, 3 refused (no motion after the refusal; end of
input at a prompt declines), 4 aborted (Ctrl-C, SIGTERM, SIGHUP, e-stop: cautery off, arm stopped), 5 fault
(safety violation or device fault: cautery off, arm stopped), 6 success whose log is incomplete (a disk error,
dropped messages), 2 bad command line or config. The first Ctrl-C
aborts (during motion it is the executor's safe stop); further ones are ignored so that the stop and the log's
close finish. On a real cell the confirmations must be typed at a terminal (stdin a TTY); ``--yes`` is only
for the mock cell with loopback zenoh endpoints.
"""

from __future__ import annotations

import json
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer

from runtime.cli.exit_codes import ExitCode
from runtime.cli.interrupts import InterruptGuard
from runtime.cli.motion_gate import non_loopback_endpoints, stdin_is_terminal
from runtime.cli.seed_options import seed_option, seeded_cell

__all__ = ["trial"]

_EXIT = {"success": ExitCode.OK, "refused": ExitCode.REFUSED, "aborted": ExitCode.ABORTED, "fault": ExitCode.FAULT}


def _show_plan(console: Any, plan: dict[str, Any]) -> None:
    from rich.table import Table

    t = Table(title="Plan — review before any motion", show_header=False)
    end = plan.get("end_point_task")
    t.add_row(
        "chosen end point (task frame)", "—" if end is None else "(" + ", ".join(f"{v:+.4f}" for v in end) + ") m"
    )
    d = plan.get("distance_from_tool_m")
    t.add_row("distance from the tool tip", "—" if d is None else f"{d * 1000:.1f} mm")
    t.add_row("predicted return", f"{plan.get('predicted_return', float('nan')):.4g}")
    g = plan.get("gate", {})
    if g:
        t.add_row(
            "out-of-distribution gate",
            f"{g['score']:.3g} m² vs {g['threshold']:.3g} m² → " + ("accepted" if g["accepted"] else "REFUSED"),
        )
    t.add_row("truncation step", str(plan.get("truncation_index")))
    t.add_row("rollouts", f"{plan.get('rollouts')} × {plan.get('horizon')}, chosen #{plan.get('chosen_index')}")
    console.print(t)


def trial(
    cell: str = typer.Option("sim", "--cell", help="cell config: 'sim' or a YAML file"),
    seed: int | None = seed_option(),
    yes: bool = typer.Option(
        False,
        "--yes",
        help="mock cell on loopback only (refused on a real cell): confirm the plan and hold the enable unasked",
    ),
    models: Path | None = typer.Option(
        None, "--models", help="model stack folder (default: the cell's models.stack, else the shipped stack)"
    ),
    log_dir: Path | None = typer.Option(None, "--log-dir", help="override the cell's log directory"),
    as_json: bool = typer.Option(False, "--json", help="print the result as one JSON object on stdout"),
) -> None:
    """Run a whole trial: preflight, capture, plan, review, approach, cut, retract."""
    from rich.console import Console

    from runtime.cell_config import CellKind, load_cell_config
    from runtime.errors import CauteryRuntimeError, ConfigError
    from runtime.trial import PreapprovedOperator, TerminalOperator, TrialOptions, TrialRunner, TrialState

    console = Console(stderr=True)
    try:
        cfg = load_cell_config(None if cell == "sim" else Path(cell))
        cfg, seed = seeded_cell(cfg, seed)
        if log_dir is not None:
            cfg = cfg.with_overrides(log={"dir": log_dir})
    except ConfigError as e:
        console.print(f"[red]{e}[/red]")
        raise typer.Exit(ExitCode.USAGE) from e
    if yes and cfg.kind is not CellKind.SIM:
        console.print(
            "[red]--yes is refused on a real cell: the operator must confirm the plan and hold the cautery enable[/red]"
        )
        raise typer.Exit(ExitCode.USAGE)
    if yes and (remote := non_loopback_endpoints((*cfg.zenoh.connect, *cfg.zenoh.listen))):
        console.print(
            f"[red]--yes is refused: cell {cfg.name!r} has zenoh endpoints that leave this machine {remote}; "
            "the mock cell runs on loopback, anything else may be a real arm — confirm by typing instead[/red]"
        )
        raise typer.Exit(ExitCode.USAGE)
    if cfg.kind is not CellKind.SIM and not stdin_is_terminal():
        console.print(
            "[red]a real cell needs the operator at a terminal: stdin is not one, so the plan could not be "
            "confirmed by a person (no motion)[/red]"
        )
        raise typer.Exit(ExitCode.USAGE)
    runner_box: dict[str, Any] = {}
    prompting = threading.Event()

    def progress(state: TrialState, detail: str) -> None:
        style = {"refused": "yellow", "aborted": "yellow", "fault": "red", "done": "green"}.get(state.value, "cyan")
        console.print(f"[{style}]● {state.value:<9}[/{style}] {detail}")
        if state is TrialState.REVIEW and "runner" in runner_box:
            _show_plan(console, runner_box["runner"].plan_summary)

    if yes:
        operator: Any = PreapprovedOperator()
    else:

        def ask(prompt: str) -> str:
            r = runner_box.get("runner")
            prompting.set()
            try:
                if r is not None and r.abort_requested:  # an abort that landed just before the prompt
                    raise KeyboardInterrupt("operator abort")
                return str(console.input(f"[bold]{prompt}[/bold]"))
            finally:
                prompting.clear()

        operator = TerminalOperator(ask=ask, show=lambda t: console.print(t))
    try:
        options = TrialOptions(seed=seed, models=models, cell_file=None if cell == "sim" else Path(cell))
        runner = TrialRunner(cfg, options, operator, progress)
    except CauteryRuntimeError as e:
        console.print(f"[red]{e}[/red]")
        raise typer.Exit(ExitCode.USAGE) from e
    runner_box["runner"] = runner
    # Ctrl-C / SIGTERM / SIGHUP: the first one aborts (during motion: the executor's safe stop); it interrupts
    # only a prompt (every other state checks the abort itself); any further one is ignored, so the stop, the
    # cell's close and the log's close run to the end (see runtime.cli.interrupts).
    # After the report the process only closes: a reflex Ctrl-C then must not replace the trial's exit status
    # (a FAULT's 5 read as 130), so the guard is final: a later signal ends the process with that status.
    guard = InterruptGuard(
        lambda t: console.print(f"[yellow]{t}[/yellow]"), runner.abort, prompting.is_set, final=True
    )
    with guard:
        try:
            result = runner.run()
        except KeyboardInterrupt:  # only from a prompt outside the runner's own handling: nothing moved
            guard.final_status = ExitCode.ABORTED
            console.print("[bold yellow]trial ABORTED[/bold yellow] — before any motion")
            raise typer.Exit(ExitCode.ABORTED) from None
        except Exception as e:  # noqa: BLE001 - the runner reports every ending; this is a bug, said plainly
            guard.final_status = ExitCode.FAULT
            why = f"{type(e).__name__}: {e}"
            _tell(lambda: console.print(f"[bold red]trial FAULT[/bold red] — internal error: {why}"))
            raise typer.Exit(ExitCode.FAULT) from e
        guard.final_status = exit_code(result)
        _tell(lambda: _report(console, result, as_json))
        raise typer.Exit(guard.final_status)


def exit_code(result: Any) -> ExitCode:
    """The exit status of a trial's result: its outcome's; a success whose log is not whole is 6."""
    code = _EXIT[result.outcome.value]
    if code is ExitCode.OK and result.log_error is not None:
        return ExitCode.LOG_INCOMPLETE
    return code


def _tell(show: Callable[[], None]) -> None:
    """Show the report; a display that is gone (a broken pipe, which rich turns into SystemExit, or a closed
    terminal) must not replace the trial's exit status with its own."""
    try:
        show()
    except (Exception, SystemExit):  # noqa: BLE001, S110 - the exit status and the log still tell
        pass


def _report(console: Any, result: Any, as_json: bool) -> None:
    d = result.to_dict()
    if as_json:
        print(json.dumps(d, indent=2))
    style = {"success": "green", "refused": "yellow", "aborted": "yellow"}.get(result.outcome.value, "red")
    console.print(
        f"[bold {style}]trial {result.outcome.value.upper()}[/bold {style}]"
        + (f" — {result.reason}" if result.reason else "")
    )
    if result.sim:
        s = result.sim
        ta = s.get("true_attachment_task")
        if ta is not None:
            dist = s.get("distance_to_truth_m")
            console.print(
                "  sim truth: attachment ("
                + ", ".join(f"{v:+.4f}" for v in ta)
                + ") m"
                + ("" if dist is None else f", planned end point {dist * 1000:.1f} mm from it")
            )
        if result.execution:  # the arm moved: did the mock unit see a cut? (before any motion: nothing to say)
            console.print(f"  sim: mock unit registered the cut: {'yes' if s.get('cut_registered') else 'no'}")
    t = result.timings
    if t:
        console.print("  timings: " + ", ".join(f"{k} {v:.2f} s" for k, v in t.items()))
    console.print(
        f"  log: {result.log_path}" if result.log_path is not None else "  log: none (the log directory was refused)"
    )
    if result.log_error is not None:
        console.print(
            f"  [bold red]log INCOMPLETE[/bold red]: {result.log_error} — it keeps what was flushed; "
            f"cautery log recover {result.log_path} <new file>",
            soft_wrap=True,
        )
    if result.log_path is not None and result.outcome.value != "success":
        console.print(f"  what happened, in order: cautery log timeline {result.log_path}", soft_wrap=True)
    for line in result.safety_events[:10]:
        console.print(f"  safety event: {line}")
    sys.stdout.flush()
