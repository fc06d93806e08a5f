"""A bad option value's usage error shows the value as given (Typer names only the option and the rule), with
Typer's exit codes kept: the ``cautery`` entry point itself, run as a process."""

from __future__ import annotations

import functools
import os
import subprocess
import sys

import pytest
import typer
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime.cli.usage_errors import given_value
from tests.conftest import panel_text


@functools.cache
def _option(command: str, name: str) -> object:
    """The real parameter object of ``cautery <command>``'s option ``name`` (as Typer builds it)."""
    from runtime.cli.main import app

    group = typer.main.get_command(app)
    params = group.commands[command].params  # type: ignore[attr-defined]
    return next(p for p in params if p.name == name)


@settings(deadline=None)  # the first example imports the whole CLI
@given(st.text(min_size=0, max_size=12).filter(lambda v: v != "--"))
def test_the_value_after_an_option_or_its_equals_sign_is_found(value: str) -> None:
    seed = _option("plan", "seed")
    assert given_value(seed, ["plan", "--seed", value]) == value
    assert given_value(seed, ["plan", f"--seed={value}", "--json"]) == value
    assert given_value(seed, ["--seed", "1", "--seed", value]) is None  # which of the two was bad: not known


def test_what_is_not_an_option_value_gives_none() -> None:
    seed = _option("plan", "seed")
    assert given_value(seed, ["plan", "--json"]) is None
    assert given_value(seed, ["plan", "--seed"]) is None  # no value after it
    assert given_value(seed, ["plan", "--", "--seed", "3"]) is None  # after --: an argument
    assert given_value(seed, ["plan", "--seedling", "3"]) is None
    assert given_value(_option("trial", "yes"), ["trial", "--yes"]) is None  # a flag has no value
    assert given_value(_option("replay", "log"), ["replay", "x.mcap"]) is None  # an argument
    # several values: all of them, as typed (which one is bad is not known: `--to 0.12 x 0.2`)
    assert given_value(_option("move", "to"), ["move", "--to", "0.12", "x", "0.2"]) == "0.12 x 0.2"
    assert given_value(_option("move", "to"), ["move", "--to", "0.12", "x"]) is None  # too few: not told
    assert given_value(None, ["--seed", "3"]) is None


def _cautery(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "runtime.cli.main", *args], capture_output=True, text=True, timeout=60, check=False
    )


@pytest.mark.parametrize(
    ("args", "named"),
    [
        (["plan", "--seed", "-1"], "'--seed': Input should be greater than or equal to 0 (given: '-1')"),
        (["trial", "--seed=abc"], "'--seed': Input should be a valid integer, unable to parse string as an integer "
         "(given: 'abc')"),
        # named as the option, not as the mock's rate_hz
        (["sim", "kuka", "--rate", "5"], "'--rate': Input should be greater than or equal to 100 (given: '5')"),
    ],
)
def test_a_bad_option_value_is_a_usage_error_that_shows_it(args: list[str], named: str) -> None:
    r = _cautery(*args)
    assert r.returncode == 2, r.stderr
    text = panel_text(r.stderr)
    assert named in text, r.stderr
    assert "Traceback" not in r.stderr


def test_the_exit_codes_are_typers() -> None:
    assert _cautery("--help").returncode == 0
    assert _cautery().returncode == 2  # no command: the help, as a usage error
    r = _cautery("trial", "--bogus")
    assert r.returncode == 2 and "No such option: --bogus" in r.stderr, r.stderr
    r = _cautery("log", "info", "/nonexistent/trial.mcap")  # a command's own typer.Exit code
    assert r.returncode == 2 and "cannot open" in r.stderr, r.stderr
    r = _cautery("models", "verify", "/nonexistent")
    assert r.returncode == 1, r.stderr


def _toy() -> typer.Typer:
    app = typer.Typer()

    @app.command()
    def run(how: str = typer.Option("ok", "--how"), n: int = typer.Option(1, "--n", min=0)) -> None:
        if how == "exit4":
            raise typer.Exit(4)
        if how == "ctrl-c":
            raise KeyboardInterrupt
        if how == "abort":
            raise typer.Abort()
        if how == "sysexit":
            sys.exit(7)

    return app


@pytest.mark.parametrize(
    ("args", "code", "ours"),
    [([], 0, 0), (["--how", "exit4"], 4, 4), (["--how", "ctrl-c"], 130, 4), (["--how", "abort"], 1, 1),
     (["--how", "sysexit"], 7, 7), (["--n", "-1"], 2, 2), (["--bogus"], 2, 2)],
)
def test_run_app_exits_as_typers_standalone_mode_does(
    args: list[str], code: int, ours: int, capsys: pytest.CaptureFixture[str]
) -> None:
    """As Typer's standalone mode, but a Ctrl-C that escaped the command (no guard of its own caught it: its
    setup) is the abort every command documents, 4 — Typer's 130 is no status of ours (helper-59/62)."""
    from runtime.cli.usage_errors import run_app

    with pytest.raises(SystemExit) as ei:
        run_app(_toy(), args, prog_name="toy")
    assert ei.value.code == ours
    if ours != code:
        assert "interrupted (Ctrl-C) before the command started anything: aborted" in capsys.readouterr().err
    with pytest.raises(SystemExit) as ei:  # the reference: Typer itself
        _toy()(args=args, prog_name="toy")
    assert ei.value.code == code


def test_without_rich_a_bare_group_still_prints_its_help() -> None:
    """``TYPER_USE_RICH=0``: the rich error printer prints nothing for a missing command (Typer shows the
    help through the plain error instead); the help must not vanish."""
    r = subprocess.run(
        [sys.executable, "-m", "runtime.cli.main", "sim"],
        capture_output=True, text=True, timeout=60, check=False, env={**os.environ, "TYPER_USE_RICH": "0"},
    )  # fmt: skip
    assert r.returncode == 2
    assert "kuka" in r.stdout + r.stderr and "render" in r.stdout + r.stderr, (r.stdout, r.stderr)


def test_a_closed_stdout_pipe_is_said_and_exits_as_sigpipe() -> None:
    """``cautery plan | true`` exited 1 with no word (helper-59), a status no command documents: now one line
    on stderr and 141 (128 + SIGPIPE), what a shell reports for a program whose pipe ended."""
    import subprocess
    import sys

    from runtime.cli.usage_errors import STDOUT_CLOSED

    prog = (
        "import typer\n"
        "from runtime.cli.usage_errors import run_app\n"
        "app = typer.Typer()\n"
        "@app.command()\n"
        "def talk() -> None:\n"
        "    for _ in range(100000):\n"
        "        print('x' * 80)\n"
        "@app.command()\n"
        "def other() -> None:\n"
        "    pass\n"
        "run_app(app, ['talk'])\n"
    )
    p = subprocess.Popen([sys.executable, "-c", prog], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout is not None
    p.stdout.read(100)
    p.stdout.close()  # the reader ends, as `| head -c 100` does
    _, err = p.communicate(timeout=60)
    assert p.returncode == STDOUT_CLOSED == 141, (p.returncode, err)
    assert "stdout closed by its reader" in err and "Traceback" not in err, err
