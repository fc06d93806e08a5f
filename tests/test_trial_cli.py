"""``cautery trial`` as a subprocess against the mock KUKA process over real zenoh.

- End to end with the shipped stack: the mock unit registers the cut, exit status 0, and the log holds the
  topics, counts and metadata DESIGN asks for.
- SIGKILL during the approach: the log's messages up to the last second before the kill are readable.
- SIGINT (Ctrl-C, three times) during the approach: exit status 4, cautery never on, the log closed cleanly.
- At the confirmation prompt: end of input declines (exit 3, nothing sent); SIGTERM aborts (exit 4).
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from hardware.ros_messages import MsgType, decode
from runtime.trial_log.reader import TrialLog
from runtime.trial_log.topics import LogTopic
from tests.conftest import sim_cell_file

pytestmark = pytest.mark.hil


@pytest.fixture
def mock_kuka(request: pytest.FixtureRequest, start_mock_kuka: Any) -> Any:
    """The mock KUKA with a 0.5 s command watchdog: whole trials stream for tens of seconds on a shared 2-core
    CI machine, where a 100 ms stall of either process is not what these tests are about (the watchdogs have
    their own tests with tight timeouts in test_mock_kuka_hil.py and test_executor_hil.py)."""
    return start_mock_kuka(*tuple(getattr(request, "param", ())), "--command-timeout", "0.5")


CAUTERY = str(Path(sys.executable).with_name("cautery"))


def _cell_file(tmp_path: Path, endpoint: str) -> Path:
    """The sim cell for a subprocess trial, logging into ``tmp_path/logs``."""
    return sim_cell_file(tmp_path, endpoint, log={"dir": str(tmp_path / "logs"), "min_free_mb": 10})


def _start(
    args: list[str], stdin: Any = subprocess.DEVNULL
) -> tuple[subprocess.Popen[str], queue.Queue[tuple[float, str]]]:
    p = subprocess.Popen(
        [CAUTERY, "trial", *args],
        stdin=stdin,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1", "COLUMNS": "200"},
    )
    lines: queue.Queue[tuple[float, str]] = queue.Queue()

    def pump() -> None:
        assert p.stderr is not None
        for line in p.stderr:
            lines.put((time.time(), line.rstrip("\n")))

    threading.Thread(target=pump, daemon=True).start()
    return p, lines


def _wait_commands(log_dir: Path, n: int, timeout: float) -> int:
    """Wait until the trial's (still open) log holds at least ``n`` joint commands; returns how many."""
    deadline = time.monotonic() + timeout
    count = 0
    while time.monotonic() < deadline:
        for f in log_dir.glob("*.mcap"):
            try:
                count = sum(1 for _ in TrialLog.open(f).messages([LogTopic.JOINT_COMMAND.value], decode=False))
            except Exception:  # noqa: BLE001 - a chunk being written; try again
                continue
            if count >= n:
                return count
        time.sleep(0.2)
    raise AssertionError(f"fewer than {n} joint commands in the log within {timeout} s (saw {count})")


def _stacks(p: subprocess.Popen[str], lines: queue.Queue[tuple[float, str]]) -> str:
    """Ask a hung trial for every thread's stack (``cautery`` registers SIGUSR1 with faulthandler), kill it,
    return what it printed."""
    p.send_signal(signal.SIGUSR1)
    time.sleep(2.0)
    p.kill()
    p.wait(timeout=10)
    time.sleep(0.5)
    rest = []
    while not lines.empty():
        rest.append(lines.get()[1])
    return "\n".join(rest)


def _wait_line(lines: queue.Queue[tuple[float, str]], needle: str, timeout: float) -> float:
    deadline = time.monotonic() + timeout
    seen = []
    while time.monotonic() < deadline:
        try:
            t, line = lines.get(timeout=0.5)
        except queue.Empty:
            continue
        seen.append(line)
        if needle in line:
            return t
    raise AssertionError(f"{needle!r} not seen within {timeout} s; stderr so far:\n" + "\n".join(seen))


