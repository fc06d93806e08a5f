"""Output files on the command line are checked before any work: a usage error (2) naming the option and the
path, never a traceback after the capture/plan/replay has run (``--png /tmp`` used to write ``/tmp.png``)."""

from __future__ import annotations

from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from runtime.cli.exit_codes import ExitCode
from runtime.cli.main import app
from runtime.cli.output_paths import check_output_file

runner = CliRunner()


def test_a_writable_file_passes(tmp_path: Path) -> None:
    assert check_output_file(tmp_path / "a.PNG", "--png", (".png",)) == tmp_path / "a.PNG"


@pytest.mark.parametrize(
    ("name", "why"),
    [
        (".", "is a directory"),
        ("pic.jpg", "does not end in .png"),
        ("pic", "does not end in .png"),
        ("missing/pic.png", "does not exist (create it first)"),
    ],
)
def test_bad_output_files_are_refused(tmp_path: Path, name: str, why: str) -> None:
    with pytest.raises(typer.BadParameter, match=why.replace("(", r"\(").replace(")", r"\)")):
        check_output_file(tmp_path / name, "--png", (".png",))
    assert not (tmp_path / "missing").exists()  # nothing created


@pytest.mark.parametrize(
    ("args", "option"),
    [
        (["replay", "{log}", "--png", "{tmp}"], "--png"),
        (["replay", "{log}", "--png", "{tmp}/no/such/r.png"], "--png"),
        (["plan", "--png", "{tmp}/no/such/p.png"], "--png"),
        (["plan", "--png", "{tmp}/p.svg"], "--png"),
        (["sim", "render", "--out", "{tmp}/no/such/c.ply"], "--out"),
        (["sim", "render", "--out", "{tmp}/c.ply", "--png", "{tmp}"], "--png"),
        (["sim", "render", "--out", "{tmp}/c.ply", "--record", "{tmp}/r.bag"], "--record"),
    ],
)
def test_commands_refuse_a_bad_output_file_before_working(tmp_path: Path, args: list[str], option: str) -> None:
    log = tmp_path / "any.mcap"
    log.write_bytes(b"not even read: the option is checked first")
    argv = [a.format(log=log, tmp=tmp_path) for a in args]
    r = runner.invoke(app, argv)
    assert r.exit_code == ExitCode.USAGE, r.output
    assert f"Invalid value for {option}" in r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    assert sorted(p.name for p in tmp_path.iterdir()) == ["any.mcap"]  # nothing written, nothing created


def test_calibrate_refuses_an_out_file_that_is_not_json(tmp_path: Path) -> None:
    r = runner.invoke(app, ["calibrate", "intrinsics", "--out", str(tmp_path / "cal.yaml")])
    assert r.exit_code == ExitCode.USAGE, r.output
    assert "--out must be a calibration file ending in .json" in r.output
