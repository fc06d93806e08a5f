"""``cautery sim rearm``, the mock KUKA's pendant, against a mock process over real zenoh: a mock that does not
command (it left commanding when the last command stream stopped; here started ``--no-commanding``) refuses a
``cautery move`` naming the way out; the rearm makes it command; a real cell is refused; no mock: exit 5."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from runtime.cli.exit_codes import ExitCode
from tests.conftest import free_port, sim_cell_file

pytestmark = pytest.mark.hil

CAUTERY = str(Path(sys.executable).with_name("cautery"))


def _cautery(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([CAUTERY, *args], capture_output=True, text=True, timeout=120, check=False)


def test_a_mock_that_left_commanding_is_rearmed_and_moves_again(start_mock_kuka: Any, tmp_path: Path) -> None:
    mk = start_mock_kuka("--no-commanding", "--command-timeout", "0.5")
    cell = sim_cell_file(tmp_path, mk.endpoint)
    move = ("move", "--cell", str(cell), "--to", "0", "-0.3", "0.06")
    refused = _cautery(*move)
    assert refused.returncode == ExitCode.REFUSED, refused.stderr
    assert "MONITORING_READY" in refused.stderr and "`cautery sim rearm` (with this command's --cell)" in refused.stderr
    r = _cautery("sim", "rearm", "--cell", str(cell))
    assert r.returncode == 0 and "rearmed: the arm commands again (was MONITORING_READY)" in r.stdout, r.stderr
    again = _cautery("sim", "rearm", "--cell", str(cell))
    assert again.returncode == 0 and "already commands" in again.stdout, again.stderr
    moved = _cautery(*move)
    assert moved.returncode == 0, moved.stderr


def test_a_real_cell_and_a_missing_mock_are_refused(tmp_path: Path) -> None:
    real = tmp_path / "real.yaml"
    real.write_text(f"name: bench\nkind: real\ncalibration:\n  file: {tmp_path / 'cal.json'}\n")
    r = _cautery("sim", "rearm", "--cell", str(real))
    assert r.returncode == ExitCode.USAGE and "cell 'bench' is a real cell: only a mock KUKA takes a rearm" in r.stderr
    listen_only = sim_cell_file(tmp_path, f"tcp/127.0.0.1:{free_port()}")
    cfg = yaml.safe_load(listen_only.read_text())
    cfg["zenoh"]["listen"], cfg["zenoh"]["connect"] = cfg["zenoh"]["connect"], []
    listen_only.write_text(yaml.safe_dump(cfg))
    r = _cautery("sim", "rearm", "--cell", str(listen_only))
    assert r.returncode == ExitCode.USAGE and "has no zenoh connect endpoint" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    nobody = sim_cell_file(tmp_path, f"tcp/127.0.0.1:{free_port()}")
    r = _cautery("sim", "rearm", "--cell", str(nobody), "--wait", "1")
    assert r.returncode == ExitCode.FAULT and "no mock KUKA answers on" in r.stderr, r.stderr
