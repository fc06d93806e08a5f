"""Calibration in the sim cell, end to end: the mock KUKA (own process, real zenoh) moves the fiducial, the
virtual D405 (librealsense software device) films it, the routines fit and save; refusals in the cell context.

One seed end to end (module fixture, ~60 s on this machine): intrinsics, hand–eye (14 poses), pivot (10),
task frame (5 marks), the file, a check at two points. The true frames are perturbed from nominal (seeded),
camera noise on.

The machine is shared (load 5–9 on 2 cores while this was written) and stalls processes for 50–150 ms at
times; the safety limits then stop the arm, correctly, and the run fails. So this file (only) relaxes them:
arm-state staleness 0.5 s, tracking error 0.1 rad, 100 consecutive deadline misses, and the mock's command
watchdog 1 s and velocity-guard time allowance 50 ms (under CPU starvation zenoh drops queued commands of the
DROP-congestion publisher and sends the survivors back to back, which the guard reads as a jump). The limits
themselves are the safety and executor tests' business.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from calibration import (
    Calibration,
    CalibrationMalformed,
    CalibrationMismatch,
    CalibrationStale,
    FiducialNotFound,
    ResidualBounds,
    ResidualTooLarge,
    TooFewPoses,
    TransformName,
    fit_hand_eye,
    load_calibration,
)
from calibration.transform import rotation_angle
from runtime.calibration_routines.accuracy import ISSUE_TARGETS, calibration_accuracy
from runtime.calibration_routines.check_routine import run_check
from runtime.calibration_routines.errors import OperatorAborted
from runtime.calibration_routines.handeye_routine import (
    DEFAULT_FIDUCIAL,
    DEFAULT_HANDEYE_OFFSETS,
    HandEyeSettings,
    run_handeye,
)
from runtime.calibration_routines.joint_mover import JointMover
from runtime.calibration_routines.runner import CellCalibration
from runtime.calibration_routines.session import OperatorSession
from runtime.calibration_routines.workbook import CalibrationWorkbook
from runtime.cell import CellError, open_cell
from runtime.cell_config import CellConfig
from runtime.cli.calibrate import calibration_config
from sim_mock.cell_geometry import NOMINAL_T_BASE_TASK
from sim_mock.cell_truth import FramePerturbation, draw_true_frames, nominal_T_base_camera
from sim_mock.fiducial import FIDUCIAL_RADIUS, NOMINAL_FIDUCIAL_FLANGE
from tests.conftest import CAUTERY, MockKukaProcess, free_port

pytestmark = pytest.mark.hil

SEED = 4
# the routines under test, not the watchdogs (they have their own tests): a CI run saw a 0.77 s stall of the arm
# state in a calibration motion on the shared 2-vCPU machine; 1.0 s is the config's bound. The mock's own
# command timeout is 2.0 s: CI on 518ec42 saw the gap between the rig's rearm and the mover's first command
# pass 1 s (the mover was built in it — it now is built first — and the first motion is planned in it)
LOADED_MACHINE = {"state_timeout": 1.0, "max_tracking_error": 0.1}
LOADED_CONTROL = {"max_deadline_misses": 100}


_MOCK = """
import sys
from sim_mock.mock_kuka import MockKukaConfig, run_mock_kuka
from hardware.zenoh_session import ZenohEndpoints
cfg = MockKukaConfig(command_timeout=2.0, jump_tolerance_s=0.05)
run_mock_kuka(cfg, ZenohEndpoints(listen=(sys.argv[1],)), on_ready=lambda: print("mock-kuka ready", flush=True))
"""


@pytest.fixture(scope="module")
def mock(tmp_path_factory: pytest.TempPathFactory) -> Iterator[MockKukaProcess]:
    """The mock KUKA in its own process with the relaxed watchdog and guard allowance (module docstring)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    err = tmp_path_factory.mktemp("mock") / "mock.stderr"
    with err.open("w") as fh:
        proc = subprocess.Popen(
            [sys.executable, "-c", _MOCK, endpoint],
            stdout=subprocess.PIPE,
            stderr=fh,
            text=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
    mk = MockKukaProcess(proc, endpoint, "lbr", (), err)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.startswith("mock-kuka ready"), mk.stderr()
    stdout = proc.stdout

    def drain() -> None:
        for _ in stdout:
            pass

    threading.Thread(target=drain, daemon=True).start()
    yield mk
    mk.stop()


def _cfg(mock: MockKukaProcess, **overrides: dict[str, Any]) -> CellConfig:
    base = calibration_config("sim", SEED, nominal=False)
    return base.with_overrides(
        zenoh={"connect": [mock.endpoint]}, safety=LOADED_MACHINE, control=LOADED_CONTROL, **overrides
    )


@pytest.fixture(scope="module")
def session(mock: MockKukaProcess, tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    out = tmp_path_factory.mktemp("cal") / "cal.json"
    with open_cell(_cfg(mock), spawn_mock=False) as cell:
        run = CellCalibration.for_sim(cell, out)
        try:
            cal = run.run_all()
            report = run.check(cal, points_task=[[0.0, -0.40, 0.05], [0.0, -0.3, 0.05]])
            # done commanding: the module's tests open cells of their own on this arm (one claim at a time)
            assert cell.command_claim is not None
            cell.command_claim.release()
            yield {"cell": cell, "run": run, "cal": cal, "report": report, "out": out}
        finally:
            run.close()


# ------------------------------------------------------------------------------------------- recovery
def test_end_to_end_recovers_the_true_frames(session: dict[str, Any]) -> None:
    cell, cal = session["cell"], session["cal"]
    truth = cell.truth.frames
    acc = calibration_accuracy(cal, truth.T_base_camera, truth.T_flange_tcp, truth.T_base_task)
    assert acc.passed, acc.as_dict()
    # the truth really is off nominal (else recovering it would prove nothing)
    assert np.linalg.norm(truth.T_base_camera[:3, 3] - nominal_T_base_camera()[:3, 3]) > 1e-3
    assert rotation_angle(truth.T_base_task, NOMINAL_T_BASE_TASK) > np.radians(0.1)
    # and the calibration is far closer to the truth than the nominal guess was
    nominal = np.linalg.norm(truth.T_base_camera[:3, 3] - nominal_T_base_camera()[:3, 3])
    assert acc.camera.translation < 0.1 * nominal
    assert acc.camera.translation <= ISSUE_TARGETS.camera_translation
    assert acc.tool.translation <= ISSUE_TARGETS.tool_offset
    # the file on disk holds what was fitted, for this camera and robot
    loaded = load_calibration(
        session["out"], expected_serial="sim-d405", expected_robot="med7", max_age=timedelta(days=1)
    )
    assert np.allclose(loaded.T_base_camera.matrix, cal.T_base_camera.matrix, atol=1e-12)
    assert loaded.camera.for_resolution(848, 480).fx == pytest.approx(426.6, abs=1e-3)


def test_check_moves_the_calibrated_tip_within_a_millimetre(session: dict[str, Any]) -> None:
    report = session["report"]
    assert report.source == "sim-truth"
    assert len(report.measured) == 2
    assert report.passed, [p.error for p in report.points]
    assert all(p.reach < 1e-4 for p in report.points)


def test_recovered_calibration_drives_the_sim_cell_but_not_its_truth(
    session: dict[str, Any], mock: MockKukaProcess, monkeypatch: pytest.MonkeyPatch
) -> None:
    first = session["cell"]
    cfg = _cfg(mock, calibration={"file": session["out"]})
    import runtime.cell as cell_module

    reads: list[Any] = []  # the file is read (and judged) once, before anything opens: the cell runs with those

    def read_once(*args: Any, **kwargs: Any) -> Any:
        reads.append(real_frames(*args, **kwargs))
        return reads[-1]

    real_frames = cell_module._real_frames
    monkeypatch.setattr(cell_module, "_real_frames", read_once)
    with open_cell(cfg, spawn_mock=False) as cell:
        assert len(reads) == 1 and cell.frames is reads[0]
        cal = session["cal"]
        assert cell.frames.source == str(session["out"])
        for name in ("T_base_camera", "T_flange_tcp", "T_base_task"):
            mine = getattr(cell.frames, name)
            assert np.allclose(mine, getattr(cal, name).matrix, atol=1e-12)
            assert not np.allclose(mine, getattr(cell.truth.frames, name), atol=1e-9)  # recovered, not true
            assert np.array_equal(getattr(cell.truth.frames, name), getattr(first.truth.frames, name))
        tip = cell.kinematics.tcp_pose(np.asarray(cfg.robot.home_joints))
        flange = cell.kinematics.frame_pose(np.asarray(cfg.robot.home_joints), "link_ee")
        assert np.allclose(np.linalg.inv(flange) @ tip, cal.T_flange_tcp.matrix, atol=1e-9)


# ------------------------------------------------------------------------------------------- refusals
def _copy(session: dict[str, Any], dest: Path) -> Path:
    src: Path = session["out"]
    dest.mkdir(parents=True, exist_ok=True)
    shutil.copy(src, dest / src.name)
    shutil.copytree(src.with_name(src.stem + ".data"), dest / (src.stem + ".data"))
    return dest / src.name


def _refused(mock: MockKukaProcess, path: Path, **overrides: dict[str, Any]) -> BaseException:
    with pytest.raises(CellError) as ei:
        open_cell(_cfg(mock, calibration={"file": path}, **overrides), spawn_mock=False)
    assert ei.value.__cause__ is not None
    return ei.value.__cause__


def test_cell_refuses_a_calibration_of_another_camera(session: dict[str, Any], mock: MockKukaProcess) -> None:
    cause = _refused(mock, session["out"], camera={"serial": "d405-other"})
    assert isinstance(cause, CalibrationMismatch)
    assert cause.expected == "d405-other" and cause.found == "sim-d405"


def test_cell_refuses_a_stale_calibration(session: dict[str, Any], mock: MockKukaProcess, tmp_path: Path) -> None:
    path = _copy(session, tmp_path)
    doc = json.loads(path.read_text())
    old = (datetime.now(timezone.utc) - timedelta(days=45)).isoformat()
    for name in TransformName:
        doc[name.value]["date"] = old
    path.write_text(json.dumps(doc))
    cause = _refused(mock, path)
    assert isinstance(cause, CalibrationStale)
    assert cause.max_age == timedelta(days=30)


def test_cell_refuses_residuals_over_their_bounds(
    session: dict[str, Any], mock: MockKukaProcess, tmp_path: Path
) -> None:
    path = _copy(session, tmp_path)
    doc = json.loads(path.read_text())
    r = doc["T_base_camera"]["residuals"]
    doc["T_base_camera"]["bounds"] = {"rms": r["rms"] / 2.0, "max": r["max"] / 2.0 + r["rms"]}
    path.write_text(json.dumps(doc))
    cause = _refused(mock, path)
    assert isinstance(cause, ResidualTooLarge)
    assert cause.value == pytest.approx(r["rms"]) and cause.bound == pytest.approx(r["rms"] / 2.0)


def test_hand_eye_fit_from_the_saved_data_refuses_tight_bounds(session: dict[str, Any]) -> None:
    part = CalibrationWorkbook(session["out"], "sim", "med7").transform(TransformName.T_BASE_CAMERA)
    assert part is not None and part.data_path.name.startswith("handeye-") and part.data_path.suffix == ".npz"
    data = np.load(part.data_path)
    clouds = [data[f"cloud_{k}"] for k in range(len(data["captured"]))]
    again = fit_hand_eye(clouds, data["T_base_flange"], float(data["fiducial_radius"]))
    assert np.allclose(again.T_base_camera, session["cal"].T_base_camera.matrix, atol=1e-9)  # reproducible
    with pytest.raises(ResidualTooLarge):
        fit_hand_eye(clouds, data["T_base_flange"], FIDUCIAL_RADIUS, bounds=ResidualBounds(rms=1e-7, max=2e-7))


def test_cell_refuses_a_malformed_calibration(session: dict[str, Any], mock: MockKukaProcess, tmp_path: Path) -> None:
    path = _copy(session, tmp_path)
    doc = json.loads(path.read_text())
    del doc["T_flange_tcp"]["method"]
    path.write_text(json.dumps(doc))
    cause = _refused(mock, path)
    assert isinstance(cause, CalibrationMalformed)
    assert any("T_flange_tcp.method" in p for p in cause.problems)
    path.write_text(path.read_text()[:-40])  # truncated
    assert isinstance(_refused(mock, path), CalibrationMalformed)


def test_cell_refuses_fit_data_that_was_changed(session: dict[str, Any], mock: MockKukaProcess, tmp_path: Path) -> None:
    path = _copy(session, tmp_path)
    part = CalibrationWorkbook(path, "sim", "med7").transform(TransformName.T_FLANGE_TCP)
    assert part is not None
    npz = part.data_path
    npz.write_bytes(npz.read_bytes() + b"\0")
    cause = _refused(mock, path)
    assert isinstance(cause, CalibrationMalformed)
    assert npz.name in str(cause)


def test_too_few_poses_are_refused_before_anything_moves(session: dict[str, Any]) -> None:
    run: CellCalibration = session["run"]
    moves = run.mover.moves
    few = HandEyeSettings(offsets=DEFAULT_HANDEYE_OFFSETS[:5])
    with pytest.raises(TooFewPoses) as ei:
        run_handeye(
            run.mover,
            run.cell.camera,
            run.prior.T_base_camera,
            run.rig.handeye_center(),
            Path("unused.npz"),
            settings=few,
        )
    assert (ei.value.count, ei.value.minimum) == (5, 12)
    assert run.mover.moves == moves


@pytest.mark.parametrize("answer", ["", "y", "q"])
def test_an_operator_who_does_not_type_move_moves_nothing(session: dict[str, Any], answer: str) -> None:
    """On a real cell the hand-eye pose set and the check move the arm by themselves: Enter alone (or any
    other answer than 'move') aborts before the first motion."""
    run: CellCalibration = session["run"]
    cal: Calibration = session["cal"]
    moves = run.mover.moves
    person = OperatorSession(lambda _q: answer, lambda _t: None)
    with pytest.raises(OperatorAborted):
        run_check(run.mover, cal.T_base_task.matrix, cal.T_flange_tcp.matrix, np.eye(3), session=person)
    with pytest.raises(OperatorAborted):
        run_handeye(
            run.mover, run.cell.camera, run.prior.T_base_camera, run.rig.handeye_center(), Path("unused.npz"),
            session=person,
        )  # fmt: skip
    assert run.mover.moves == moves


def test_a_fiducial_missing_from_one_pose_is_named_by_its_index(session: dict[str, Any]) -> None:
    run: CellCalibration = session["run"]
    part = run.workbook.parts / "T_base_camera.json"
    before = part.read_bytes()
    moves = run.mover.moves
    run.rig.hidden_poses = {2}
    try:
        with pytest.raises(FiducialNotFound) as ei:
            run.handeye()
    finally:
        run.rig.hidden_poses = set()
    assert ei.value.pose_index == 2
    assert "pose 2" in str(ei.value)
    assert run.mover.moves - moves == 3  # stopped at the pose, nothing after it
    assert part.read_bytes() == before  # the refused run did not replace the part


def test_task_frame_is_stale_once_the_tool_is_recalibrated(session: dict[str, Any], tmp_path: Path) -> None:
    path = _copy(session, tmp_path)
    wb = CalibrationWorkbook(path, "sim", "med7")
    assert wb.missing() == []
    tool = wb.transform(TransformName.T_FLANGE_TCP)
    assert tool is not None
    from dataclasses import replace

    wb.put_transform(replace(tool, date=tool.date + timedelta(seconds=1)))  # a pivot redone
    assert any("T_base_task again" in m for m in wb.missing())


def _load(path: Path) -> Any:
    return load_calibration(path, expected_serial="sim-d405", expected_robot="med7", max_age=timedelta(days=1))


def test_a_redone_pivot_keeps_the_file_loadable_for_the_task_step_but_refuses_trials_until_it_is_finished(
    session: dict[str, Any], mock: MockKukaProcess, tmp_path: Path
) -> None:
    """A pivot redone on a cell whose calibration file is in use writes its data to a new file: the file on disk
    (still the old tool and the task frame touched with it) keeps loading, so a calibration session opens the
    cell to redo the task frame — while anything else (a trial, a move, a plan) refuses the file until then,
    naming the redone step and what finishes it. Finishing writes the file with the new tool."""
    path = _copy(session, tmp_path)
    wb = CalibrationWorkbook(path, "sim", "med7")
    old_tool = wb.transform(TransformName.T_FLANGE_TCP)
    assert old_tool is not None and wb.pending(_load(path)) == []
    session["run"].release_arm()  # one commanding cell at a time (the module's session is done moving)
    cfg = _cfg(mock, calibration={"file": path})
    with open_cell(cfg, spawn_mock=False) as cell:  # the file as written opens every cell
        assert cell.frames.source == str(path)
    with open_cell(cfg, spawn_mock=False, calibrating=True) as cell:
        run = CellCalibration.for_sim(cell, path)
        try:
            new_tool = run.pivot().transform
        finally:
            run.close()
    assert new_tool.data_path != old_tool.data_path and old_tool.data_path.is_file()  # the pinned data kept
    written = _load(path)  # the old file still loads, fit data and all
    assert np.array_equal(written.T_flange_tcp.matrix, old_tool.matrix)
    with pytest.raises(CellError, match=r"is being redone.*T_flange_tcp refitted.*T_base_task again.*calibrate task"):
        open_cell(cfg, spawn_mock=False).close()  # (closed should it open)
    with open_cell(cfg, spawn_mock=False, calibrating=True) as cell:
        run = CellCalibration.for_sim(cell, path)
        try:
            run.task()
        finally:
            run.close()
    with open_cell(cfg, spawn_mock=False) as cell:  # finished: the file holds the new tool and opens again
        assert np.array_equal(cell.frames.T_flange_tcp, new_tool.matrix)
    assert CalibrationWorkbook(path, "sim", "med7").pending(_load(path)) == []


def test_the_mover_is_built_before_the_rig_rearms_the_arm(
    session: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The arm leaves commanding after its command watchdog without a command: the rig's rearm comes after the
    mover is built (kinematics, supervisor, loop — over 1 s on a loaded machine), right before the first command;
    a rearm that fails closes the mover it was for."""
    run = session["run"]
    run.release_arm()
    order: list[str] = []
    built = JointMover.from_cell

    def from_cell(*args: Any, **kwargs: Any) -> JointMover:
        order.append("build")
        return built(*args, **kwargs)

    rearm = run.rig.rearm

    def rearm_spy(*args: Any, **kwargs: Any) -> None:
        order.append("rearm")
        rearm(*args, **kwargs)

    monkeypatch.setattr(JointMover, "from_cell", from_cell)
    monkeypatch.setattr(run.rig, "rearm", rearm_spy)
    try:
        assert isinstance(run.mover, JointMover)
        assert order == ["build", "rearm"]
    finally:
        run.release_arm()
    closed: list[JointMover] = []

    def refused(*args: Any, **kwargs: Any) -> None:
        raise CellError("the arm is not commandable after 5 s")

    monkeypatch.setattr(run.rig, "rearm", refused)
    monkeypatch.setattr(JointMover, "close", lambda self: closed.append(self))
    with pytest.raises(CellError, match="not commandable"):
        run.mover  # noqa: B018 - the property opens the mover
    assert len(closed) == 1 and run._mover is None


# ------------------------------------------------------------------------------------------- CLI
def test_cli_reads_intrinsics_and_refuses_a_missing_file(mock: MockKukaProcess, tmp_path: Path) -> None:
    cell = yaml.safe_load(Path("runtime/cells/sim.yaml").read_text())
    cell["zenoh"]["connect"] = [mock.endpoint]
    cell_file = tmp_path / "cell.yaml"
    cell_file.write_text(yaml.safe_dump(cell))
    out = tmp_path / "c.json"
    args = ["--cell", str(cell_file), "--seed", str(SEED), "--out", str(out), "--json"]
    p = subprocess.run([CAUTERY, "calibrate", "intrinsics", *args], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["serial"] == "sim-d405" and doc["intrinsics"][0]["width"] == 848
    assert any("handeye" in m for m in doc["missing"])
    p = subprocess.run([CAUTERY, "calibrate", "check", *args], capture_output=True, text=True, timeout=120)
    assert p.returncode == 3  # ExitCode.REFUSED
    assert "CalibrationMissing" in p.stderr


# ------------------------------------------------------------------------------------------- truth draw
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_true_frames_stay_within_their_documented_perturbation(seed: int) -> None:
    m = FramePerturbation()
    t = draw_true_frames(seed, True)
    assert draw_true_frames(seed, True).T_base_camera.tobytes() == t.T_base_camera.tobytes()  # deterministic
    d_cam = np.linalg.inv(nominal_T_base_camera()) @ t.T_base_camera  # applied in the camera frame
    assert np.all(np.abs(d_cam[:3, 3]) <= m.camera_translation + 1e-12)
    assert rotation_angle(np.eye(3), d_cam[:3, :3]) <= m.camera_rotation + 1e-9
    d_task = np.linalg.inv(NOMINAL_T_BASE_TASK) @ t.T_base_task
    assert np.all(np.abs(d_task[:3, 3]) <= m.task_translation + 1e-12)
    assert rotation_angle(np.eye(3), d_task[:3, :3]) <= m.task_rotation + 1e-9
    tip = t.T_flange_tcp[:3, 3] - np.array([0.0, 0.0, 0.15])  # bend about the flange + offset at the tip
    assert np.linalg.norm(tip) <= 0.15 * m.tool_rotation + np.sqrt(3) * m.tool_translation + 1e-9
    assert np.all(np.abs(t.fiducial_flange - np.asarray(NOMINAL_FIDUCIAL_FLANGE)) <= m.fiducial_translation)
    nominal = draw_true_frames(seed, False)
    assert np.array_equal(nominal.T_base_task, NOMINAL_T_BASE_TASK)


def test_the_routines_fixture_matches_the_mock_fiducial() -> None:
    assert DEFAULT_FIDUCIAL.radius == FIDUCIAL_RADIUS
    assert DEFAULT_FIDUCIAL.offset_flange == NOMINAL_FIDUCIAL_FLANGE


def test_parts_of_another_sim_truth_are_refused(session: dict[str, Any], mock: MockKukaProcess) -> None:
    with open_cell(_cfg(mock, sim={"seed": SEED + 1}), spawn_mock=False) as other:
        with pytest.raises(CalibrationMismatch) as ei:
            CellCalibration.for_sim(other, session["out"])
    assert ei.value.found == {"seed": SEED, "perturb_frames": True}


@pytest.mark.parametrize(
    ("sim", "named"),
    [
        ({"seed": SEED + 1}, f"sim.seed {SEED + 1} and sim.perturb_frames true"),
        ({"perturb_frames": False}, f"sim.seed {SEED} and sim.perturb_frames false"),
    ],
)
def test_a_sim_cell_refuses_a_calibration_file_of_another_sim_truth(
    session: dict[str, Any], mock: MockKukaProcess, sim: dict[str, Any], named: str
) -> None:
    """A sim calibration file in a sim cell of another seed (or without the perturbed frames it was measured
    in): its frames do not fit the scene — every plan was refused by the OOD gate with nothing saying why. The
    cell refuses to open, naming both truths and what to set."""
    cfg = _cfg(mock, calibration={"file": session["out"]}, sim=sim)
    with pytest.raises(CellError) as ei:
        open_cell(cfg, spawn_mock=False)
    msg = str(ei.value)
    assert f"measured in the sim scene of sim.seed {SEED} with sim.perturb_frames true" in msg, msg
    assert f"this cell has {named}" in msg and "set both in the cell file" in msg, msg
    # the command it names calibrates THIS cell's scene (its seed; --nominal for unperturbed frames)
    nominal = "" if sim.get("perturb_frames", True) else " --nominal"
    assert f"--seed {sim.get('seed', SEED)}{nominal} --out NEW.json" in msg, msg
    with open_cell(_cfg(mock, calibration={"file": session["out"]}), spawn_mock=False) as cell:  # its own truth
        assert cell.frames.source == str(session["out"])


def test_a_malformed_sim_truth_part_is_named(session: dict[str, Any], mock: MockKukaProcess, tmp_path: Path) -> None:
    path = _copy(session, tmp_path)
    part = path.with_name(path.stem + ".data") / "parts" / "sim.json"
    for bad in ('{"seed": "4", "perturb_frames": true}', "[4, true]", "{not json"):
        part.write_text(bad)
        with pytest.raises(CellError, match=r"calibration refused: calibration part .*sim\.json"):
            open_cell(_cfg(mock, calibration={"file": path}), spawn_mock=False)


def test_the_sim_calibration_says_which_cell_file_it_fits(
    session: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    from runtime.cli.calibrate import _finish

    _finish(session["run"], "all", True, {})
    doc = json.loads(capsys.readouterr().out)
    assert doc["missing"] == []
    assert doc["use_with"] == (
        f"a sim cell file with sim.seed: {SEED}, sim.perturb_frames: true, "
        f"calibration.file: {Path(session['out']).resolve()}"
    )
