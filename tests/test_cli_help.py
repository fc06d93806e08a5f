"""Every ``cautery`` option has a help text, and none loses its words to rich markup (``help="lift [m]"``
was shown as "lift" — the unit silently gone — because rich reads ``[m]`` as a style tag)."""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from runtime.cli.main import app

_MARKUP = re.compile(r"\[[a-zA-Z/#][^\]]*\]")  # what rich would take for a tag


def _commands(c: Any, path: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], Any]]:
    if hasattr(c, "commands"):
        for name, sub in c.commands.items():
            yield from _commands(sub, (*path, name))
    else:
        yield path, c


COMMANDS = list(_commands(typer.main.get_command(app)))


def test_every_command_is_found() -> None:
    names = {" ".join(p) for p, _ in COMMANDS}
    assert {"trial", "plan", "move", "replay", "log info", "calibrate check", "sim render"} <= names


@pytest.mark.parametrize(("path", "command"), COMMANDS, ids=[" ".join(p) for p, _ in COMMANDS])
def test_help_texts_are_present_and_survive_rich_markup(path: tuple[str, ...], command: Any) -> None:
    for p in command.params:
        if p.name == "help":
            continue
        h = getattr(p, "help", None)
        assert h, f"cautery {' '.join(path)} {p.opts}: no help text"
        assert not _MARKUP.search(h), f"cautery {' '.join(path)} {p.opts}: {h!r} holds rich markup"
    assert not _MARKUP.search(command.help or ""), f"cautery {' '.join(path)}: docstring holds rich markup"
    r = CliRunner().invoke(app, [*path, "--help"], env={"COLUMNS": "300"})
    assert r.exit_code == 0, r.output
    shown = " ".join(r.output.split())
    for p in command.params:
        h = getattr(p, "help", None)
        if h and p.name != "help":
            assert " ".join(h.split()) in shown, f"{h!r} not shown as written"


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["sim", "kuka", "--duration", "-5"], "'--duration'"),  # it used to start and fail with exit 1
        (["sim", "kuka", "--parent-pid", "0"], "'--parent-pid'"),
        (["sim", "render", "--seed", str(2**31)], "'--seed'"),  # named as the option, not as sim.seed
        (["calibrate", "pivot", "--seed", "-1"], "'--seed'"),
    ],
)
def test_bad_sim_options_are_usage_errors_naming_the_option(args: list[str], named: str) -> None:
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2 and named in result.output, result.output
