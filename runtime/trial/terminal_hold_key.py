"""The cautery enable held on the terminal: the operator holds a key (SPACE) down for energy.

:class:`TerminalHoldKey` puts the terminal in cbreak mode (each key read as it comes, no echo; Ctrl-C still
interrupts; Ctrl-Z and Ctrl-\\ arrive as plain keys, so they can neither suspend the control loop mid-cut nor
kill it with the terminal left in this mode), reads it on a thread of its own and feeds the hold key's events
to a :class:`~runtime.trial.key_hold.KeyHold`: the key counts as held while its auto-repeat arrives (see that
module). An auto-repeat comes one key at a time: a read that brings anything else — another key, several
bytes at once (a paste, a burst that queued up) — breaks the run, so a paste of spaces or of text cannot pass
for a held key. Keys typed before :meth:`TerminalHoldKey.start` are discarded, so a key pressed while the plan
was shown cannot count. :meth:`TerminalHoldKey.stop` restores the terminal as it was.

Fail closed: no terminal (a pipe, a closed stdin) refuses :meth:`start` with
:class:`~runtime.errors.OperatorInputError`; a reader that ends (end of input, a read error) leaves the key
released — the hold fades within the repeat gap and is not rebuilt.
"""

from __future__ import annotations

import os
import select
import sys
import termios
import threading
import time
from collections.abc import Callable
from contextlib import suppress
from typing import Any

from hardware.realtime import mark_io_thread
from runtime.errors import OperatorInputError
from runtime.trial.key_hold import KeyHold, KeyHoldTiming

__all__ = ["HOLD_KEY", "TerminalHoldKey"]

HOLD_KEY = b" "
"""The key the operator holds for energy (SPACE)."""

_POLL_S = 0.05  # how often the reader looks at its stop flag while no key arrives [s]


