"""``cautery log …``: inspect trial logs (``info``, ``timeline``) and rescue a killed trial's log (``recover``).

Exit status (``runtime.cli.exit_codes.ExitCode``): 0 the log was read (a truncated log too: it is flagged in
the output), 2 the file is not a readable MCAP log or the recovery could not be written (the message names the
file and what is wrong) — as ``cautery replay`` does for an unusable log.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

from runtime.cli.exit_codes import ExitCode
from runtime.cli.output_paths import check_output_file
from runtime.trial_log.errors import TrialLogError
from runtime.trial_log.reader import damage_summary
from runtime.trial_log.recover import recover as recover_log
from runtime.trial_log.summary import log_info
from runtime.trial_log.timeline import log_timeline

__all__ = ["app", "info", "recover", "timeline"]

app = typer.Typer(help="Trial logs (MCAP): summarise, list what happened, recover.", no_args_is_help=True)


def _fail(message: str) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code=ExitCode.USAGE)


def _show(read: Callable[[Path], Any], log: Path, as_json: bool) -> None:
    """Print what ``read(log)`` returns (its ``to_dict()`` as JSON, or its ``render()``); exit 2 naming the
    file when it is not a readable log."""
    try:
        result = read(log)
    except TrialLogError as e:
        raise _fail(str(e)) from e
    typer.echo(json.dumps(result.to_dict(), indent=2) if as_json else result.render())


@app.command("info")
def info(
    log: Annotated[Path, typer.Argument(help="the trial log (.mcap)")],
    as_json: Annotated[bool, typer.Option("--json", help="print the summary as JSON")] = False,
) -> None:
    """Summarise a trial log: topics with counts, types and rates, duration, outcome, metadata, attachments,
    and whether it was truncated (a killed trial) or closed cleanly."""
    _show(log_info, log, as_json)


@app.command("timeline")
def timeline(
    log: Annotated[Path, typer.Argument(help="the trial log (.mcap)")],
    as_json: Annotated[bool, typer.Option("--json", help="print the timeline as JSON")] = False,
) -> None:
    """What happened, in order: the trial's states, operator actions, safety events with value and bound,
    e-stops, every change of the cautery command and of the unit's status (repeats counted), and the mock
    cell's events (a cut registered, or missed and why). A truncated log shows what was readable."""
    _show(log_timeline, log, as_json)


@app.command("recover")
def recover(
    log: Annotated[Path, typer.Argument(help="the (truncated) trial log")],
    out: Annotated[Path, typer.Argument(help="the complete log to write (.mcap; must not exist)")],
) -> None:
    """Rewrite everything readable of a killed trial's log as a complete MCAP file (indexes, summary)."""
    check_output_file(out, "OUT", (".mcap",))
    try:
        report = recover_log(log, out)
    except TrialLogError as e:
        raise _fail(str(e)) from e
    state = f"source truncated: {report.reason}" if report.source_truncated else "source was complete"
    if report.damaged:
        state += f"; {damage_summary(report.damaged)}"
    if report.orphaned:
        state += f"; {report.orphaned} message(s) on channels the source no longer describes, not copied"
    typer.echo(
        f"recovered {report.messages} messages, {report.attachments} attachments, "
        f"{report.metadata_records} metadata records into {report.output} ({state})"
    )


if __name__ == "__main__":
    app()
