"""``cautery move`` as a subprocess against the mock KUKA process over real zenoh: its report and exit status.

Exit statuses are the ones ``cautery trial`` uses (``runtime.cli.exit_codes.ExitCode``): a reached target is
0, a target the dry run refuses is 3 with nothing sent, a bad command line is 2.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from runtime.cli.exit_codes import ExitCode
from tests.conftest import sim_cell_file

pytestmark = pytest.mark.hil

CAUTERY = str(Path(sys.executable).with_name("cautery"))


def _move(cell: Path, *args: str) -> tuple[int, dict[str, Any] | None, str]:
    p = subprocess.run(
        [CAUTERY, "move", "--cell", str(cell), "--json", *args],
        capture_output=True,
        text=True,
        timeout=180,
    )
    try:
        out = json.loads(p.stdout) if p.stdout.strip() else None
    except json.JSONDecodeError:
        out = None
    return p.returncode, out, p.stderr


@pytest.fixture
def mock_kuka(start_mock_kuka: Any) -> Any:
    return start_mock_kuka("--command-timeout", "0.5")


def test_move_reaches_the_target_and_exits_0(mock_kuka: Any, tmp_path: Path) -> None:
    cell = sim_cell_file(tmp_path, mock_kuka.endpoint)
    rc, out, err = _move(cell, "--to", "0.02", "-0.40", "0.07")
    assert rc == ExitCode.OK, f"exit {rc}: {out} {err}"
    assert out is not None and out["status"] == "done" and out["reached"] is True
    assert out["final_error_mm"] is not None and out["final_error_mm"] < 1.0
    assert out["setpoints_sent"] > 100 and out["events"] == []


def test_move_outside_the_workspace_is_refused_with_exit_3_and_nothing_sent(mock_kuka: Any, tmp_path: Path) -> None:
    cell = sim_cell_file(tmp_path, mock_kuka.endpoint)
    rc, out, err = _move(cell, "--to", "0.0", "-0.30", "0.30")
    assert rc == ExitCode.REFUSED, f"exit {rc}: {out} {err}"
    assert out is not None and out["status"] == "refused" and out["setpoints_sent"] == 0
    assert any(ev["kind"] == "workspace" for ev in out["events"]), out["events"]


def test_move_with_a_bad_timeout_is_a_usage_error(tmp_path: Path) -> None:
    rc, out, err = _move(Path("sim"), "--to", "0", "-0.4", "0.07", "--timeout", "-1")
    assert rc == ExitCode.USAGE and out is None
    assert "--timeout" in err