class TerminalHoldKey:
    """A held key on a terminal (see the module docstring).

    Args:
        fd: the terminal's file descriptor; None = standard input's, looked up at :meth:`start`.
        key: the single byte the operator holds (default SPACE).
        timing: how a held key is told from taps.
        clock: monotonic clock [s] (the reader stamps events with it; :meth:`held` compares with it).
    """

    def __init__(
        self,
        fd: int | None = None,
        key: bytes = HOLD_KEY,
        timing: KeyHoldTiming | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not isinstance(key, bytes) or len(key) != 1:
            raise OperatorInputError(f"TerminalHoldKey: key must be one byte, got {key!r}")
        if fd is not None and (isinstance(fd, bool) or not isinstance(fd, int) or fd < 0):
            raise OperatorInputError(f"TerminalHoldKey: fd must be a file descriptor (int >= 0) or None, got {fd!r}")
        self._fd = fd
        self._key = key[0]
        self._hold = KeyHold(timing)
        self._clock = clock
        self._lock = threading.Lock()  # start/stop
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._saved: list[Any] | None = None  # the terminal's attributes before start [termios]
        self._active_fd: int | None = None
        self.reader_error = ""
        """Why the reader ended before :meth:`stop`, if it did ("" otherwise)."""
        self.key_events = 0
        """Events of the hold key read since :meth:`start`."""

    @property
    def key_name(self) -> str:
        return "SPACE" if self._key == HOLD_KEY[0] else repr(chr(self._key))

    def start(self) -> None:
        """Take the terminal (cbreak, no echo), discard what was typed before, start reading; idempotent.

        Raises:
            OperatorInputError: the input is not a terminal (naming it), or its mode cannot be set.
        """
        with self._lock:
            if self._thread is not None:
                return
            fd = self._fd if self._fd is not None else _stdin_fd()
            if not os.isatty(fd):
                raise OperatorInputError(
                    f"the cautery enable is a key held on a terminal; file descriptor {fd} is not a terminal "
                    "(a pipe, a file or a closed input cannot hold it)"
                )
            try:
                saved = termios.tcgetattr(fd)
            except (termios.error, OSError) as e:
                raise OperatorInputError(f"cannot read the mode of terminal fd {fd}: {e}") from e
            try:
                _key_by_key(fd, saved)
                termios.tcflush(fd, termios.TCIFLUSH)  # keys typed before this moment do not count
                self._hold.reset()
                self._stop.clear()
                self.reader_error = ""
                self.key_events = 0
                thread = threading.Thread(target=self._read, args=(fd,), name="cautery-hold-key", daemon=True)
                thread.start()
            except BaseException as e:  # the terminal is given back as it was, whatever failed
                _restore(fd, saved)
                if isinstance(e, (termios.error, OSError, RuntimeError)):
                    raise OperatorInputError(f"cannot read terminal fd {fd} key by key: {e}") from e
                raise
            self._saved, self._active_fd, self._thread = saved, fd, thread
            mark_io_thread(thread)  # it takes the interpreter lock at the key's repeat rate: below the loop

    def held(self) -> bool:
        """True while the key is held (its auto-repeat arriving). Never blocks."""
        return self._thread is not None and self._hold.held_now(self._clock)

    def stop(self) -> None:
        """Release the key, stop reading, restore the terminal; idempotent, never raises."""
        with self._lock:
            self._hold.reset()
            self._stop.set()
            thread, self._thread = self._thread, None
            if thread is not None:
                thread.join(timeout=1.0)
            fd, saved = self._active_fd, self._saved
            self._active_fd = self._saved = None
            if fd is not None and saved is not None:
                with suppress(termios.error, OSError):  # the terminal is gone: nothing to flush
                    termios.tcflush(fd, termios.TCIFLUSH)  # held-key repeats must not reach the next prompt
                _restore(fd, saved)

    def __enter__(self) -> TerminalHoldKey:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _read(self, fd: int) -> None:
        hold, key, clock, stop = self._hold, self._key, self._clock, self._stop
        try:
            while not stop.is_set():
                ready, _, _ = select.select([fd], [], [], _POLL_S)
                if not ready:
                    continue
                data = os.read(fd, 64)
                if not data:
                    self.reader_error = "end of input"
                    break
                t = clock()
                self.key_events += data.count(key)
                if len(data) == 1 and data[0] == key:
                    hold.press(t)
                else:  # another key, or several at once (a paste, a queued burst): not a held key
                    hold.reset()
        except (OSError, ValueError) as e:
            self.reader_error = f"{type(e).__name__}: {e}"
        finally:
            hold.reset()


def _key_by_key(fd: int, saved: list[Any]) -> None:
    """cbreak (no line editing, no echo), reads of one byte or more, Ctrl-C kept; suspend and quit disabled."""
    cc: list[Any] = list(saved[6])
    lflag = (int(saved[3]) & ~(termios.ICANON | termios.ECHO)) | termios.ISIG
    cc[termios.VMIN], cc[termios.VTIME] = 1, 0
    for name in ("VSUSP", "VQUIT", "VDSUSP"):
        if hasattr(termios, name):
            cc[getattr(termios, name)] = b"\x00"  # _POSIX_VDISABLE on Linux: the key is a plain byte
    termios.tcsetattr(fd, termios.TCSANOW, [saved[0], saved[1], saved[2], lflag, saved[4], saved[5], cc])


def _restore(fd: int, saved: list[Any]) -> None:
    """Give the terminal its mode back; never raises (a terminal that is gone has nothing to restore)."""
    with suppress(termios.error, OSError):
        termios.tcsetattr(fd, termios.TCSANOW, saved)


def _stdin_fd() -> int:
    try:
        return sys.stdin.fileno()
    except (AttributeError, ValueError, OSError) as e:  # replaced, closed or detached standard input
        raise OperatorInputError(f"the cautery enable is a key held on a terminal; standard input has none: {e}") from e
