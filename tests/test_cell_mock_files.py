"""A sim cell that spawns its mock KUKA leaves no files behind: its cell file and stderr go with the process
(before, every sim trial left a ``cautery-cell-*.yaml`` and its ``.mock.stderr`` in the temporary directory)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest

from runtime.cell import CellError, open_cell
from runtime.cell_config import load_cell_config
from tests.conftest import free_port, sim_cell_file

pytestmark = pytest.mark.hil


def mock_dirs(root: Path) -> list[Path]:
    return sorted(root.glob("cautery-mock-*"))


def test_the_spawned_mocks_files_go_when_the_cell_closes(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    config = load_cell_config(sim_cell_file(tmp_path, f"tcp/127.0.0.1:{free_port()}"))
    cell = open_cell(config, spawn_mock=True)
    try:
        assert cell.mock_process is not None  # nothing answered: it spawned one
        (workdir,) = mock_dirs(tmp)
        assert sorted(p.name for p in workdir.iterdir()) == ["cell.yaml", "mock.stderr"]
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
