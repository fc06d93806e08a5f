"""A sim cell that spawns its mock KUKA leaves no files behind: its cell file and stderr go with the process
(before, every sim trial left a ``cautery-cell-*.yaml`` and its ``.mock.stderr`` in the temporary directory)."""

from __future__ import annotations

import logging
import tempfile
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from runtime.cell import CellError, CommandClaimRefused, open_cell
from runtime.cell_config import load_cell_config
from tests.conftest import free_port, sim_cell_file

pytestmark = pytest.mark.hil


def mock_dirs(root: Path) -> list[Path]:
    return sorted(root.glob("cautery-mock-*"))


def test_the_spawned_mocks_files_go_when_the_cell_closes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = load_cell_config(sim_cell_file(tmp_path, endpoint))
    with caplog.at_level(logging.WARNING, logger="runtime.cell"):
        cell = open_cell(config, spawn_mock=True)
    try:
        assert cell.mock_process is not None  # nothing answered: it spawned one — and said so (helper-60: an
        # engineer watching a standalone mock on a mistyped port saw "done" and believed that one moved)
        (said,) = [r.getMessage() for r in caplog.records if "started this command's own mock" in r.getMessage()]
        assert f"no mock KUKA answered on ['{endpoint}']" in said and f"(pid {cell.mock_process.pid})" in said
        (workdir,) = mock_dirs(tmp)
        assert sorted(p.name for p in workdir.iterdir()) == ["cell.yaml", "mock.stderr"]
        # the cell the mock was started with: its command watchdog is this cell's (0.5 s here, 0.1 s built in)
        assert load_cell_config(workdir / "cell.yaml").sim.mock_command_timeout == 0.5  # type: ignore[union-attr]
    finally:
        cell.close()
    assert cell.mock_process.returncode == 0
    assert mock_dirs(tmp) == []


