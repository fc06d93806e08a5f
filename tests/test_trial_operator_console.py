"""The trial's operator console: only the typed words confirm; end of input declines (it used to be a FAULT)."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime.trial.operator_console import CONFIRM_WORD, ENABLE_WORD, PreapprovedOperator, TerminalOperator


def _console(*answers: str | type[BaseException]) -> tuple[TerminalOperator, list[str]]:
    queue = list(answers)
    shown: list[str] = []

    def ask(_prompt: str) -> str:
        a = queue.pop(0)
        if isinstance(a, type):
            raise a
        return a

    return TerminalOperator(ask=ask, show=shown.append), shown


@given(st.text(max_size=12), st.text(max_size=12))
@settings(max_examples=300, deadline=None)
def test_only_the_typed_words_confirm_and_hold_the_enable(confirm: str, enable: str) -> None:
    op, _ = _console(confirm, enable)
    confirmed = op.confirm_motion({})
    assert confirmed is (confirm.strip().lower() == CONFIRM_WORD)
    held = op.arm_cautery_enable()
    assert held is (enable.strip().lower() == ENABLE_WORD)
    assert op.cautery_enable_held() is held
    op.release_cautery_enable()
    assert not op.cautery_enable_held()


def test_the_words_themselves() -> None:
    op, _ = _console(" Move\n", "CUT")
    assert op.confirm_motion({}) and op.arm_cautery_enable() and op.cautery_enable_held()


def test_a_keypress_is_not_a_confirmation() -> None:
    op, _ = _console("", "y")
    assert not op.confirm_motion({})
    assert not op.arm_cautery_enable() and not op.cautery_enable_held()


def test_end_of_input_declines_both_questions() -> None:
    op, shown = _console(EOFError, EOFError)
    assert op.confirm_motion({}) is False
    assert op.arm_cautery_enable() is False and not op.cautery_enable_held()
    assert shown == ["(end of input: declined)"] * 2


def test_ctrl_c_at_a_prompt_is_not_swallowed() -> None:
    """KeyboardInterrupt must reach the runner (it is its abort), not be read as an answer."""
    op, _ = _console(KeyboardInterrupt)
    with pytest.raises(KeyboardInterrupt):
        op.confirm_motion({})


def test_preapproved_operator_holds_the_enable_until_released() -> None:
    op = PreapprovedOperator()
    assert op.confirm_motion({}) and op.arm_cautery_enable() and op.cautery_enable_held()
    op.release_cautery_enable()
    assert not op.cautery_enable_held()