def test_trial_end_to_end_registers_the_cut(mock_kuka, tmp_path: Path) -> None:
    """The whole runtime path end to end; the decision comes from a hand-built stack homing on the scene's
    attachment (override), so this proves the trial machinery — model quality is measured by
    ``cautery models eval`` and ``benchmarks/planner_success.py``, not here."""
    from tests.conftest import export_homing_stack

    attachment = (0.004, -0.401)
    stack = export_homing_stack(tmp_path / "homing", (attachment[0], attachment[1], 0.0305), 0.01)
    cell = _cell_file(tmp_path, mock_kuka.endpoint)
    data = yaml.safe_load(cell.read_text())
    data["sim"]["attachment"] = list(attachment)
    data["models"]["stack"] = str(stack)
    cell.write_text(yaml.safe_dump(data))
    p = subprocess.run(
        [CAUTERY, "trial", "--cell", str(cell), "--seed", "7", "--yes", "--json"],
        capture_output=True,
        text=True,
        timeout=240,
    )
    import json

    assert p.returncode == 0, f"exit {p.returncode}\n{p.stderr[-3000:]}"
    res = json.loads(p.stdout)
    assert res["outcome"] == "success" and res["sim"]["cut_registered"] is True, res
    assert res["safety_events"] == []
    # the operator is told when to hold the enable and sees the electrode's state change
    err = p.stderr
    cut = err.index("executor phase cut: the enable is held for you")
    on = err.index("ENERGY ON: the electrode is live")
    off = err.index("energy off", on)
    assert cut < on < off < err.index("● retract"), err[-3000:]
    log = TrialLog.open(res["log_path"])
    assert log.closed_cleanly and not log.truncated
    counts = {
        t: sum(1 for _ in log.messages([t], decode=False))
        for t in (
            LogTopic.DEPTH_IMAGE.value,
            LogTopic.CLOUD.value,
            LogTopic.ROLLOUTS.value,
            LogTopic.PLAN.value,
            LogTopic.PLAN_SUMMARY.value,
            LogTopic.TF_STATIC.value,
            LogTopic.JOINT_COMMAND.value,
            LogTopic.JOINT_STATES.value,
            LogTopic.TRIAL_EVENTS.value,
            LogTopic.CAUTERY_COMMAND.value,
        )
    }
    for t in (
        LogTopic.DEPTH_IMAGE,
        LogTopic.CLOUD,
        LogTopic.ROLLOUTS,
        LogTopic.PLAN,
        LogTopic.PLAN_SUMMARY,
        LogTopic.TF_STATIC,
    ):
        assert counts[t.value] == 1, counts
    assert counts[LogTopic.JOINT_COMMAND.value] > 100 and counts[LogTopic.JOINT_STATES.value] > 100
    states = [
        decode(MsgType.TRIAL_EVENT, m.data).state for m in log.messages([LogTopic.TRIAL_EVENTS.value], decode=False)
    ]
    for s in ("preflight", "capture", "plan", "review", "approach", "cut", "retract", "done"):
        assert s in states, states
    assert states.index("approach") < states.index("cut") < states.index("retract") < states.index("done")
    enables = [
        decode(MsgType.CAUTERY_COMMAND, m.data).enable
        for m in log.messages([LogTopic.CAUTERY_COMMAND.value], decode=False)
    ]
    assert any(enables) and not enables[-1]
    assert set(log.attachments) >= {"cell_config.yaml", "model_manifest.json", "frames.json"}
    assert log.metadata("cautery.trial_end")["outcome"] == "success"
    assert log.metadata("cautery.models")["policy"]


def test_sigkill_during_approach_leaves_a_readable_log(mock_kuka, homing_stack: Path, tmp_path: Path) -> None:
    cell = _cell_file(tmp_path, mock_kuka.endpoint)
    p, lines = _start(["--cell", str(cell), "--seed", "3", "--yes", "--models", str(homing_stack)])
    try:
        _wait_line(lines, "approach", 120)
        time.sleep(3.0)
        t_kill = time.time()
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=10)
    finally:
        if p.poll() is None:
            p.kill()
    logs = list((tmp_path / "logs").glob("*.mcap"))
    assert len(logs) == 1
    log = TrialLog.open(logs[0])
    assert not log.closed_cleanly  # no summary, no trial_end record: the writer never closed
    stamps = [m.log_time_ns / 1e9 for m in log.messages([LogTopic.LBR_STATE.value], decode=False)]
    assert stamps, "no arm state readable"
    assert stamps[-1] >= t_kill - 1.0, f"last readable state {t_kill - stamps[-1]:.2f} s before the kill"
    # the decision before the motion is readable too
    assert log.decisions() and log.planner_inputs().depth_frame is not None
    cmds = [m.log_time_ns / 1e9 for m in log.messages([LogTopic.JOINT_COMMAND.value], decode=False)]
    assert cmds and cmds[-1] >= t_kill - 1.0


