"""``cautery estop`` from another terminal, against the mock KUKA process over real zenoh: a running ``cautery
move`` (a peer connected to the mock) is stopped by it; with nobody listening it says the e-stop was not
delivered and exits 5 — also when a subscriber that is not a runtime (a recorder of ``lbr/**``) matches the key."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hardware.lbr_codec import arm_state_from_cdr
from hardware.zenoh_session import open_session
from runtime.cli.exit_codes import ExitCode
from tests.conftest import sim_cell_file

pytestmark = pytest.mark.hil

CAUTERY = str(Path(sys.executable).with_name("cautery"))


def _estop(cell: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [CAUTERY, "estop", "--cell", str(cell), *args], capture_output=True, text=True, timeout=60, check=False
    )


class _Joints:
    """The mock's joint positions as it publishes them (a peer session on its endpoint)."""

    def __init__(self, mk: Any) -> None:
        self.latest: np.ndarray | None = None
        self.session = open_session(mk.endpoints())
        self.sub = self.session.declare_subscriber(mk.keys.state, self._on)

    def _on(self, sample: Any) -> None:
        state = arm_state_from_cdr(sample.payload.to_bytes(), time.monotonic())
        if state is not None:
            self.latest = np.array(state.q)

    def wait(self, cond: Any, timeout_s: float) -> np.ndarray:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            q = self.latest
            if q is not None and cond(q):
                return q
            time.sleep(0.005)
        raise AssertionError(f"timed out after {timeout_s} s; last joints {self.latest}")

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def test_an_estop_from_another_terminal_stops_a_running_move(start_mock_kuka: Any, tmp_path: Path) -> None:
    mk = start_mock_kuka("--command-timeout", "0.5")
    cell = sim_cell_file(tmp_path, mk.endpoint)
    joints = _Joints(mk)
    try:
        q0 = joints.wait(lambda q: True, 10.0)
        move = subprocess.Popen(
            [CAUTERY, "move", "--cell", str(cell), "--json", "--to", "0.12", "-0.30", "0.20"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            joints.wait(lambda q: np.abs(q - q0).max() > 0.01, 90.0)  # under way
            sent = time.monotonic()
            r = _estop(cell, "--reason", "test: second operator")
            took = time.monotonic() - sent
            out, err = move.communicate(timeout=60)
        finally:
            if move.poll() is None:
                move.kill()
        assert r.returncode == ExitCode.OK, (r.stdout, r.stderr)
        assert "e-stop latched by 1 runtime(s)" in r.stdout, r.stdout
        assert "latched: cli: test: second operator" in r.stdout, r.stdout  # the runtime's own latch record
        assert move.returncode == ExitCode.ABORTED, (move.returncode, out, err)
        report = json.loads(out)
        assert report["status"] == "estop" and report["reached"] is False, report
        assert took < 10.0
        # the arm is held: no motion after the stop settled
        q_stopped = joints.wait(lambda q: True, 1.0)
        time.sleep(0.5)
        q_later = joints.wait(lambda q: True, 1.0)
        assert np.abs(q_later - q_stopped).max() < 1e-4, (q_stopped, q_later)
    finally:
        joints.close()


def test_with_no_runtime_the_estop_is_reported_not_delivered(start_mock_kuka: Any, tmp_path: Path) -> None:
    mk = start_mock_kuka()  # the mock cell is up, but no trial or motion runs
    cell = sim_cell_file(tmp_path, mk.endpoint)
    recorder = open_session(mk.endpoints())  # a subscriber of every key, as a recorder is: not a runtime
    got: list[bytes] = []
    sub = recorder.declare_subscriber(f"{mk.keys.prefix}/**", lambda s: got.append(s.payload.to_bytes()))
    time.sleep(0.3)  # its declaration reaches the mock before the e-stop does
    try:
        r = _estop(cell, "--wait", "0.5")
        assert r.returncode == ExitCode.FAULT, (r.stdout, r.stderr)
        assert "a subscriber of the key was reachable, but NO runtime acknowledged it" in r.stderr, r.stderr
        assert "NOT delivered" in r.stderr
        assert got, "the recorder saw nothing: the e-stop was not even published"
    finally:
        sub.undeclare()
        recorder.close()
    r = _estop(cell, "--wait", "0.5")  # the recorder gone: nobody at all
    assert r.returncode == ExitCode.FAULT and f"{'lbr/estop'!r}, but NO runtime acknowledged it" in r.stderr, r.stderr
    mk.stop()  # nothing at the endpoint at all
    r = _estop(cell, "--wait", "0.5")
    assert r.returncode == ExitCode.FAULT, (r.stdout, r.stderr)
    assert "NOT sent: cannot reach the cell" in r.stderr, r.stderr


def test_an_estop_that_fails_in_any_way_says_not_sent_and_exits_5(monkeypatch: pytest.MonkeyPatch) -> None:
    """Whatever goes wrong while sending (a HardwareError from a key, a zenoh error), the operator reads that the
    e-stop was NOT sent and to use the hardware e-stop — a traceback said neither (exit 1, not the documented 5)."""
    import typer

    import runtime.estop_sender as sender
    from hardware.errors import HardwareError
    from runtime.cli.estop import estop

    def broken(*args: object, **kwargs: object) -> None:
        raise HardwareError("namespace 'lbr//x' is not valid")

    monkeypatch.setattr(sender, "send_estop", broken)
    app = typer.Typer()
    app.command()(estop)
    from typer.testing import CliRunner

    r = CliRunner().invoke(app, ["--cell", "sim", "--wait", "0.1"])
    assert r.exit_code == ExitCode.FAULT, r.output
    assert "the e-stop was NOT sent: HardwareError: namespace 'lbr//x' is not valid" in r.output
    assert "use the cell's hardware e-stop" in r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
