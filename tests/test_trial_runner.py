"""The trial state machine against the mock KUKA process over real zenoh.

Refused preflights (each reason): no motion after the refusal, the log kept and closed. An abort at each state
(the same path Ctrl-C takes): cautery off, arm stopped, log closed. Replay of a logged decision reproduces it.
The model stack here is a real exported ONNX stack with random weights and a permissive gate (so it plans);
the trained stack's end-to-end success is tested in ``test_trial_e2e.py``.
"""

from __future__ import annotations

import shutil
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from hardware.ros_messages import MsgType, decode
from runtime.cell_config import cell_config_from_dict, load_cell_config
from runtime.trial import PreapprovedOperator, PreflightCheck, TrialOptions, TrialOutcome, TrialRunner, TrialState
from runtime.trial_log.reader import TrialLog
from runtime.trial_log.topics import LogTopic

pytestmark = pytest.mark.hil


@pytest.fixture
def mock_kuka(request: pytest.FixtureRequest, start_mock_kuka: Any) -> Any:
    """The mock KUKA with a 0.5 s command watchdog: whole trials stream for tens of seconds on a shared 2-core
    CI machine, where a 100 ms stall of either process is not what these tests are about (the watchdogs have
    their own tests with tight timeouts in test_mock_kuka_hil.py and test_executor_hil.py)."""
    return start_mock_kuka(*tuple(getattr(request, "param", ())), "--command-timeout", "0.5")


def _cfg(endpoint: str, log_dir: Path, **sections: dict[str, Any]) -> Any:
    cfg = load_cell_config("sim").with_overrides(
        zenoh={"connect": [endpoint]},
        log={"dir": log_dir, "min_free_mb": 1},
        safety={"state_timeout": 0.3},
        control={"max_deadline_misses": 60},  # 0.3 s at 200 Hz, as the state watchdog (a 55 ms CI stall faulted)
    )
    return cfg.with_overrides(**sections) if sections else cfg


def _commands_in(log_path: Path) -> int:
    log = TrialLog.open(log_path)
    return sum(1 for _ in log.messages([LogTopic.JOINT_COMMAND.value], decode=False))


def _trial_end(log_path: Path) -> dict[str, str]:
    log = TrialLog.open(log_path)
    assert log.closed_cleanly, f"log {log_path} not closed cleanly"
    return dict(log.metadata("cautery.trial_end") or {})


class _Recorder:
    def __init__(self) -> None:
        self.states: list[TrialState] = []

    def __call__(self, state: TrialState, detail: str) -> None:
        self.states.append(state)


