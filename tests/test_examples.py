"""The numbered examples run as written (as subprocesses, like a user would run them)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _run(name: str, *args: str, timeout: float = 180.0) -> str:
    p = subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True, text=True, timeout=timeout)
    assert p.returncode == 0, f"{name} failed ({p.returncode}):\n{p.stdout}\n{p.stderr}"
    return p.stdout


def test_01_render_and_perceive() -> None:
    out = _run("01_render_and_perceive.py", "--seed", "2")
    assert "→ 256 points (task frame)" in out and "true attachment" in out


# the examples' motions on a mock and a cell with relaxed watchdogs (0.5 s commands, 0.3 s state): a shared
# 2-core CI machine, where a 100 ms stall is not what these are about (the watchdogs have their own tests)
RELAXED_MOCK = pytest.mark.parametrize("mock_kuka", [("--command-timeout", "0.5")], indirect=True)


@pytest.mark.hil
@RELAXED_MOCK
def test_02_move_mock_arm(mock_kuka, tmp_path: Path) -> None:
    from tests.conftest import sim_cell_file

    cell = sim_cell_file(tmp_path, mock_kuka.endpoint)
    out = _run("02_move_mock_arm.py", "--cell", str(cell))  # the cell file's endpoint: the mock's
    assert "status done" in out and "0 safety events" in out


def test_03_plan_once() -> None:
    from models.stack import DEFAULT_STACK_DIR

    if not (DEFAULT_STACK_DIR / "manifest.json").exists():
        pytest.fail(f"the shipped stack {DEFAULT_STACK_DIR} is missing")
    out = _run("03_plan_once.py", "--seed", "5")
    assert "decision: planned" in out and "mm apart" in out


def test_03_names_a_models_folder_that_is_not_a_stack(tmp_path: Path) -> None:
    p = subprocess.run(
        [sys.executable, str(EXAMPLES / "03_plan_once.py"), "--models", str(tmp_path)],
        capture_output=True, text=True, timeout=120.0,
    )  # fmt: skip
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
    assert f"--models {tmp_path}: no manifest at" in p.stderr, p.stderr


@pytest.mark.hil
def test_04_read_a_trial_log(tmp_path: Path) -> None:
    """Runs a whole trial in the sim cell (its own mock), then reads the log back: the states in order, the
    unit's energy timeline, and the mock unit's account of the cut (registered or missed, with why). The sim
    cell on a free port with the watchdogs relaxed (conftest.sim_cell_file: a shared 2-core CI machine)."""
    from tests.conftest import free_port, sim_cell_file

    cell = sim_cell_file(tmp_path, f"tcp/127.0.0.1:{free_port()}")
    logs_dir = tmp_path / "logs"
    out = _run("04_read_a_trial_log.py", "--seed", "7", "--log-dir", str(logs_dir), "--cell", str(cell), timeout=300.0)
    assert "closed cleanly True" in out, out
    lines = out.splitlines()
    states = [ln.split()[3].rstrip(":") for ln in lines if ln.split()[1:3] == ["s", "trial"]]
    for s in ("preflight", "capture", "plan", "review", "approach", "cut", "retract"):
        assert s in states, (s, states)
    assert states.index("approach") < states.index("cut") < states.index("retract")
    assert any(ln.startswith("energy on ") for ln in lines), out
    assert " sim      cut_registered: " in out or " sim      cut_missed: no cut: " in out, out
    logs = list(logs_dir.glob("*.mcap"))
    assert len(logs) == 1
    again = _run("04_read_a_trial_log.py", "--log", str(logs[0]))  # the same log read alone: the same account
    assert again.splitlines() == lines[1:], (again, out)


@pytest.mark.hil
@RELAXED_MOCK
def test_05_estop_a_motion(mock_kuka, tmp_path: Path) -> None:
    from tests.conftest import sim_cell_file

    cell = sim_cell_file(tmp_path, mock_kuka.endpoint)
    out = _run("05_estop_a_motion.py", "--cell", str(cell))  # the cell file's endpoint: the mock's
    assert "e-stop acknowledged by 1 runtime(s)" in out and "latched: cli: example 5" in out, out
    assert "motion status estop" in out, out


@pytest.mark.hil
@RELAXED_MOCK
def test_05_runs_from_wherever_the_tip_is(mock_kuka, tmp_path: Path) -> None:
    """helper-60: after a move to the box's far side, example 5 aimed 12 cm on, outside the box, and was
    refused; its target now stays inside the box from any start."""
    from tests.conftest import CAUTERY, sim_cell_file

    cell = sim_cell_file(tmp_path, mock_kuka.endpoint)
    moved = subprocess.run(
        [CAUTERY, "move", "--cell", str(cell), "--to", "0.1", "-0.4", "0.1"],
        capture_output=True, text=True, timeout=180,
    )  # fmt: skip
    assert moved.returncode == 0, (moved.stdout, moved.stderr)
    # the motion's end ended the mock's commanding session, as the real arm's: its pendant (the mock's) again
    rearm = subprocess.run([CAUTERY, "sim", "rearm", "--cell", str(cell)], capture_output=True, text=True, timeout=60)
    assert rearm.returncode == 0, (rearm.stdout, rearm.stderr)
    out = _run("05_estop_a_motion.py", "--cell", str(cell))
    assert "motion status estop" in out, out


@pytest.mark.hil
@RELAXED_MOCK
def test_05_ends_when_its_move_is_refused(mock_kuka, tmp_path: Path) -> None:
    """A move refused before it starts (here: the tip rests below the workspace box's floor, where no supervised
    motion starts) left the example waiting forever for the arm to move."""
    import yaml

    from tests.conftest import sim_cell_file

    cell = sim_cell_file(tmp_path, mock_kuka.endpoint)
    data = yaml.safe_load(cell.read_text())
    data["safety"]["workspace_min"] = [-0.15, -0.6, 0.07]  # the tip rests at task z 0.05
    cell.write_text(yaml.safe_dump(data))
    p = subprocess.run(
        [sys.executable, str(EXAMPLES / "05_estop_a_motion.py"), "--cell", str(cell)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert p.returncode == 1 and "the move did not start: refused" in p.stderr, (p.stdout, p.stderr)


@pytest.mark.parametrize("name", ["02_move_mock_arm.py", "05_estop_a_motion.py"])
def test_the_moving_examples_refuse_a_real_cell(name: str, tmp_path: Path) -> None:
    """They move the arm with no typed confirmation (``cautery move`` asks for one): a real cell's file is
    refused before anything is opened."""
    cell = tmp_path / "real.yaml"
    cell.write_text(f"name: bench\nkind: real\ncalibration:\n  file: {tmp_path / 'cal.json'}\n")
    p = subprocess.run([sys.executable, str(EXAMPLES / name), "--cell", str(cell)], capture_output=True, text=True,
                       timeout=120)  # fmt: skip
    assert p.returncode == 1 and "cell 'bench' is a real cell; the examples run sim cells" in p.stderr, p.stderr
