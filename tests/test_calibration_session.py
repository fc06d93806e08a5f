"""The calibration's operator prompts (``runtime.calibration_routines.session``): the arm moves by itself only
after the typed word, an abort answer aborts everywhere, a typed length is a finite one in metres or none."""

from __future__ import annotations

import math

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from runtime.calibration_routines.errors import OperatorAborted
from runtime.calibration_routines.session import ABORT_ANSWERS, MOTION_WORD, OperatorSession, Step


def _session(*answers: str) -> OperatorSession:
    queue = list(answers)
    return OperatorSession(lambda _q: queue.pop(0), lambda _t: None)


@given(st.text(max_size=12))
@settings(max_examples=300, deadline=None)
def test_the_arm_moves_by_itself_only_after_the_typed_word(answer: str) -> None:
    ses = _session(answer)
    if answer.strip().lower() == MOTION_WORD:
        ses.confirm_motion(Step.HANDEYE, "the arm will move")
    else:
        with pytest.raises(OperatorAborted):
            ses.confirm_motion(Step.HANDEYE, "the arm will move")
    assert any(MOTION_WORD in line for line in ses.transcript)


def test_enter_alone_does_not_let_the_arm_move() -> None:
    with pytest.raises(OperatorAborted, match="step 'check'"):
        _session("").confirm_motion(Step.CHECK, "the arm will move to 7 points")
    _session(" MOVE ").confirm_motion(Step.CHECK, "the arm will move to 7 points")


def test_the_automatic_sim_session_confirms_motion() -> None:
    ses = OperatorSession.auto()
    ses.confirm_motion(Step.HANDEYE, "the arm will move")
    assert ses.transcript and "type 'move'" in ses.transcript[-1]


@pytest.mark.parametrize("answer", sorted(ABORT_ANSWERS) + [" Q ", "No"])
def test_abort_answers_abort_every_prompt(answer: str) -> None:
    for ask in (
        lambda s: s.confirm(Step.PIVOT, "tilt"),
        lambda s: s.confirm_motion(Step.HANDEYE, "move"),
        lambda s: s.ask_mm(Step.CHECK, "offset"),
    ):
        with pytest.raises(OperatorAborted):
            ask(_session(answer))


@given(st.lists(st.text(max_size=10), min_size=3, max_size=3))
@example(["0\x1f", "", ""])  # whitespace that float() alone does not strip (found by CI)
@settings(max_examples=300, deadline=None)
def test_a_typed_length_is_finite_metres_or_none(answers: list[str]) -> None:
    ses = _session(*answers)
    try:
        v = ses.ask_mm(Step.CHECK, "measured offset")
    except OperatorAborted:
        assert any(a.strip().lower() in ABORT_ANSWERS for a in answers)
        return
    if v is None:
        return
    assert math.isfinite(v) and v >= 0.0
    given_mm = next(float(a.strip()) for a in answers if _ok_mm(a))  # ask_mm strips, as _ok_mm does
    assert v == given_mm * 1e-3


def _ok_mm(a: str) -> bool:
    try:
        x = float(a.strip())
    except ValueError:
        return False
    return math.isfinite(x) and x >= 0.0


def test_lengths() -> None:
    assert _session("0.4").ask_mm(Step.CHECK, "?") == pytest.approx(0.4e-3)
    assert _session("").ask_mm(Step.CHECK, "?") is None
    assert _session("nan", "-1", "abc").ask_mm(Step.CHECK, "?") is None  # three bad answers: skipped
    assert _session("inf", "2").ask_mm(Step.CHECK, "?") == pytest.approx(2e-3)
