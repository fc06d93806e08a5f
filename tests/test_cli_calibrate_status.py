"""``cautery calibrate`` exit statuses say refused / aborted / fault like the other commands (they were all 1,
indistinguishable from a Python traceback), and Ctrl-C or end of input at a prompt is the abort answer."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from calibration import CalibrationMissing, ResidualTooLarge, TooFewPoses
from runtime.calibration_routines.errors import (
    CalibrationIncomplete,
    IKFailed,
    MotionFault,
    MotionRefused,
    OperatorAborted,
)
from runtime.cli.calibrate import _exit_code, _prompt
from runtime.cli.exit_codes import ExitCode
from runtime.cli.main import app


@pytest.mark.parametrize(
    ("error", "code"),
    [
        (OperatorAborted("handeye", "q"), ExitCode.ABORTED),
        (KeyboardInterrupt(), ExitCode.ABORTED),
        (MotionFault(["tracking error 0.2 rad > 0.05 rad"]), ExitCode.FAULT),
        (MotionRefused("joint 4 margin", 0.01, 0.087), ExitCode.REFUSED),
        (IKFailed(1e-3, 0.1, (1e-5, 1e-4), "limits"), ExitCode.REFUSED),
        (CalibrationIncomplete(["pivot"]), ExitCode.REFUSED),
        (CalibrationMissing("cal.json"), ExitCode.REFUSED),
        (TooFewPoses("hand-eye poses", 5, 12), ExitCode.REFUSED),
        (ResidualTooLarge("T_base_camera", "rms", 2e-3, 1e-3), ExitCode.REFUSED),
    ],
)
def test_exit_status_of_each_ending(error: BaseException, code: ExitCode) -> None:
    assert _exit_code(error) is code


@pytest.mark.parametrize("typed", ["", "\n"])
def test_end_of_input_or_enter_at_a_prompt(typed: str) -> None:
    with CliRunner().isolation(input=typed):
        answer = _prompt("the arm will move — type 'move'")
    assert answer == ("q" if typed == "" else "")  # EOF is the abort answer; Enter is an (empty) answer


def test_bad_cell_is_a_usage_error() -> None:
    r = CliRunner().invoke(app, ["calibrate", "check", "--cell", "no/such/cell.yaml"])
    assert r.exit_code == ExitCode.USAGE and "does not exist" in r.output


@pytest.mark.parametrize(
    ("step", "guided"),
    [("intrinsics", True), ("pivot", True), ("task", True), ("handeye", False), ("check", False), ("all", False)],
)
def test_only_the_steps_that_do_not_move_a_real_arm_open_a_file_being_redone(
    step: str, guided: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A real cell's file being redone (the pivot refitted, the task frame not yet) opens for the steps that
    send the arm no command — intrinsics, and pivot and task, guided by hand — so the task step can finish it
    (``open_cell(calibrating=True)``). Hand-eye, check and all move the arm by themselves with the file's tool
    and fence: they open like every other command, which refuses such a file (``runtime.cell._real_frames``;
    end to end in test_calibration_sim.py)."""
    import runtime.cli.calibrate as calibrate_cli
    from runtime.cell import CellError

    seen: list[dict[str, object]] = []

    def refuse(cfg: object, **kwargs: object) -> None:
        seen.append(kwargs)
        raise CellError("stopped here by the test")

    monkeypatch.setattr(calibrate_cli, "open_cell", refuse)
    r = CliRunner().invoke(app, ["calibrate", step, "--cell", "sim"])
    assert r.exit_code == ExitCode.REFUSED and "stopped here by the test" in r.output, r.output
    assert seen == [{"calibrating": guided}]
