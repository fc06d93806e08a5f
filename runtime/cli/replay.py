"""``cautery replay LOG``: re-run perception and planning from a trial log and compare with the logged decision.

Exit status: 0 reproduced bit for bit (or, with ``--models``, the other stack planned), 3 diverged (the
differences are listed; with ``--models``, the other stack made no plan: refused out of distribution, no
convergence, perception refused), 2 the log or the stack is unusable.
"""

from __future__ import annotations

import json
from pathlib import Path

import typer

from runtime.cli.exit_codes import ExitCode
from runtime.cli.output_paths import check_output_file

__all__ = ["replay"]


def replay(
    log: Path = typer.Argument(..., exists=True, dir_okay=False, help="the trial's .mcap file"),
    models: Path | None = typer.Option(None, "--models", help="replay with this stack instead of the logged one"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
    png: Path | None = typer.Option(
        None, "--png", help="PNG file: rollouts, chosen, measured tip path (task frame, m), convergence"
    ),
) -> None:
    """Re-run perception and planning from LOG with the logged seed; report whether the decision reproduces."""
    from runtime.errors import CauteryRuntimeError
    from runtime.replay import executed_path_task, replay_log
    from runtime.trial_log.reader import TrialLog

    if png is not None:
        check_output_file(png, "--png", (".png",))
    try:
        report = replay_log(log, models=models)
    except CauteryRuntimeError as e:
        typer.echo(f"replay failed: {e}", err=True)
        raise typer.Exit(ExitCode.USAGE) from e
    d = report.to_dict()
    if png is not None:
        if report.decision.plan is None:
            typer.echo(f"no picture written to {png}: the replay made no plan ({report.replayed})", err=True)
        else:
            from runtime.replay_plot import plot_replay

            try:
                executed = executed_path_task(TrialLog.open(log))
                plot_replay(report, executed, png)
            except CauteryRuntimeError as e:
                typer.echo(f"replay: cannot draw {png}: {e}", err=True)
                raise typer.Exit(ExitCode.USAGE) from e
            except OSError as e:
                typer.echo(f"replay: cannot write {png}: {e.strerror or e}", err=True)
                raise typer.Exit(ExitCode.USAGE) from e
            d["png"] = str(png)
    if as_json:
        print(json.dumps(d, indent=2))
    else:
        verdict = "REPRODUCED bit for bit" if report.reproduced else "DIVERGED"
        if models is not None and not report.same_stack:
            verdict = f"what stack {models} would have chosen"
        print(f"replay of {log} (plan {report.plan_id}): {verdict}")
        if report.log_damage:
            print(f"  log file: {report.log_damage} — replayed from what could be read")
        print(f"  logged:   {report.logged}")
        print(f"  replayed: {report.replayed}")
        for line in report.differences:
            print(f"  difference: {line}")
        for line in report.notes:
            print(f"  note: {line}")
        if "png" in d:
            print(f"  wrote {d['png']}")
    if models is not None and not report.same_stack:  # another stack: 0 when it planned, 3 when it made no plan
        planned = report.decision.plan is not None and report.replayed.get("status") == "planned"
        raise typer.Exit(ExitCode.OK if planned else ExitCode.REFUSED)
    raise typer.Exit(ExitCode.OK if report.reproduced else ExitCode.REFUSED)
