"""Progress reporting for training: rich progress bars on a terminal, periodic plain lines in a log file."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

__all__ = ["Advance", "progress", "log"]

Advance = Callable[..., None]
"""``advance(n=1, **info)``: n more units done; ``info`` (e.g. loss=…) is shown beside the bar."""

_console = Console(stderr=True)


def log(message: str) -> None:
    """One timestamped line on stderr (the run's log)."""
    _console.print(f"[{time.strftime('%H:%M:%S')}] {message}", highlight=False, soft_wrap=True)


def _fmt(info: dict[str, object]) -> str:
    return " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in info.items())


@contextmanager
def progress(description: str, total: int, enabled: bool = True, every_s: float = 20.0) -> Iterator[Advance]:
    """A progress bar over ``total`` units; yields ``advance``. Not a terminal: a line every ``every_s`` s."""
    if not enabled:
        yield lambda n=1, **info: None
        return
    if _console.is_terminal and sys.stderr.isatty():
        cols = (
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            TextColumn("{task.fields[info]}"),
        )
        with Progress(*cols, console=_console, transient=False) as bar:
            task = bar.add_task(description, total=total, info="")

            def advance(n: int = 1, **info: object) -> None:
                bar.update(task, advance=n, info=_fmt(info))

            yield advance
        return
    state = {"done": 0, "last": time.monotonic(), "t0": time.monotonic()}

    def advance_plain(n: int = 1, **info: object) -> None:
        state["done"] += n
        now = time.monotonic()
        if now - state["last"] >= every_s or state["done"] >= total:
            state["last"] = now
            el = now - state["t0"]
            log(f"{description}: {int(state['done'])}/{total} ({el:.0f} s) {_fmt(info)}")

    yield advance_plain
