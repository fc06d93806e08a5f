"""A script that never closes its executor or its cell still exits, after closing them the orderly way.

Without ``runtime.exit_guard`` such a script hangs in the interpreter's shutdown (zenoh's handler threads are
non-daemon, joined before ``atexit`` runs) while the control thread streams the hold. The script below moves
the mock KUKA over real zenoh and ends without any ``close``; its own exit handler (plain ``atexit``, so it
runs after the guard) reports what the guard left.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from runtime import exit_guard
from tests.conftest import sim_cell_file

pytestmark = pytest.mark.hil

SCRIPT = r"""
import atexit, sys
held = {}

def report():  # plain atexit: runs after the guard's hook (threading's exit hooks run first)
    ex, cell = held["ex"], held["cell"]
    print(f"AFTER running={ex.loop.running} cell_closed={cell.is_closed} fault={ex.loop.fault}", flush=True)

atexit.register(report)

from runtime.cell import open_cell, wait_commandable
from runtime.cell_config import load_cell_config
from runtime.executor import Executor, Frame

cell = open_cell(load_cell_config(sys.argv[1]))
held["cell"] = cell
wait_commandable(cell.arm)
ex = Executor.from_cell(cell)
held["ex"] = ex
r = ex.move_to((0.02, -0.40, 0.07), Frame.TASK)
print(f"MOVED {r.status.value} running={ex.loop.running}", flush=True)
# the script ends here: neither ex.close() nor cell.close() is called
"""


def test_a_script_that_closes_nothing_exits_with_the_loop_held_and_the_cell_closed(
    start_mock_kuka: Any, tmp_path: Path
) -> None:
    mk = start_mock_kuka("--command-timeout", "0.5")
    cell = sim_cell_file(tmp_path, mk.endpoint)
    try:
        p = subprocess.run(
            [sys.executable, "-c", SCRIPT, str(cell)], capture_output=True, text=True, timeout=90, cwd=tmp_path
        )
    except subprocess.TimeoutExpired as e:
        pytest.fail(f"the script did not exit within 90 s (hung at interpreter shutdown?): {e.stdout!r}")
    assert p.returncode == 0, p.stderr[-2000:]
    assert "MOVED done running=True" in p.stdout, p.stdout + p.stderr[-2000:]  # streaming the hold at exit
    assert "AFTER running=False cell_closed=True fault=None" in p.stdout, p.stdout + p.stderr[-2000:]
    assert "control loop still streaming at interpreter exit" in p.stderr
    assert "cell still open at interpreter exit" in p.stderr


def test_a_forked_child_does_not_close_what_its_parent_opened() -> None:
    """The child inherits the hook and the tables (the fork copies them) but not the threads or the session:
    it must leave the parent's cell alone, while the parent's own hook still acts."""
    class Probe:
        closes = 0
        is_closed = False

        def close(self) -> None:
            Probe.closes += 1
            os.write(w, b"closed\n")

    r, w = os.pipe()
    probe = Probe()
    exit_guard.watch_cell(probe)
    try:
        pid = os.fork()
        if pid == 0:  # the child runs the hook as its interpreter shutdown would, then leaves at once
            exit_guard._close_left_open()
            os._exit(0)
        os.waitpid(pid, 0)
        exit_guard._close_left_open()  # the owner process does close it
        os.close(w)
        assert os.read(r, 100) == b"closed\n"  # once: by the parent; the child closed nothing
        assert Probe.closes == 1
    finally:
        os.close(r)
        exit_guard._cells.clear()
