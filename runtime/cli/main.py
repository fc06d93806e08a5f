"""The ``cautery`` command line's entry point.

The whole app (:mod:`runtime.cli.app`) imports the calibration, the model stacks and the mock cell's
renderer, about 2 s before anything runs. ``cautery estop`` must not wait for them: it runs from a small app of
its own (:mod:`runtime.cli.estop`; 0.95–1.28 s for the whole command, its publish about 0.5 s in).
``from runtime.cli.main import app`` gives the whole app.
"""

from __future__ import annotations

import contextlib
import faulthandler
import os
import signal
import sys
from collections.abc import Iterator
from typing import Any

from runtime.cli.exit_codes import ExitCode
from runtime.cli.interrupts import GUARDED_SIGNALS

__all__ = ["main"]  # and `app`, the whole app, imported on first use (__getattr__)


def __getattr__(name: str) -> Any:
    if name == "app":  # imported on first use: the e-stop path never pays for it
        from runtime.cli.app import app

        return app
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def main() -> None:
    """Console-script entry point.

    ``kill -USR1 <pid>`` prints every thread's Python stack to stderr (a hung process can be diagnosed
    without stopping it; the process goes on). A Ctrl-C (SIGTERM, SIGHUP) while the command line imports what
    it needs ends it at once: exit 4, nothing started (:func:`_signals_held`).
    """
    with _signals_held():  # typer, then the command's modules: ~2 s in which nothing has started yet
        if hasattr(signal, "SIGUSR1"):
            faulthandler.register(signal.SIGUSR1, file=sys.stderr, all_threads=True)
        from runtime.cli.usage_errors import run_app

        if sys.argv[1:2] == ["estop"]:
            import typer

            from runtime.cli.estop import estop

            estop_app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
            estop_app.command()(estop)
            app, args, prog = estop_app, sys.argv[2:], "cautery estop"
        else:
            from runtime.cli.app import app

            args, prog = None, None
    run_app(app, args, prog_name=prog)  # Typer's standalone mode, with the value given in a bad option's message


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """While the block runs, Ctrl-C, SIGTERM and SIGHUP end the process at once with one line and exit 4
    (aborted): only imports run there, nothing to stop or close — a Ctrl-C in the middle of a library's import
    left a traceback, exit 130, or an open3d ``ImportError`` (exit 1), and a SIGTERM to a spawned mock waited
    for its imports. The previous handlers come back after the block."""
    previous: dict[signal.Signals, Any] = {}

    def leave(signum: int, _frame: Any) -> None:
        name = signal.Signals(signum).name
        os.write(2, f"cautery: {name} while starting: aborted before anything was started (nothing sent)\n".encode())
        os._exit(int(ExitCode.ABORTED))

    for sig in GUARDED_SIGNALS:
        previous[sig] = signal.signal(sig, leave)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    main()
