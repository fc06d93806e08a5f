"""The benchmarks run: a tiny run of each one CI does not otherwise exercise, so that a change elsewhere cannot
break them silently (the planner-latency script once did). Figures are not checked here (speed is measured
by running the benchmarks themselves), only that they run to the end and print their summary."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(script: str, *args: str, timeout: float = 600.0) -> str:
    proc = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / script), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert proc.returncode == 0, f"{script} exited {proc.returncode}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


def test_planner_latency_runs_to_its_ratios() -> None:
    out = _run(
        "planner_latency.py", "--plans", "3", "--eager-plans", "1", "--torch-plans", "2", "--frames", "1",
        "--configs", "1", "2",
    )
    # config 2 rebuilds the sessions from the verified bytes (the path that once broke)
    assert "ratios from interleaved rounds" in out and "vs (a)" in out and "ours / floor" in out


def test_executor_loop_runs_to_its_targets() -> None:
    out = _run("executor_loop.py", "--seconds", "3", "--inproc-seconds", "2", "--bare-calls", "200")
    # the wire loop against the mock process and the in-process loop (its loopback arm is an Arm too)
    assert "executor loop at 1000 Hz" in out and "targets:" in out and "in-process loop at 1000 Hz" in out
    assert "byte-identical on every call: True" in out
