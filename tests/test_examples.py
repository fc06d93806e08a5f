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


@pytest.mark.hil
def test_02_move_mock_arm(mock_kuka) -> None:
    out = _run("02_move_mock_arm.py", "--endpoint", mock_kuka.endpoint)
    assert "status done" in out and "0 safety events" in out


def test_03_plan_once() -> None:
    from models.stack import DEFAULT_STACK_DIR

    if not (DEFAULT_STACK_DIR / "manifest.json").exists():
        pytest.fail(f"the shipped stack {DEFAULT_STACK_DIR} is missing")
    out = _run("03_plan_once.py", "--seed", "5")
    assert "decision: planned" in out and "mm apart" in out
