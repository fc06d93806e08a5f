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

from runtime.cli.exit_codes import ExitCode

__all__ = ["STDOUT_CLOSED", "given_value", "run_app"]

_TYPER_CTRL_C = 130
"""What Typer returns for a KeyboardInterrupt that escaped the command (its standalone mode exits with it)."""

STDOUT_CLOSED = 141
"""Exit status when stdout's reader ended first: 128 + SIGPIPE, what a shell reports for a program the pipe
ended (Python ignores SIGPIPE and gets ``BrokenPipeError`` instead; it exited 1 with no word)."""


def _stdout_closed() -> None:
    """Exit :data:`STDOUT_CLOSED` with one line on stderr; stdout pointed at /dev/null first, so the
    interpreter's own flush at exit does not fail on the closed pipe."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.__stdout__.fileno() if sys.__stdout__ is not None else 1)
    except (OSError, ValueError):  # no stdout at all
        pass
    try:
        print("cautery: stdout closed by its reader (a pipe that ended): the rest of the output is lost",
              file=sys.stderr)  # fmt: skip
    except OSError:  # stderr gone too
        pass
    sys.exit(STDOUT_CLOSED)


def given_value(param: Any, args: Sequence[str]) -> str | None:
    """The text given on the command line for the option ``param``, or None when it cannot be told.

    ``--seed -1`` and ``--seed=-1`` both give ``"-1"``; an option of several values gives them all, as typed
    (``--to a b c`` → ``"a b c"``: which one was bad is not known). None for an argument (not an option), a
    flag, an option given more than once (which one was bad is not known) and an option not on the line.
    """
    # duck-typed: Typer's option class (its own copy of click's since 0.23) or click's
    if getattr(param, "param_type_name", None) != "option" or getattr(param, "is_flag", False):
        return None
    nargs = getattr(param, "nargs", 1)
    if not isinstance(nargs, int) or nargs < 1 or getattr(param, "multiple", False):
        return None
    opts = (*getattr(param, "opts", ()), *getattr(param, "secondary_opts", ()))
    names = [n for n in opts if isinstance(n, str) and n.startswith("-")]
    found: list[str] = []
    i = 0
    while i < len(args):
        a = args[i]
        if a == "--":
            break
        if a in names:
            if i + nargs < len(args):
                found.append(" ".join(args[i + 1 : i + 1 + nargs]))
            i += 1 + nargs
            continue
        for n in names:
            if nargs == 1 and n.startswith("--") and a.startswith(n + "="):
                found.append(a[len(n) + 1 :])
        i += 1
    return found[0] if len(found) == 1 else None


def _rich(app: Any) -> bool:
    """Typer's own choice between its rich panels and click's plain text (``TYPER_USE_RICH``, the app's
    ``rich_markup_mode``)."""
    from typer import core

    return bool(getattr(core, "HAS_RICH", False)) and getattr(app, "rich_markup_mode", None) is not None


def _show(e: Any, rich: bool) -> None:
    """A usage error as Typer's standalone mode shows it."""
    if rich:
        try:
            from typer import rich_utils

            rich_utils.rich_format_error(e)
            return
        except ImportError:  # rich not installed after all: the plain text says the same
            pass
    e.show()


def run_app(app: Any, args: Sequence[str] | None = None, prog_name: str | None = None) -> None:
    """Run the Typer ``app`` on ``args`` (default ``sys.argv[1:]``) as ``prog_name`` and exit with its code.

    Exit codes as in Typer's standalone mode — a command's ``typer.Exit`` code (or ``sys.exit``'s), 0 after a
    command returns None, 2 for a usage error, 1 for an abort — but 4 (aborted) for a Ctrl-C that no
    command's own guard caught, and 141 when stdout's reader ended first. (Outside standalone mode Typer
    returns an ``Exit``'s code as the call's value, so a command here must not return an int of its own.)
    """
    argv = list(sys.argv[1:] if args is None else args)
    rich = _rich(app)
    try:
        rv = app(args=argv, prog_name=prog_name, standalone_mode=False)
    except BrokenPipeError:  # the reader of stdout ended (`… | head`): say so, once, and exit as SIGPIPE would
        _stdout_closed()
    except SystemExit as e:  # Typer's own answer to a closed stdout: exit 1, stdout wrapped, no word
        if e.code == 1 and type(sys.stdout).__name__ == "PacifyFlushWrapper":
            _stdout_closed()
        raise
    except typer.BadParameter as e:
        given = given_value(e.param, argv)
        if given is not None and repr(given) not in e.message:
            e.message = f"{e.message} (given: {given!r})"
        _show(e, rich)
        sys.exit(e.exit_code)
    except typer.Abort:
        if rich:
            from typer import rich_utils

            rich_utils.rich_abort_error()
        else:
            print("Aborted!", file=sys.stderr)
        sys.exit(1)
    except typer.TyperException as e:  # every other usage error (click's ClickException under Typer's name)
        if not hasattr(e, "show"):
            raise
        _show(e, rich)
        sys.exit(getattr(e, "exit_code", 2))
    if rv == _TYPER_CTRL_C:  # a Ctrl-C no command's own guard caught (its setup, before it starts anything)
        print("cautery: interrupted (Ctrl-C) before the command started anything: aborted", file=sys.stderr)
        sys.exit(int(ExitCode.ABORTED))
    sys.exit(rv if isinstance(rv, int) and not isinstance(rv, bool) else 0)
