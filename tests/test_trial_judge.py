"""How a trial's ending is judged from the executor's report (``TrialRunner._judge``), on both cell kinds.

A safety stop or a fault is a FAULT even when the operator pressed Ctrl-C after it (it used to read as an abort:
exit 4 and ``aborted`` in the log); a motion that ran to its end with the cautery never on made no cut, so it is
not a success on any cell (a real cell used to report SUCCESS, exit 0, when the operator never held the enable).
The whole trial paths are in ``test_trial_runner.py``; this is the rule alone, on every status.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime.cell_config import cell_config_from_dict, load_cell_config
from runtime.executor.executor import ExecutionStatus
from runtime.trial import PreapprovedOperator, TerminalOperator, TrialOptions, TrialOutcome, TrialRunner

FAULTS = (ExecutionStatus.STOPPED_SAFETY, ExecutionStatus.FAULT)


def _real(tmp_path: Path) -> TrialRunner:
    cfg = cell_config_from_dict({"name": "bench", "kind": "real", "calibration": {"file": str(tmp_path / "c.json")}})
    return TrialRunner(cfg, TrialOptions(seed=0), TerminalOperator(ask=lambda _: "no"))


def _sim() -> TrialRunner:
    return TrialRunner(load_cell_config("sim"), TrialOptions(seed=0), PreapprovedOperator())


def _execution(status: ExecutionStatus, on_time: Any = 2.0) -> dict[str, Any]:
    return {"status": status.value, "message": f"executor says {status.value}", "cautery_on_time_s": on_time}


@given(status=st.sampled_from(FAULTS), aborted=st.booleans(), safety_lines=st.booleans(), real=st.booleans())
@settings(max_examples=50, deadline=None)
def test_a_safety_stop_or_fault_is_a_fault_whatever_came_after(
    tmp_path_factory: pytest.TempPathFactory, status: ExecutionStatus, aborted: bool, safety_lines: bool, real: bool
) -> None:
    r = _real(tmp_path_factory.mktemp("c")) if real else _sim()
    if aborted:
        r.abort("operator abort (Ctrl-C)")
    if safety_lines:
        r._safety_lines.append("joint_velocity: too fast (value 2, bound 1) → stop")
    outcome, _, reason = r._judge(_execution(status))
    assert outcome is TrialOutcome.FAULT
    assert reason == f"executor says {status.value}"  # the executor's own account, not the abort's


@pytest.mark.parametrize("status", [ExecutionStatus.ABORTED, ExecutionStatus.ESTOP, ExecutionStatus.DONE])
def test_an_abort_without_a_fault_is_an_abort(tmp_path: Path, status: ExecutionStatus) -> None:
    r = _real(tmp_path)
    r.abort("operator abort (Ctrl-C)")
    outcome, _, reason = r._judge(_execution(status))
    assert outcome is TrialOutcome.ABORTED and reason == "operator abort (Ctrl-C)"


@pytest.mark.parametrize("on_time", [0.0, -1.0, None, float("nan"), "2.0"])
def test_a_motion_done_with_the_cautery_never_on_is_no_success_on_a_real_cell(tmp_path: Path, on_time: Any) -> None:
    outcome, _, reason = _real(tmp_path)._judge(_execution(ExecutionStatus.DONE, on_time))
    assert outcome is TrialOutcome.FAULT
    assert "the cautery was never on during the cut" in reason and "no cut was made" in reason


def test_a_motion_done_with_energy_and_no_safety_event_is_a_success_on_a_real_cell(tmp_path: Path) -> None:
    outcome, _, reason = _real(tmp_path)._judge(_execution(ExecutionStatus.DONE, 2.9))
    assert outcome is TrialOutcome.SUCCESS and reason == ""
