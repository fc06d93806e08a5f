"""Running the ``cautery`` app with usage errors that show what was given.

Typer names the option and the rule of a bad value (``Invalid value for '--seed': Input should be greater than
or equal to 0``) but not the value itself. :func:`run_app` runs the app as Typer's standalone mode would — the
same exit codes, the same error panel — and adds the value as typed on the command line to a bad parameter's
message (``… (given: '-1')``).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

import typer

__all__ = ["given_value", "run_app"]


def given_value(param: Any, args: Sequence[str]) -> str | None:
    """The text given on the command line for the option ``param`` (its last occurrence), or None.

    ``--seed -1`` and ``--seed=-1`` both give ``"-1"``; an argument (not an option), a flag or an option that
    is not on the line gives None.
    """
    # duck-typed: Typer's option class (its own copy of click's since 0.23) or click's
    if getattr(param, "param_type_name", None) != "option" or getattr(param, "is_flag", False):
        return None
    opts = (*getattr(param, "opts", ()), *getattr(param, "secondary_opts", ()))
    names = [n for n in opts if isinstance(n, str) and n.startswith("-")]
    found: str | None = None
    i = 0
    while i < len(args):
        a = args[i]
        if a == "--":
            break
        if a in names:
            if i + 1 < len(args):
                found = args[i + 1]
            i += 2
            continue
        for n in names:
            if n.startswith("--") and a.startswith(n + "="):
                found = a[len(n) + 1 :]
        i += 1
    return found


def _show(e: Any) -> None:
    """Typer's error panel for a usage error, or click's plain text when that is not available."""
    try:
        from typer import rich_utils

        rich_utils.rich_format_error(e)
    except Exception:  # noqa: BLE001 - no rich (or its API moved): the plain text says the same
        e.show()


def run_app(app: Any, args: Sequence[str] | None = None, prog_name: str | None = None) -> None:
    """Run the Typer ``app`` on ``args`` (default ``sys.argv[1:]``) as ``prog_name`` and exit with its code.

    Exit codes as in Typer's standalone mode: a command's ``typer.Exit`` code, 0 after a command returns, 2
    for a usage error, 1 for an abort, 130 for Ctrl-C.
    """
    argv = list(sys.argv[1:] if args is None else args)
    try:
        rv = app(args=argv, prog_name=prog_name, standalone_mode=False)
    except typer.BadParameter as e:
        given = given_value(e.param, argv)
        if given is not None and repr(given) not in e.message:
            e.message = f"{e.message} (given: {given!r})"
        _show(e)
        sys.exit(e.exit_code)
    except typer.Abort:
        print("Aborted!", file=sys.stderr)
        sys.exit(1)
    except typer.TyperException as e:  # every other usage error (click's ClickException under Typer's name)
        if not hasattr(e, "show"):
            raise
        _show(e)
        sys.exit(getattr(e, "exit_code", 2))
    sys.exit(rv if isinstance(rv, int) and not isinstance(rv, bool) else 0)