def test_ctrl_c_during_approach_aborts_safely(mock_kuka, homing_stack: Path, tmp_path: Path) -> None:
    cell = _cell_file(tmp_path, mock_kuka.endpoint)
    p, lines = _start(["--cell", str(cell), "--seed", "3", "--yes", "--models", str(homing_stack)])
    try:
        _wait_line(lines, "approach", 120)
        n_before = _wait_commands(tmp_path / "logs", 50, 60.0)  # the arm is moving: commands are streaming
        for _ in range(3):  # an operator hammering Ctrl-C: the later ones must not cut the safe stop short
            p.send_signal(signal.SIGINT)
            time.sleep(0.3)
        try:
            rc = p.wait(timeout=60)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                "trial did not end within 60 s of SIGINT; stderr with every thread's stack:\n" + _stacks(p, lines)
            ) from None
    finally:
        if p.poll() is None:
            p.kill()
    assert rc == 4, f"exit {rc}"
    log = TrialLog.open(next((tmp_path / "logs").glob("*.mcap")))
    assert log.closed_cleanly and log.metadata("cautery.trial_end")["outcome"] == "aborted"
    enables = [
        decode(MsgType.CAUTERY_COMMAND, m.data).enable
        for m in log.messages([LogTopic.CAUTERY_COMMAND.value], decode=False)
    ]
    assert not any(enables)
    cmds = list(log.messages([LogTopic.JOINT_COMMAND.value], decode=False))
    assert len(cmds) >= n_before  # the abort came during the motion, not before it
    states = [decode(MsgType.LBR_STATE, m.data) for m in log.messages([LogTopic.LBR_STATE.value], decode=False)]
    q_end = [np.asarray(st.measured_joint_position) for st in states[-20:]]
    assert max(float(np.max(np.abs(q - q_end[-1]))) for q in q_end) < 1e-4, "the arm was still moving at the end"


def _no_motion(log_dir: Path, outcome: str) -> None:
    (path,) = log_dir.glob("*.mcap")
    log = TrialLog.open(path)
    assert log.closed_cleanly and log.metadata("cautery.trial_end")["outcome"] == outcome
    assert not list(log.messages([LogTopic.JOINT_COMMAND.value], decode=False)), "a command was sent"


def test_end_of_input_at_the_prompt_declines(mock_kuka, homing_stack: Path, tmp_path: Path) -> None:
    """No ``--yes`` and stdin at its end (Ctrl-D, a closed pipe): the plan is not confirmed — a refusal (3),
    not the fault (5) an unhandled EOFError used to make of it."""
    cell = _cell_file(tmp_path, mock_kuka.endpoint)
    p = subprocess.run(
        [CAUTERY, "trial", "--cell", str(cell), "--seed", "3", "--models", str(homing_stack)],
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert p.returncode == 3, f"exit {p.returncode}\n{p.stderr[-3000:]}"
    assert "end of input: declined" in p.stderr and "did not confirm the plan" in p.stderr
    assert "Traceback" not in p.stderr
    _no_motion(tmp_path / "logs", "refused")
    (log,) = (tmp_path / "logs").glob("*.mcap")  # the operator is told how to see what happened
    assert f"what happened, in order: cautery log timeline {log}" in p.stderr, p.stderr[-2000:]


def test_sigterm_at_the_prompt_aborts(mock_kuka, homing_stack: Path, tmp_path: Path) -> None:
    cell = _cell_file(tmp_path, mock_kuka.endpoint)
    p, lines = _start(["--cell", str(cell), "--seed", "3", "--models", str(homing_stack)], stdin=subprocess.PIPE)
    try:
        _wait_line(lines, "waiting for the operator's confirmation", 120)
        time.sleep(1.0)  # at the prompt
        p.send_signal(signal.SIGTERM)
        rc = p.wait(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert rc == 4, f"exit {rc}"
    _no_motion(tmp_path / "logs", "aborted")


def test_a_success_whose_log_is_incomplete_does_not_exit_0() -> None:
    """A script that checks ``cautery trial``'s status must not read "all well" when the trial's record is not
    whole (a disk error, dropped messages); a trial that did not succeed keeps its own status."""
    from runtime.cli.exit_codes import ExitCode
    from runtime.cli.trial import exit_code
    from runtime.trial import TrialOutcome, TrialResult, TrialState

    def result(outcome: TrialOutcome, log_error: str | None) -> TrialResult:
        return TrialResult("t", outcome, TrialState.DONE, TrialState.DONE, "", None, log_error=log_error)

    full = "TrialLogError: trial log x.mcap is incomplete: OSError: [Errno 28] No space left on device"
    assert exit_code(result(TrialOutcome.SUCCESS, None)) is ExitCode.OK
    assert exit_code(result(TrialOutcome.SUCCESS, full)) is ExitCode.LOG_INCOMPLETE == 6
    assert exit_code(result(TrialOutcome.FAULT, full)) is ExitCode.FAULT
    assert exit_code(result(TrialOutcome.ABORTED, None)) is ExitCode.ABORTED
    assert result(TrialOutcome.SUCCESS, full).to_dict()["log_error"] == full