# ------------------------------------------------------------------------------------------- refusals
def test_refused_when_model_stack_fails_verification(mock_kuka, homing_stack: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad_stack"
    shutil.copytree(homing_stack, bad)
    p = bad / "policy.onnx"
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0xFF
    p.write_bytes(bytes(data))
    rec = _Recorder()
    r = TrialRunner(
        _cfg(mock_kuka.endpoint, tmp_path / "logs"), TrialOptions(seed=1, models=bad), PreapprovedOperator(), rec
    ).run()
    assert r.outcome is TrialOutcome.REFUSED and r.last_state is TrialState.PREFLIGHT
    assert PreflightCheck.MODEL_STACK.value in r.reason and "policy.onnx" in r.reason
    assert r.log_path is not None and _trial_end(r.log_path)["outcome"] == "refused"
    assert _commands_in(r.log_path) == 0
    assert TrialState.CAPTURE not in rec.states


def test_refused_when_the_cells_rollouts_do_not_fit_the_planner(mock_kuka, homing_stack: Path, tmp_path: Path) -> None:
    """A cell asking for 10000 rollouts of 1000 steps (each within the config's bounds, their product past the
    planner's): refused at PREFLIGHT, naming the model stack — it used to open the cell, capture, and FAULT at
    PLAN (exit 5, which says the arm was stopped by a safety check)."""
    cfg = _cfg(mock_kuka.endpoint, tmp_path / "logs", models={"rollouts": 10000, "horizon": 1000})
    r = TrialRunner(cfg, TrialOptions(seed=2, models=homing_stack), PreapprovedOperator()).run()
    assert r.outcome is TrialOutcome.REFUSED and r.last_state is TrialState.PREFLIGHT, (r.outcome, r.reason)
    assert PreflightCheck.MODEL_STACK.value in r.reason and "rollouts" in r.reason, r.reason
    assert _commands_in(r.log_path) == 0


def test_a_plan_that_leaves_the_workspace_is_refused_before_the_review(
    mock_kuka, homing_stack: Path, tmp_path: Path
) -> None:
    """A cell whose workspace box ends 9 cm above the table: the plan's retract point (8 cm above the cut) lies
    outside it. Refused at PLAN, the operator never asked — it used to be confirmed and armed, then refused by
    the executor ("outside the workspace")."""
    asked: list[str] = []

    class _Recording(PreapprovedOperator):
        def confirm_motion(self, summary: dict[str, Any]) -> bool:
            asked.append("confirm")
            return True

    cfg = _cfg(
        mock_kuka.endpoint,
        tmp_path / "logs",
        safety={"state_timeout": 0.3, "workspace_min": [-0.15, -0.6, 0.015], "workspace_max": [0.15, -0.2, 0.09]},
    )
    r = TrialRunner(cfg, TrialOptions(seed=3, models=homing_stack), _Recording()).run()
    assert r.outcome is TrialOutcome.REFUSED and r.last_state is TrialState.PLAN, (r.outcome, r.reason)
    assert "the planned motion leaves the workspace" in r.reason and "retract point" in r.reason, r.reason
    assert asked == []
    assert _commands_in(r.log_path) == 0


def test_a_tool_outside_the_workspace_box_is_refused_with_advice_that_can_work(
    mock_kuka, homing_stack: Path, tmp_path: Path
) -> None:
    """helper-59: a home pose with the tip below the box floor was refused with "move it first (`cautery move
    --to 0 -0.3 0.05`)" — a move the supervisor refuses at once, its tip being outside the box. The refusal
    now says no supervised motion starts there and what does (here the box floor raised above the rest pose)."""
    cfg = _cfg(
        mock_kuka.endpoint,
        tmp_path / "logs",
        control={"start_tolerance": 1e-6},
        safety={"state_timeout": 0.3, "workspace_min": [-0.15, -0.6, 0.06]},  # the tip rests at task z 0.05
    )
    r = TrialRunner(cfg, TrialOptions(seed=2, models=homing_stack), PreapprovedOperator()).run()
    assert r.outcome is TrialOutcome.REFUSED and r.last_state is TrialState.CAPTURE, (r.outcome, r.reason)
    assert "the tool tip at task" in r.reason and "outside the workspace box: task z = 0.0500 m" in r.reason, r.reason
    assert "no supervised motion can start outside the box" in r.reason and "robot.home_joints" in r.reason
    assert _commands_in(r.log_path) == 0


def test_a_tool_away_from_the_stacks_start_refuses_the_capture(mock_kuka, homing_stack: Path, tmp_path: Path) -> None:
    """The mock arm's tip rests 0.02 mm from the stack's start; with a tolerance below that the trial is refused at
    CAPTURE — no frame taken, no setpoint — naming the tip, the start, the distance and the way to move there."""
    cfg = _cfg(mock_kuka.endpoint, tmp_path / "logs", control={"start_tolerance": 1e-6})
    runner = TrialRunner(cfg, TrialOptions(seed=2, models=homing_stack), PreapprovedOperator())
    r = runner.run()
    # an e-stop reaching the listener after the trial ended (an echo of the cell's latch) changes nothing
    from safety.estop import EStopRecord, EStopSource

    runner._on_estop(EStopRecord(EStopSource.ZENOH, "late echo", time.monotonic()))
    assert not runner.abort_requested
    assert r.outcome is TrialOutcome.REFUSED and r.last_state is TrialState.CAPTURE, (r.outcome, r.reason)
    assert "from the model stack's start [0.0, -0.3, 0.05] m" in r.reason, r.reason
    assert "control.start_tolerance 0.001 mm" in r.reason, r.reason
    assert "cautery move --cell sim --to 0 -0.3 0.05" in r.reason, r.reason
    log = TrialLog.open(r.log_path)
    assert sum(1 for _ in log.messages([LogTopic.DEPTH_IMAGE.value], decode=False)) == 0
    assert _commands_in(r.log_path) == 0
    # its whole log has nothing to replay, and says so — not "or the log was cut"
    from runtime.replay import replay_log
    from runtime.trial_log.errors import LogReadError

    with pytest.raises(LogReadError, match=r"the trial ended REFUSED in capture before planning \(.*nothing to replay"):
        replay_log(r.log_path)


def test_unusable_waypoints_are_refused_before_the_review(
    mock_kuka, homing_stack: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Waypoints the workspace check cannot read (its ExecutorError) refuse the trial at PLAN — not a FAULT."""
    import runtime.executor.executor as executor_module
    from runtime.executor.errors import ExecutorError

    def unreadable(*args: Any, **kwargs: Any) -> Any:
        raise ExecutorError("waypoints must have shape (N, 3) [m], got (2, 2)")

    monkeypatch.setattr(executor_module, "trial_workspace_violations", unreadable)
    cfg = _cfg(mock_kuka.endpoint, tmp_path / "logs")
    r = TrialRunner(cfg, TrialOptions(seed=3, models=homing_stack), PreapprovedOperator()).run()
    assert r.outcome is TrialOutcome.REFUSED and r.last_state is TrialState.PLAN, (r.outcome, r.reason)
    assert "the planned waypoints are unusable: waypoints must have shape (N, 3)" in r.reason, r.reason
    assert _commands_in(r.log_path) == 0


def test_refused_when_calibration_missing(mock_kuka, homing_stack: Path, tmp_path: Path) -> None:
    cfg = _cfg(mock_kuka.endpoint, tmp_path / "logs", calibration={"file": tmp_path / "nope.json"})
    r = TrialRunner(cfg, TrialOptions(seed=1, models=homing_stack), PreapprovedOperator()).run()
    assert r.outcome is TrialOutcome.REFUSED and "calibration" in r.reason and "nope.json" in r.reason
    assert _commands_in(r.log_path) == 0


def test_refused_when_calibration_malformed(mock_kuka, homing_stack: Path, tmp_path: Path) -> None:
    bad = tmp_path / "cal.json"
    bad.write_text('{"format_version": 1, "cell": "sim"')
    cfg = _cfg(mock_kuka.endpoint, tmp_path / "logs", calibration={"file": bad})
    r = TrialRunner(cfg, TrialOptions(seed=1, models=homing_stack), PreapprovedOperator()).run()
    assert r.outcome is TrialOutcome.REFUSED and "calibration" in r.reason
    assert _commands_in(r.log_path) == 0


def test_refused_when_arm_not_connected(homing_stack: Path, tmp_path: Path) -> None:
    from tests.conftest import free_port

    cfg = _cfg(f"tcp/127.0.0.1:{free_port()}", tmp_path / "logs")
    r = TrialRunner(cfg, TrialOptions(seed=1, models=homing_stack, spawn_mock=False), PreapprovedOperator()).run()
    assert r.outcome is TrialOutcome.REFUSED and PreflightCheck.ARM.value in r.reason and "does not answer" in r.reason
    assert _commands_in(r.log_path) == 0


@pytest.mark.parametrize("mock_kuka", [("--no-commanding",)], indirect=True)
def test_refused_when_arm_not_commandable(mock_kuka, homing_stack: Path, tmp_path: Path) -> None:
    cfg = _cfg(mock_kuka.endpoint, tmp_path / "logs")
    r = TrialRunner(
        cfg, TrialOptions(seed=1, models=homing_stack, spawn_mock=False, state_timeout=1.0), PreapprovedOperator()
    ).run()
    assert r.outcome is TrialOutcome.REFUSED and "not commandable" in r.reason and "MONITORING_READY" in r.reason
    assert _commands_in(r.log_path) == 0


@pytest.mark.parametrize("mock_kuka", [("--no-esu",)], indirect=True)
def test_a_sim_cell_refuses_an_arm_that_is_not_the_mock_cell(mock_kuka, homing_stack: Path, tmp_path: Path) -> None:
    """An arm answers on the sim cell's endpoint but no mock unit acknowledges the sim truth — as a real arm's
    bridge would: the sim cell (whose plans --yes confirms) must not drive it."""
    cfg = _cfg(mock_kuka.endpoint, tmp_path / "logs")
    r = TrialRunner(cfg, TrialOptions(seed=1, models=homing_stack, spawn_mock=False), PreapprovedOperator()).run()
    assert r.outcome is TrialOutcome.REFUSED, r
    assert "not the mock cell" in r.reason and mock_kuka.endpoint in r.reason
    assert _commands_in(r.log_path) == 0


def test_refused_when_camera_missing(mock_kuka, homing_stack: Path, tmp_path: Path) -> None:
    data = load_cell_config("sim").model_dump(mode="json")
    data.update(kind="real", sim=None, name="bench")
    data["zenoh"]["connect"] = [mock_kuka.endpoint]
    data["camera"]["serial"] = "000000000000"  # no such D405 on this machine
    data["calibration"]["file"] = str(tmp_path / "cal.json")
    data["log"] = {"dir": str(tmp_path / "logs"), "min_free_mb": 1}
    del data["sim"]
    cfg = cell_config_from_dict(data)
    from runtime.trial import TerminalOperator

    answers = iter(["move", "cut"])
    # the shipped stack: a real cell plans only with a calibrated out-of-distribution gate (the homing stack's
    # is not: below)
    r = TrialRunner(
        cfg, TrialOptions(seed=1, spawn_mock=False), TerminalOperator(ask=lambda _: next(answers))
    ).run()
    assert r.outcome is TrialOutcome.REFUSED and "camera" in r.reason and "000000000000" in r.reason, r.reason
    assert _commands_in(r.log_path) == 0


def test_a_trial_on_an_arm_another_runtime_commands_is_refused_at_preflight_before_anything_is_sent(
    mock_kuka, homing_stack: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """One commander per arm: a trial started while another cell holds the arm's claim is refused as an ARM
    check — also on a host whose name says "camera" (the refusal names the holder's key, host included, and
    was sorted by the words in it)."""
    import socket

    from runtime.cell import open_cell

    monkeypatch.setattr(socket, "gethostname", lambda: "camera-pc")
    cfg = _cfg(mock_kuka.endpoint, tmp_path / "logs")
    with open_cell(cfg, spawn_mock=False) as holder:
        assert holder.command_claim is not None and "camera-pc" in holder.command_claim.key
        r = TrialRunner(cfg, TrialOptions(seed=1, models=homing_stack, spawn_mock=False), PreapprovedOperator()).run()
    assert r.outcome is TrialOutcome.REFUSED and r.last_state is TrialState.PREFLIGHT, r
    assert "preflight refused (arm)" in r.reason and "another runtime is commanding the arm" in r.reason, r.reason
    assert _commands_in(r.log_path) == 0


def test_a_real_cell_refuses_a_stack_whose_ood_gate_is_uncalibrated(homing_stack: Path, tmp_path: Path) -> None:
    """A stack of random weights or an imported checkpoint has a placeholder threshold (the homing stack's:
    1 m², which refuses nothing): a real cell does not plan with it — refused at preflight, before the cell
    is opened; the sim cell's tests plan with it."""
    from models.stack import load_stack
    from runtime.trial import TerminalOperator

    assert load_stack(homing_stack).manifest.ood.calibration is None
    data = {
        "name": "bench",
        "kind": "real",
        "calibration": {"file": str(tmp_path / "c.json")},
        "zenoh": {"connect": ["tcp/127.0.0.1:9"]},
        "log": {"dir": str(tmp_path / "logs"), "min_free_mb": 1},
    }
    r = TrialRunner(
        cell_config_from_dict(data), TrialOptions(seed=1, models=homing_stack), TerminalOperator(ask=lambda _: "no")
    ).run()
    assert r.outcome is TrialOutcome.REFUSED and r.last_state is TrialState.PREFLIGHT, r
    assert PreflightCheck.MODEL_STACK.value in r.reason and "gate is uncalibrated" in r.reason, r.reason
    assert "1 m²" in r.reason and _commands_in(r.log_path) == 0


def test_refused_when_log_dir_unwritable(homing_stack: Path, tmp_path: Path) -> None:
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    cfg = _cfg("tcp/127.0.0.1:9", blocker / "logs")
    r = TrialRunner(cfg, TrialOptions(seed=1, models=homing_stack), PreapprovedOperator()).run()
    assert r.outcome is TrialOutcome.REFUSED and PreflightCheck.LOG_DIR.value in r.reason and r.log_path is None


def test_a_log_dir_that_is_a_file_is_named_as_such(homing_stack: Path, tmp_path: Path) -> None:
    """``--log-dir trial.mcap`` (a file): "cannot be written: File exists" (helper-59) — now what it is."""
    a_file = tmp_path / "trial.mcap"
    a_file.write_bytes(b"not a folder")
    opts = TrialOptions(seed=1, models=homing_stack)
    r = TrialRunner(_cfg("tcp/127.0.0.1:9", a_file), opts, PreapprovedOperator()).run()
    assert r.outcome is TrialOutcome.REFUSED and r.log_path is None
    assert f"log directory '{a_file}' is a file, not a directory" in r.reason, r.reason
    assert a_file.read_bytes() == b"not a folder"


def test_refused_when_the_log_file_cannot_be_created(homing_stack: Path, tmp_path: Path) -> None:
    cfg = _cfg("tcp/127.0.0.1:9", tmp_path / "logs")
    runner = TrialRunner(cfg, TrialOptions(seed=1, models=homing_stack), PreapprovedOperator())
    (tmp_path / "logs" / f"{runner.trial_id}.mcap").mkdir(parents=True)  # the log's name is taken by a folder
    r = runner.run()
    assert r.outcome is TrialOutcome.REFUSED and r.log_path is None
    assert "cannot be written" in r.reason and runner.trial_id in r.reason


def test_refused_when_too_little_disk_space(homing_stack: Path, tmp_path: Path) -> None:
    cfg = _cfg("tcp/127.0.0.1:9", tmp_path / "logs").with_overrides(log={"min_free_mb": 10_000_000})  # 10 TB
    r = TrialRunner(cfg, TrialOptions(seed=1, models=homing_stack), PreapprovedOperator()).run()
    assert r.outcome is TrialOutcome.REFUSED and PreflightCheck.DISK_SPACE.value in r.reason and "MB free" in r.reason


def test_yes_is_refused_on_a_real_cell(tmp_path: Path) -> None:
    data = {"name": "bench", "kind": "real", "calibration": {"file": str(tmp_path / "c.json")}}
    with pytest.raises(Exception, match="real cell"):
        TrialRunner(cell_config_from_dict(data), TrialOptions(seed=0), PreapprovedOperator())


def test_operator_declining_refuses_without_motion(mock_kuka, homing_stack: Path, tmp_path: Path) -> None:
    from runtime.trial import TerminalOperator

    r = TrialRunner(
        _cfg(mock_kuka.endpoint, tmp_path / "logs"),
        TrialOptions(seed=2, models=homing_stack),
        TerminalOperator(ask=lambda _: "no"),
    ).run()
    assert r.outcome is TrialOutcome.REFUSED and r.last_state is TrialState.REVIEW and "did not confirm" in r.reason
    assert _commands_in(r.log_path) == 0
    actions = [
        decode(MsgType.OPERATOR_ACTION, m.data).action
        for m in TrialLog.open(r.log_path).messages([LogTopic.OPERATOR_ACTIONS.value], decode=False)
    ]
    assert actions == ["decline"]


# ------------------------------------------------------------------------------------------- aborts
def _abort_once_moving(runner: TrialRunner, at: TrialState, setpoints: int = 100, timeout: float = 20.0) -> None:
    """Abort ``runner`` once its executor has streamed ``setpoints`` setpoints (mid-motion), or at the timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ex = runner._executor
        if ex is not None and ex.loop.sent >= setpoints:
            break
        time.sleep(0.002)
    runner.abort(f"test abort at {at.value}")


@pytest.mark.parametrize(
    "at", [TrialState.PREFLIGHT, TrialState.CAPTURE, TrialState.PLAN, TrialState.REVIEW, TrialState.APPROACH]
)
def test_abort_at_each_state_stops_safely(mock_kuka, homing_stack: Path, tmp_path: Path, at: TrialState) -> None:
    box: dict[str, Any] = {}
    t_abort: list[float] = []

    def progress(state: TrialState, detail: str) -> None:
        if state is at and not t_abort:
            t_abort.append(time.time())
            if at is TrialState.APPROACH:  # entered before the first setpoint: abort mid-motion instead
                threading.Thread(target=_abort_once_moving, args=(box["runner"], at), daemon=True).start()
            else:
                box["runner"].abort(f"test abort at {at.value}")

    runner = TrialRunner(
        _cfg(mock_kuka.endpoint, tmp_path / "logs"),
        TrialOptions(seed=3, models=homing_stack),
        PreapprovedOperator(),
        progress,
    )
    box["runner"] = runner
    r = runner.run()
    assert r.outcome is TrialOutcome.ABORTED, (r.outcome, r.last_state, r.reason)  # the reason, not truncated
    assert _trial_end(r.log_path)["outcome"] == "aborted"
    log = TrialLog.open(r.log_path)
    # cautery off: no enable was ever requested (aborted before the cut)
    cmds = [
        decode(MsgType.CAUTERY_COMMAND, m.data) for m in log.messages([LogTopic.CAUTERY_COMMAND.value], decode=False)
    ]
    assert not any(c.enable for c in cmds)
    if at is not TrialState.APPROACH:
        assert _commands_in(r.log_path) == 0  # aborted before any motion
    else:
        assert _commands_in(r.log_path) >= 90, "the abort must have come mid-approach, with the arm moving"
        # the arm came to rest: the last 100 ms of measured joints move less than 0.1 mrad
        q = [
            (m.log_time_ns, np.array(decode(MsgType.LBR_STATE, m.data).measured_joint_position))
            for m in log.messages([LogTopic.LBR_STATE.value], decode=False)
        ]
        t_end = q[-1][0]
        tail = np.array([v for t, v in q if t >= t_end - 100_000_000])
        assert np.max(np.abs(tail - tail[-1])) < 1e-4


@pytest.mark.parametrize("at", [TrialState.CUT, TrialState.RETRACT])
def test_abort_during_cut_or_retract(mock_kuka, homing_stack: Path, tmp_path: Path, at: TrialState) -> None:
    """Abort from the control thread itself once the phase starts: cautery off at once, arm stopped."""
    box: dict[str, Any] = {}
    cfg = _cfg(mock_kuka.endpoint, tmp_path / "logs")

    def progress(state: TrialState, detail: str) -> None:
        if state is at and "aborted" not in box:
            box["aborted"] = time.time()
            box["runner"].abort(f"test abort at {at.value}")

    runner = TrialRunner(cfg, TrialOptions(seed=3, models=homing_stack), PreapprovedOperator(), progress)
    box["runner"] = runner
    r = runner.run()
    assert "aborted" in box, f"the trial never reached {at.value}: {r}"  # the abort came in that phase
    assert r.outcome is TrialOutcome.ABORTED, r
    assert r.last_state is at, r
    assert r.execution.get("phase_reached") == ("cut" if at is TrialState.CUT else "retract"), r.execution
    # the abort's event line: its message, without the meaningless "(value 1, bound 0)" of a latch
    assert f"estop: abort: test abort at {at.value} → stop" in r.safety_events, r.safety_events
    log = TrialLog.open(r.log_path)
    status = [
        decode(MsgType.CAUTERY_STATUS, m.data) for m in log.messages([LogTopic.CAUTERY_STATUS.value], decode=False)
    ]
    assert status and not status[-1].enabled
    # the arm came to rest: the last 100 ms of measured joints move less than 0.1 mrad
    q = [
        (m.log_time_ns, np.array(decode(MsgType.LBR_STATE, m.data).measured_joint_position))
        for m in log.messages([LogTopic.LBR_STATE.value], decode=False)
    ]
    tail = np.array([v for t, v in q if t >= q[-1][0] - 100_000_000])
    assert np.max(np.abs(tail - tail[-1])) < 1e-4


@pytest.mark.parametrize(
    ("at", "error"),
    [
        (TrialState.REVIEW, SystemExit(1)),  # rich's console on a broken pipe (``… | tee``, Ctrl-C kills tee)
        (TrialState.CUT, OSError(5, "Input/output error")),  # the terminal is gone, energy on
    ],
)
def test_a_failing_operator_display_aborts_the_trial(
    mock_kuka, homing_stack: Path, tmp_path: Path, at: TrialState, error: BaseException
) -> None:
    """The operator can no longer see what the arm does: the trial aborts (cautery off, the arm stopped), the
    display is not tried again, the log records why and is closed, and the result says ABORTED — not the
    runner's "internal error" with the abort skipped."""
    shown: list[TrialState] = []

    def progress(state: TrialState, detail: str) -> None:
        shown.append(state)
        if state is at:
            raise error

    cfg = _cfg(mock_kuka.endpoint, tmp_path / "logs")
    r = TrialRunner(cfg, TrialOptions(seed=3, models=homing_stack), PreapprovedOperator(), progress).run()
    assert r.outcome is TrialOutcome.ABORTED, (r.outcome, r.reason)
    assert "the operator display failed" in r.reason and type(error).__name__ in r.reason, r.reason
    assert shown[-1] is at  # not called again after it failed
    assert _trial_end(r.log_path)["outcome"] == "aborted"
    log = TrialLog.open(r.log_path)
    actions = [
        decode(MsgType.OPERATOR_ACTION, m.data)
        for m in log.messages([LogTopic.OPERATOR_ACTIONS.value], decode=False)
    ]
    assert any(a.action == "display_failed" for a in actions)
    if at is TrialState.REVIEW:
        assert _commands_in(r.log_path) == 0  # aborted before any motion
    else:
        status = [
            decode(MsgType.CAUTERY_STATUS, m.data)
            for m in log.messages([LogTopic.CAUTERY_STATUS.value], decode=False)
        ]
        assert status and not status[-1].enabled


def test_a_cut_the_mock_unit_did_not_register_faults_the_trial_and_says_why(
    mock_kuka, homing_stack: Path, tmp_path: Path
) -> None:
    """The homing stack plans its cut 25 mm from where the sim puts the attachment: the motion completes, the
    energy is on for the cut, the mock unit registers nothing, and the trial is a FAULT whose reason carries
    the unit's account of the burst (its time within the radius, the closest approach) — not a bare "no"."""
    cfg = _cfg(mock_kuka.endpoint, tmp_path / "logs", sim={"attachment": [0.025, -0.40]})
    streaming_at_done: list[bool] = []

    def progress(state: TrialState, detail: str) -> None:
        if state is TrialState.DONE:  # the motion is over: the control loop no longer streams the hold
            streaming_at_done.append(any(t.name == "cautery-control-loop" for t in threading.enumerate()))

    r = TrialRunner(cfg, TrialOptions(seed=5, models=homing_stack), PreapprovedOperator(), progress).run()
    assert streaming_at_done == [False]
    assert r.outcome is TrialOutcome.FAULT, (r.outcome, r.reason)
    assert r.execution.get("status") == "done" and r.execution.get("cautery_on_time_s", 0.0) > 1.0, r.execution
    assert "did not register the cut (the mock unit: no cut: energised" in r.reason, r.reason
    assert "within 5.0 mm for 0.000 s" in r.reason and "closest" in r.reason, r.reason
    assert r.sim["cut_registered"] is False and r.sim["cut_missed"] and "closest" in r.sim["cut_missed"]
    assert _trial_end(r.log_path)["outcome"] == "fault"


# ------------------------------------------------------------------------------------------- replay
def test_replay_reproduces_the_logged_decision(
    mock_kuka, homing_stack: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from runtime.replay import ReplayError, replay_log

    box: dict[str, Any] = {}

    def progress(state: TrialState, detail: str) -> None:
        if state is TrialState.REVIEW:
            box["runner"].abort("stop after planning")

    runner = TrialRunner(
        _cfg(mock_kuka.endpoint, tmp_path / "logs"),
        TrialOptions(seed=11, models=homing_stack),
        PreapprovedOperator(),
        progress,
    )
    box["runner"] = runner
    r = runner.run()
    rep = replay_log(r.log_path)
    assert rep.reproduced and rep.cloud_identical and rep.differences == (), rep.differences
    assert rep.replayed == rep.logged
    # another stack: not a reproduction, and the replay says so and what it would have chosen
    from models.defaults import paper_stack_spec
    from models.export import StackNetworks, export_stack

    other = tmp_path / "other_stack"
    export_stack(StackNetworks.random(1), paper_stack_spec(data="random (test)", tool="test", ood_threshold=1.0), other)
    rep2 = replay_log(r.log_path, models=other)
    assert not rep2.same_stack and not rep2.reproduced
    assert rep2.differences and rep2.differences[0].startswith("stack:")
    assert rep2.replayed["status"] in ("planned", "no_convergence", "ood_refused")
    # ... and it plans as that stack would: with its own manifest's N and T (the trial set neither)
    small = tmp_path / "small_stack"
    spec = paper_stack_spec(data="random (test)", tool="test", ood_threshold=1.0)
    export_stack(StackNetworks.random(1), spec.model_copy(update={"rollouts": 50, "horizon": 20}), small)
    rep_small = replay_log(r.log_path, models=small)
    assert rep_small.decision.plan is not None and rep_small.decision.plan.rollouts.shape[:2] == (50, 21)
    assert any("rollouts: shape (200, 31" in d for d in rep_small.differences), rep_small.differences
    assert rep.log_damage == ""  # an intact log says nothing about the file
    cut_short = tmp_path / "cut_short.mcap"  # the last bytes lost (a killed writer): the replay says so
    data = r.log_path.read_bytes()
    cut_short.write_bytes(data[: len(data) - 200])
    rep_cut = replay_log(cut_short)
    assert rep_cut.reproduced and rep_cut.log_damage.startswith("TRUNCATED"), rep_cut.log_damage
    cfg_yaml = yaml.safe_load(TrialLog.open(r.log_path).attachment("cell_config.yaml").data)
    assert cfg_yaml["name"] == "sim"
    # a log without the plan's summary (what a trial killed between its rollouts and its summary leaves):
    # the stack's hashes are still in the log (its cautery.models record, from preflight), so the replay with
    # the logged stack is a reproduction, not a "hashes differ"
    cut = tmp_path / "no_summary.mcap"
    _copy_without(r.log_path, cut, LogTopic.PLAN_SUMMARY.value)
    assert dict(TrialLog.open(cut).planner_inputs().model_hashes) == {}  # no summary in it
    rep3 = replay_log(cut)
    assert rep3.same_stack and rep3.reproduced and rep3.differences == (), rep3.differences
    # ... and without the preflight's record too: no stack's hashes anywhere — refused, not "every file changed"
    blind = tmp_path / "no_hashes.mcap"
    _copy_without(r.log_path, blind, LogTopic.PLAN_SUMMARY.value, metadata="cautery.models")
    with pytest.raises(ReplayError, match=r"the log records no hashes of the stack .* --models DIR"):
        replay_log(blind)
    assert replay_log(blind, models=homing_stack).replayed["status"] == rep.replayed["status"]  # on purpose
    # the same stack with metrics recorded in its manifest since (`models eval --record`): still the same
    # stack, a reproduction with a note — not "hashes differ" (its manifest's hash changed)
    from models.manifest import Manifest, load_manifest, write_manifest
    from models.training.sample_efficiency import record_metrics

    evaluated = tmp_path / "evaluated_stack"
    shutil.copytree(homing_stack, evaluated)
    record_metrics(evaluated, {"held_out_accuracy": 0.9})
    rep4 = replay_log(r.log_path, models=evaluated)
    assert rep4.same_stack and rep4.reproduced and rep4.differences == (), rep4.differences
    assert len(rep4.notes) == 1 and "provenance" in rep4.notes[0], rep4.notes
    assert rep.notes == ()
    # ... but another contract over the same graphs (here N) is another stack
    recontracted = tmp_path / "recontracted_stack"
    shutil.copytree(homing_stack, recontracted)
    m = load_manifest(recontracted)
    write_manifest(Manifest.build(m.spec().model_copy(update={"rollouts": 150}), m.files), recontracted)
    rep5 = replay_log(r.log_path, models=recontracted)
    assert not rep5.same_stack and not rep5.reproduced and rep5.notes == ()
    # `cautery replay --models` with a stack that makes no plan exits 3 — it exited 0, the code for "the other
    # stack planned", so a script over stacks could not tell a refusal from a plan
    from typer.testing import CliRunner

    from runtime.cli.app import app
    from runtime.cli.exit_codes import ExitCode

    refusing = tmp_path / "refusing_stack"
    spec = paper_stack_spec(data="random (test)", tool="test", ood_threshold=1e-9)  # everything out of distribution
    export_stack(StackNetworks.random(1), spec, refusing)
    res = CliRunner().invoke(app, ["replay", str(r.log_path), "--models", str(refusing)])
    assert res.exit_code == ExitCode.REFUSED and "'status': 'ood_refused'" in res.output, res.output
    assert "'chosen_used': False" in res.output, res.output  # the best rollout of a refused plan: not used
    assert rep.replayed["chosen_used"] is (rep.replayed["status"] == "planned") is True
    res = CliRunner().invoke(app, ["replay", str(r.log_path), "--models", str(small)])
    planned = rep_small.replayed["status"] == "planned"
    assert res.exit_code == (ExitCode.OK if planned else ExitCode.REFUSED), (rep_small.replayed, res.output)
    # the logged stack's folder gone since the trial: the refusal asks for a copy, naming its files' hashes
    import runtime.replay as replay_module

    monkeypatch.setattr(replay_module, "_logged_stack_dir", lambda log: tmp_path / "moved_away")
    with pytest.raises(ReplayError, match=r"give a copy of the stack it planned with: --models DIR \(decoder ") as e:
        replay_log(r.log_path)
    logged = TrialLog.open(r.log_path).metadata("cautery.models")
    assert logged is not None and f"encoder {logged['encoder'][:12]}…" in str(e.value)
    # ... and changed in its folder since (here its contract): not replayed as the logged stack and called
    # DIVERGED, blaming the decision (helper-59) — refused, naming what changed and both ways on
    monkeypatch.setattr(replay_module, "_logged_stack_dir", lambda log: recontracted)
    with pytest.raises(ReplayError, match=r"is not the one plan .* was made with \(manifest changed since\)") as e:
        replay_log(r.log_path)
    assert f"--models {recontracted} (compared as another stack)" in str(e.value) and "--models DIR (" in str(e.value)
    monkeypatch.setattr(replay_module, "_logged_stack_dir", lambda log: evaluated)  # provenance only: the same
    assert replay_log(r.log_path).reproduced
    # the depth frame lost in a corrupt chunk: the refusal says the file is damaged (it read as never logged)
    from tests.test_trial_log_crash import _chunks

    data = r.log_path.read_bytes()
    for start, length in _chunks(r.log_path):
        bad = bytearray(data)
        bad[start + length - 20] ^= 0xFF  # the chunk's compressed records
        hit = tmp_path / "lost_frame.mcap"
        hit.write_bytes(bytes(bad))
        if TrialLog.open(hit).planner_inputs().depth_frame is None:
            break
    else:
        pytest.fail("no chunk of the log holds the depth frame")
    with pytest.raises(ReplayError, match=r"is not in the log — the file is damaged \(1 corrupt record\(s\) skipped"):
        replay_log(hit)
    no_frame = tmp_path / "no_frame.mcap"  # left out whole, the file intact: no damage to blame
    _copy_without(r.log_path, no_frame, LogTopic.DEPTH_IMAGE.value)
    with pytest.raises(ReplayError, match=r"is not in the log$"):
        replay_log(no_frame)


def _copy_without(src: Path, dst: Path, topic: str, metadata: str | None = None) -> None:
    """``src`` rewritten into ``dst`` with every record but the messages on ``topic`` (and the ``metadata``
    record of that name, if given) (mcap reader → writer)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    with open(src, "rb") as fin, open(dst, "wb") as fout:
        reader = make_reader(fin)
        header = reader.get_header()
        w = Writer(fout)
        w.start(profile=header.profile, library=header.library)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic == topic:
                continue
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                sid = schemas[schema.id] if schema is not None else 0
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, sid, channel.metadata
                )
            w.add_message(channels[channel.id], message.log_time, message.data, message.publish_time, message.sequence)
        for a in reader.iter_attachments():
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        for m in reader.iter_metadata():
            if m.name != metadata:
                w.add_metadata(m.name, dict(m.metadata))
        w.finish()


# ------------------------------------------------------------------------------------------- the log fails
class _DiskFills:
    """A real file whose writes fail with ENOSPC once ``full`` is set (the disk filled up)."""

    def __init__(self, path: Path) -> None:
        self._f = open(path, "xb")  # noqa: SIM115 - closed by the writer
        self.full = threading.Event()

    def write(self, b: bytes) -> int:
        if self.full.is_set():
            raise OSError(28, "No space left on device")
        return self._f.write(b)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


@pytest.mark.parametrize("at", [TrialState.CAPTURE, TrialState.APPROACH])
def test_no_motion_without_a_record(
    mock_kuka, wire: Any, homing_stack: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, at: TrialState
) -> None:
    """The log's disk fills: before the motion the trial is refused (it used to approach and cut with the
    writer dead, counting every message as lost); during the motion it is stopped (the cautery never on)."""
    import runtime.trial_log.writer as writer_module

    streams: list[_DiskFills] = []
    real_writer = writer_module.TrialLogWriter

    def writer_on_a_filling_disk(path: Path, *args: Any, **kw: Any) -> Any:
        streams.append(_DiskFills(path))
        return real_writer(path, *args, stream=streams[-1], **kw)

    monkeypatch.setattr(writer_module, "TrialLogWriter", writer_on_a_filling_disk)
    states = wire.subscribe_raw(wire.keys.state)  # the mock's own: what the arm did (the log cannot say)

    box: dict[str, TrialRunner] = {}

    def fill_once_moving() -> None:  # mid-approach: once 200 setpoints have gone out
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline:
            ex = box["runner"]._executor
            if ex is not None and ex.loop.sent >= 200:
                break
            time.sleep(0.002)
        streams[-1].full.set()

    def progress(state: TrialState, detail: str) -> None:
        if state is at and at is TrialState.APPROACH:
            threading.Thread(target=fill_once_moving, daemon=True).start()
        elif state is at:
            streams[-1].full.set()

    cfg = _cfg(mock_kuka.endpoint, tmp_path / "logs")
    runner = TrialRunner(cfg, TrialOptions(seed=3, models=homing_stack), PreapprovedOperator(), progress)
    box["runner"] = runner
    r = runner.run()
    assert "stopped recording" in r.reason and "No space left on device" in r.reason, r
    q = np.array([decode(MsgType.LBR_STATE, states.get()[1]).measured_joint_position for _ in range(states.qsize())])
    moved = float(np.max(np.abs(q - q[0])))  # [rad]
    if at is TrialState.CAPTURE:
        assert r.outcome is TrialOutcome.REFUSED and r.last_state is TrialState.PLAN, r
        assert moved == 0.0, f"the arm moved {moved} rad with the log dead"
    else:
        assert r.outcome is TrialOutcome.ABORTED, r
        assert r.execution.get("phase_reached") == "approach", r.execution
        assert moved > 1e-3  # it was moving
        assert np.max(np.abs(q[-50:] - q[-1])) < 1e-4  # and came to rest
    esu = [e for e in wire.drain_events(0.2) if e.kind == "esu_output"]
    assert not any("output on" in e.detail for e in esu), esu
    assert r.log_error, "the result must say the log is incomplete"


# ------------------------------------------------------------------------------------------- the operator and time
def test_a_cut_without_the_enable_held_is_no_success(mock_kuka, homing_stack: Path, tmp_path: Path) -> None:
    """The operator types 'move' and 'cut' but never holds the hold key (a real terminal, nobody's hand on it):
    the motion runs to its end with the cautery never on — and the trial says no cut was made (FAULT), where a
    real cell used to report SUCCESS (exit 0)."""
    import os

    from runtime.trial import TerminalOperator
    from runtime.trial.terminal_hold_key import TerminalHoldKey

    master, slave = os.openpty()
    shown: list[tuple[TrialState, str]] = []
    try:
        operator = TerminalOperator(
            ask=lambda prompt: "move" if "'move'" in prompt else "cut",
            show=lambda _: None,
            hold=TerminalHoldKey(fd=slave),
        )
        r = TrialRunner(
            _cfg(mock_kuka.endpoint, tmp_path / "logs"),
            TrialOptions(seed=3, models=homing_stack),
            operator,
            lambda state, detail: shown.append((state, detail)),
        ).run()
    finally:
        os.close(master)
        os.close(slave)
    assert r.execution.get("status") == "done" and r.execution.get("cautery_on_time_s") == 0.0, r.execution
    assert r.outcome is TrialOutcome.FAULT, (r.outcome, r.reason)
    assert "the cautery was never on during the cut" in r.reason, r.reason
    # told when to hold it, and never shown the electrode live
    assert (TrialState.CUT, "executor phase cut: hold SPACE now for energy; let go to switch it off") in shown
    assert not any("ENERGY ON" in detail for _, detail in shown), shown
    log = TrialLog.open(r.log_path)
    cmds = [
        decode(MsgType.CAUTERY_COMMAND, m.data) for m in log.messages([LogTopic.CAUTERY_COMMAND.value], decode=False)
    ]
    assert not any(c.enable for c in cmds)
    assert _trial_end(r.log_path)["outcome"] == "fault"


def test_an_estop_while_the_operator_reviews_aborts_before_any_motion(
    mock_kuka, homing_stack: Path, tmp_path: Path
) -> None:
    """`cautery estop` (its sender, over zenoh) while the plan waits for 'move': the trial aborts (exit 4) the
    moment the prompt returns, without asking to arm the cautery and without a setpoint — it used to ask both
    words and end only in the executor."""
    from hardware.zenoh_session import ZenohEndpoints, ZenohMode
    from runtime.estop_sender import send_estop
    from runtime.trial import TerminalOperator

    client = ZenohEndpoints(mode=ZenohMode.CLIENT, connect=(mock_kuka.endpoint,))  # as `cautery estop` opens it
    asked: list[str] = []
    shown: list[tuple[TrialState, str]] = []
    box: dict[str, TrialRunner] = {}

    def ask(prompt: str) -> str:
        asked.append(prompt)
        report = send_estop(client, "lbr", "test e-stop at review", wait_s=5.0)
        assert report.acknowledged, report
        assert box["runner"].abort_requested  # latched before the trigger returned, so before the ack
        deadline = time.monotonic() + 5.0  # the operator is told while the prompt still waits
        while not any(s is TrialState.ABORTED for s, _ in shown) and time.monotonic() < deadline:
            time.sleep(0.005)
        told = [d for s, d in shown if s is TrialState.ABORTED]
        assert told and "test e-stop at review" in told[0] and "nothing moved" in told[0], shown
        return "move"

    runner = TrialRunner(
        _cfg(mock_kuka.endpoint, tmp_path / "logs"),
        TrialOptions(seed=3, models=homing_stack),
        TerminalOperator(ask=ask, show=lambda _: None),
        lambda state, detail: shown.append((state, detail)),
    )
    box["runner"] = runner
    r = runner.run()
    assert r.outcome is TrialOutcome.ABORTED, (r.outcome, r.reason)
    assert "e-stop" in r.reason and "test e-stop at review" in r.reason, r.reason
    assert len(asked) == 1 and "'move'" in asked[0], asked  # never asked to arm the cautery
    assert _commands_in(r.log_path) == 0
    assert _trial_end(r.log_path)["outcome"] == "aborted"


def test_a_plan_older_than_max_plan_age_is_refused(mock_kuka, homing_stack: Path, tmp_path: Path) -> None:
    """The operator leaves the plan on screen past ``safety.max_plan_age``: the trial is refused at REVIEW, no
    setpoint sent (the tissue may have moved since the frame was captured)."""

    class _SlowReader(PreapprovedOperator):
        def confirm_motion(self, summary: dict[str, Any]) -> bool:
            time.sleep(0.6)
            return True

    cfg = _cfg(mock_kuka.endpoint, tmp_path / "logs", safety={"state_timeout": 0.3, "max_plan_age": 0.5})
    r = TrialRunner(cfg, TrialOptions(seed=3, models=homing_stack), _SlowReader()).run()
    assert r.outcome is TrialOutcome.REFUSED and r.last_state is TrialState.REVIEW, (r.outcome, r.reason)
    assert "safety.max_plan_age 0.5 s" in r.reason and "s old" in r.reason, r.reason
    assert _commands_in(r.log_path) == 0
    actions = [
        decode(MsgType.OPERATOR_ACTION, m.data).action
        for m in TrialLog.open(r.log_path).messages([LogTopic.OPERATOR_ACTIONS.value], decode=False)
    ]
    assert actions[-1] == "plan_expired", actions


def test_a_flickering_electrode_shows_its_latest_state_not_every_change(tmp_path: Path) -> None:
    """The energy lines come from the control thread's queue: a run of changes queued faster than the display
    shows only its latest state (a flicker at the control rate printed one line per cycle), in order with the
    phase changes around it; the end marker still ends the watcher."""
    from runtime.cell_config import load_cell_config

    shown: list[tuple[TrialState, str]] = []
    cfg = load_cell_config("sim").with_overrides(log={"dir": tmp_path})
    runner = TrialRunner(cfg, TrialOptions(seed=3), PreapprovedOperator(), lambda s, d: shown.append((s, d)))
    for item in ("approach", "cut", True, False, True, False, True, "retract", False, True, False, None):
        runner._phases.put(item)
    runner._watch_phases()  # returns at the end marker
    assert shown == [
        (TrialState.APPROACH, "executor phase approach"),
        (TrialState.CUT, "executor phase cut: the enable is held for you (--yes, mock cell)"),
        (TrialState.CUT, "ENERGY ON: the electrode is live"),
        (TrialState.RETRACT, "executor phase retract"),
        (TrialState.RETRACT, "energy off"),
    ], shown