def test_a_mock_that_does_not_come_up_keeps_the_stderr_its_error_names(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    config = load_cell_config(sim_cell_file(tmp_path, f"tcp/127.0.0.1:{free_port()}"))
    with pytest.raises(CellError, match=r"did not become ready within 0.01 s .*stderr \((?P<path>\S+)\)") as info:
        open_cell(config, spawn_mock=True, mock_ready_timeout_s=0.01)
    (workdir,) = mock_dirs(tmp)
    assert f"({workdir / 'mock.stderr'})" in str(info.value)
    assert (workdir / "mock.stderr").is_file()


_PARENT = """
import signal, sys, time
from runtime.cell import open_cell
from runtime.cell_config import load_cell_config

signal.signal(signal.SIGINT, signal.SIG_IGN)  # this stands for the runtime: it handles Ctrl-C itself
cell = open_cell(load_cell_config(sys.argv[1]), spawn_mock=True)
print(cell.mock_process.pid, flush=True)
time.sleep(120)
"""


def _alive(pid: int) -> bool:
    """The process exists and has not exited (a zombie has)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_the_spawned_mock_is_out_of_the_terminals_reach_and_ends_with_its_parent(tmp_path: Path) -> None:
    """The terminal's Ctrl-C goes to its foreground process group: the mock must not be in it (it died with the
    keystroke, and the runtime's safe stop ran against an arm that was gone). And a runtime killed outright
    must not leave its mock running."""
    import os
    import signal
    import subprocess
    import sys
    import time

    script = tmp_path / "parent.py"
    script.write_text(_PARENT)
    cell = sim_cell_file(tmp_path, f"tcp/127.0.0.1:{free_port()}")
    parent = subprocess.Popen(
        [sys.executable, str(script), str(cell)], stdout=subprocess.PIPE, text=True, start_new_session=True
    )
    mock_pid = 0
    try:
        assert parent.stdout is not None
        mock_pid = int(parent.stdout.readline())
        assert os.getpgid(mock_pid) != os.getpgid(parent.pid)
        os.killpg(parent.pid, signal.SIGINT)  # Ctrl-C at the runtime's terminal
        time.sleep(1.0)
        assert _alive(mock_pid), "the terminal's Ctrl-C killed the mock arm"
        parent.kill()  # kill -9: the runtime cannot stop its mock
        parent.wait(timeout=10)
        deadline = time.monotonic() + 10.0
        while _alive(mock_pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _alive(mock_pid), "the mock outlived the process that spawned it"
    finally:
        if parent.poll() is None:
            parent.kill()
        if mock_pid and _alive(mock_pid):
            os.kill(mock_pid, signal.SIGKILL)


def _mock_ready_line(tmp_path: Path, field: str, cell_value: float | None, option: tuple[str, ...]) -> str:
    """The ready line of ``cautery sim kuka --cell FILE`` (how a sim cell spawns its mock), the cell's
    ``sim.<field>`` set to ``cell_value`` (None: the built-in cell), with ``option`` on the command line."""
    import subprocess

    from tests.conftest import CAUTERY

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cell = "sim"
    if cell_value is not None:
        sim = {**load_cell_config("sim").model_dump(mode="json")["sim"], field: cell_value}
        cell = str(sim_cell_file(tmp_path, endpoint, sim=sim))
    p = subprocess.run(
        [CAUTERY, "sim", "kuka", "--cell", cell, "--listen", endpoint, "--duration", "0.5", *option],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    ready = [ln for ln in p.stdout.splitlines() if ln.startswith("mock-kuka ready")]
    assert ready, p.stdout
    return ready[0] + " "


@pytest.mark.parametrize(
    ("cell_timeout", "option", "expected"),
    [(None, (), "0.1"), (0.35, (), "0.35"), (0.35, ("--command-timeout", "0.2"), "0.2")],
)
def test_the_mock_takes_its_command_watchdog_from_the_cell_unless_told_otherwise(
    tmp_path: Path, cell_timeout: float | None, option: tuple[str, ...], expected: str
) -> None:
    """``cautery sim kuka --cell FILE`` runs with the file's ``sim.mock_command_timeout``; the built-in cell's
    is 0.1 s; ``--command-timeout`` wins."""
    line = _mock_ready_line(tmp_path, "mock_command_timeout", cell_timeout, ("--no-esu", *option))
    assert f" command_timeout={expected} " in line and " esu_command_timeout=none " in line, line  # no unit


@pytest.mark.parametrize(
    ("cell_timeout", "option", "expected"),
    [(None, (), "0.25"), (0.5, (), "0.5"), (0.5, ("--esu-command-timeout", "0.3"), "0.3")],
)
def test_the_mock_unit_takes_its_watchdog_from_the_cell_unless_told_otherwise(
    tmp_path: Path, cell_timeout: float | None, option: tuple[str, ...], expected: str
) -> None:
    """The mock unit's watchdog is the cell's ``sim.mock_esu_command_timeout`` (the built-in cell's 0.25 s, the
    runtime's cautery lease); ``--esu-command-timeout`` wins."""
    line = _mock_ready_line(tmp_path, "mock_esu_command_timeout", cell_timeout, option)
    assert f" esu_command_timeout={expected} " in line, line


def test_a_mock_of_another_namespace_on_the_endpoint_is_named_not_a_spawn_timeout(
    tmp_path: Path, start_mock_kuka: Any
) -> None:
    """The cell says ``robot.namespace: lbrx``, the mock on its endpoint publishes ``lbr/state``: no state
    arrives, the mock this command starts cannot listen there — the error says so (it read as a mock that did
    not become ready within 30 s)."""
    mk = start_mock_kuka("--no-esu")
    data = yaml.safe_load(sim_cell_file(tmp_path, mk.endpoint).read_text())
    data["robot"]["namespace"] = "lbrx"
    cell_file = tmp_path / "lbrx.yaml"
    cell_file.write_text(yaml.safe_dump(data))
    with pytest.raises(CellError) as info:
        open_cell(load_cell_config(cell_file), spawn_mock=True)
    msg = str(info.value)
    assert f"no arm state on 'lbrx/state' from {mk.endpoint}" in msg, msg
    assert f"something already listens on {mk.endpoint}" in msg and "another robot.namespace" in msg, msg


def test_a_second_cell_on_one_arm_is_refused_while_the_first_is_open(tmp_path: Path, start_mock_kuka: Any) -> None:
    """Two ``cautery move`` on one mock arm both streamed (helper-60: 95 and 24 setpoints, until the mock's
    velocity guard tripped). The second cell is now refused before anything is sent, naming the holder; once
    the first closes, the arm can be claimed again."""
    mk = start_mock_kuka()
    config = load_cell_config(sim_cell_file(tmp_path, mk.endpoint))
    first = open_cell(config, spawn_mock=False)
    try:
        assert first.command_claim is not None and first.command_claim.held
        with pytest.raises(CommandClaimRefused, match=r"another runtime is commanding the arm 'lbr'") as e:
            open_cell(config, spawn_mock=False)
        assert first.command_claim.key in str(e.value) and "nothing was sent" in str(e.value)
        watcher = open_cell(config, spawn_mock=False, claim_command=False)  # a cell that never moves: let be
        watcher.close()
        # a token that appears while the claim is held (a runtime that claimed while this one's was gone):
        # the cell latches its e-stop — the loop stops the arm, the cautery goes off
        from hardware.zenoh_session import ZenohEndpoints, ZenohMode, open_session

        time.sleep(2.5)  # past the watch's confirmation: the refused cell's claim attempt stopped nothing
        assert not first.estop.is_triggered, first.estop.reason
        other = open_session(ZenohEndpoints(mode=ZenohMode.CLIENT, connect=(mk.endpoint,)))
        try:
            token = other.liveliness().declare_token(f"{first.keys.commanders}/pid1-elsewhere-00000000")
            deadline = time.monotonic() + 10.0
            while not first.estop.is_triggered and time.monotonic() < deadline:
                time.sleep(0.02)
            token.undeclare()
        finally:
            other.close()
        assert first.estop.is_triggered
        assert "another runtime claimed this arm" in (first.estop.reason or ""), first.estop.reason
    finally:
        first.close()
    again = open_cell(config, spawn_mock=False)
    try:
        assert again.command_claim is not None and again.command_claim.held
    finally:
        again.close()
