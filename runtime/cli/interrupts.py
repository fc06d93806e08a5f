"""Ctrl-C (and SIGTERM, SIGHUP) for the commands that may move the arm: one abort, then a safe stop left alone.

Python's default turns every Ctrl-C into a ``KeyboardInterrupt`` wherever the main thread happens to be. An
operator who presses Ctrl-C twice (or holds it) would then interrupt the safe stop itself: the executor's
close, the cell's close, the log's close — leaving the log unclosed, the mock process running, and an exit
status that says nothing. :class:`InterruptGuard` takes SIGINT, SIGTERM and SIGHUP for the duration of a
command: the FIRST one runs ``on_abort`` (in a helper thread, so that a lock the main thread holds when the
signal lands cannot deadlock it) and raises ``KeyboardInterrupt`` only when ``interruptible()`` says so (by
default always); every later one is reported and otherwise ignored, so the stop and the clean-up run to the
end. On exit the previous handlers are restored — unless a signal came, in which case the signals stay ignored
(the command is ending; a late Ctrl-C must not turn a clean abort into a death by signal). A *final* guard
(``cautery trial``: it wraps the command up to its exit status) that saw no signal instead leaves a handler
that ends the process at once with that status (after closing whatever its owner left open), so a late signal
can neither replace the status nor be ignored while the process closes its sessions and joins its threads; it
runs when the main thread next runs Python code (a wait Python can interrupt ends then; a call stuck in native
code does not — SIGKILL does). From the interpreter's exit hooks on the signals are ignored (its finalization
would reset a Python handler to the default: a signal then would kill the process). In a process that goes on
after the command (a test, a Python caller) that handler stays installed until the caller restores its own.
"""

from __future__ import annotations

import atexit
import os
import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType, TracebackType
from typing import Any

__all__ = ["GUARDED_SIGNALS", "InterruptGuard"]

GUARDED_SIGNALS: tuple[signal.Signals, ...] = tuple(
    s for s in (signal.SIGINT, getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None
)
"""The signals an operator (Ctrl-C), a supervisor (SIGTERM) or a closed terminal (SIGHUP) sends."""

_ABORT_JOIN_S = 0.5
"""How long the handler waits for ``on_abort`` before returning [s] (it goes on in its thread)."""


def _name(signum: int) -> str:
    try:
        return "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


class InterruptGuard:
    """Install for a command (a context manager, main thread only).

    Args:
        say: shows one line to the operator (must not raise; errors are swallowed).
        on_abort: called once, on the first signal, with a reason ("operator abort (Ctrl-C)").
        interruptible: on the first signal, raise ``KeyboardInterrupt`` when this returns True (default: always).
            A trial passes "the operator is at a prompt": the runner's own abort handles every other state.
        signals: which signals (default :data:`GUARDED_SIGNALS`).
        final: the command ends with the guard (it wraps everything up to its exit status, which it sets in
            :attr:`final_status` before it leaves): after the guard, any of the signals ends the process with
            that status — a reflex Ctrl-C after the report (while the process closes its sessions) cannot
            replace it with a death by signal, and a teardown waiting in Python can still be ended (SIGTERM
            too; see the module docstring for one stuck in native code).
    """

    def __init__(
        self,
        say: Callable[[str], None],
        on_abort: Callable[[str], None] | None = None,
        interruptible: Callable[[], bool] | None = None,
        signals: tuple[signal.Signals, ...] = GUARDED_SIGNALS,
        final: bool = False,
    ) -> None:
        self._say = say
        self._final = final
        self.final_status = 1
        """The exit status a signal after a final guard ends the process with (the command sets it)."""
        self._on_abort = on_abort
        self._interruptible = interruptible if interruptible is not None else (lambda: True)
        self._signals = signals
        self._previous: dict[int, Any] = {}
        self.count = 0
        """Signals received so far."""
        self.first: str | None = None
        """Name of the first signal ("Ctrl-C", "SIGTERM", ...), None before any."""

    @property
    def reason(self) -> str:
        """The abort's reason for the log and the exit message ("" before any signal)."""
        return "" if self.first is None else f"operator abort ({self.first})"

    def _tell(self, text: str) -> None:
        try:
            self._say(text)
        except (Exception, SystemExit):  # noqa: BLE001, S110 - a closed terminal (SIGHUP: EIO) or pipe (rich
            # turns a BrokenPipeError into SystemExit) must not stop the abort
            pass

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.count += 1
        if self.count > 1:
            self._tell(f"{_name(signum)} again: already stopping — letting the safe stop and the clean-up finish")
            return
        self.first = _name(signum)
        t = None
        if self._on_abort is not None:  # the abort first: telling the operator may fail or take time
            t = threading.Thread(target=self._run_abort, name="cli-abort", daemon=True)
            t.start()
        self._tell(f"{self.first}: aborting — cautery off, stopping the arm")
        if t is not None:
            t.join(_ABORT_JOIN_S)
        if self._interruptible():
            raise KeyboardInterrupt(self.reason)

    def _late(self, signum: int, frame: FrameType | None) -> None:
        """A signal after a final guard: the command has ended; the process ends now, with its exit status —
        after the fallback that closes what its owner left open (a control loop still streaming: its stop;
        a cell still open: cautery off first), which ``os._exit`` would skip with the interpreter's shutdown."""
        from runtime.exit_guard import close_left_open

        close_left_open()
        for stream in (sys.stdout, sys.stderr):  # the report may still sit in a buffer
            try:
                stream.flush()
            except Exception:  # noqa: BLE001, S110 - a closed pipe: nothing more to show
                pass
        os._exit(self.final_status)

    def _run_abort(self) -> None:
        assert self._on_abort is not None
        try:
            self._on_abort(self.reason)
        except Exception as e:  # noqa: BLE001 - reported; the stop paths of the runner go on
            self._tell(f"abort request failed: {type(e).__name__}: {e}")

    def __enter__(self) -> InterruptGuard:
        for s in self._signals:
            self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        # After an abort the process only ends: a late signal during its teardown (thread joins, zenoh) must not
        # turn a clean abort into a death by signal, so the signals stay ignored. A final guard with no signal
        # yet: a late one ends the process with the command's status (_late) until the interpreter's exit
        # hooks run, and is ignored from then on. Otherwise: restored.
        late = self._final and not self.count  # after an abort a late signal is ignored, as without final
        for s, h in self._previous.items():
            signal.signal(s, self._late if late else signal.SIG_IGN if self.count or self._final else h)
        if late:  # from the interpreter's exit on, ignored: its finalization resets a Python handler to the
            atexit.register(self._ignore_from_now)  # default, and a signal then would kill the process
        self._previous.clear()

    def _ignore_from_now(self) -> None:
        for s in self._signals:
            if signal.getsignal(s) == self._late:
                signal.signal(s, signal.SIG_IGN)
