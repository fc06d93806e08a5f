"""Output files named on the command line (``--png``, ``--out``): checked before any work is done.

A picture path in a folder that cannot be written used to fail after the whole capture/plan/replay had run,
with a traceback (and ``--png /tmp`` silently wrote ``/tmp.png``). :func:`check_output_file` refuses such a
path up front with a usage error (exit status 2) naming the option, the path and what is expected.
"""

from __future__ import annotations

import os
from pathlib import Path

import typer

__all__ = ["check_output_file"]


def check_output_file(path: Path, option: str, suffixes: tuple[str, ...]) -> Path:
    """Return ``path`` when a file can be written there (its folder must exist; nothing is created).

    Args:
        path: the file named on the command line.
        option: the option's name for the message (``"--png"``).
        suffixes: accepted file endings, lower case with the dot (``(".png",)``).

    Raises:
        typer.BadParameter: a directory, another ending, or a folder that does not exist or cannot be written.
    """
    shown = str(path)
    if path.is_dir():
        raise typer.BadParameter(f"{shown!r} is a directory; expected a file ending in {' or '.join(suffixes)}",
                                 param_hint=option)  # fmt: skip
    if path.suffix.lower() not in suffixes:
        raise typer.BadParameter(
            f"{shown!r} does not end in {' or '.join(suffixes)} (the format follows the ending)", param_hint=option
        )
    folder = path.parent
    if not folder.is_dir():
        raise typer.BadParameter(
            f"the folder {str(folder)!r} of {shown!r} does not exist (create it first)", param_hint=option
        )
    if not os.access(folder, os.W_OK | os.X_OK):
        raise typer.BadParameter(f"the folder {str(folder)!r} is not writable", param_hint=option)
    if path.exists() and not os.access(path, os.W_OK):
        raise typer.BadParameter(f"{shown!r} exists and is not writable", param_hint=option)
    return path
