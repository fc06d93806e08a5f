"""The trial's operator console: only the typed words confirm and arm; the enable is held only while the
operator holds the key down on a real terminal; end of input declines (it used to be a FAULT)."""

from __future__ import annotations

import os
import threading
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime.trial.operator_console import CONFIRM_WORD, ENABLE_WORD, PreapprovedOperator, TerminalOperator
from runtime.trial.terminal_hold_key import TerminalHoldKey


def _console(*answers: str | type[BaseException], fd: int | None = None) -> tuple[TerminalOperator, list[str]]:
    queue = list(answers)
    shown: list[str] = []

    def ask(_prompt: str) -> str:
        a = queue.pop(0)
        if isinstance(a, type):
            raise a
        return a

    return TerminalOperator(ask=ask, show=shown.append, hold=TerminalHoldKey(fd=fd)), shown


def _hold_space(master: int, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        os.write(master, b" ")
        time.sleep(0.02)


def _within(pred: object, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():  # type: ignore[operator]
            return True
        time.sleep(0.005)
    return False


@given(st.text(max_size=12), st.text(max_size=12))
@settings(max_examples=300, deadline=None)
def test_only_the_typed_words_confirm_and_arm_the_enable(confirm: str, enable: str) -> None:
    master, slave = os.openpty()
    try:
        op, _ = _console(confirm, enable, fd=slave)
        confirmed = op.confirm_motion({})
        assert confirmed is (confirm.strip().lower() == CONFIRM_WORD)
        armed = op.arm_cautery_enable()
        assert armed is (enable.strip().lower() == ENABLE_WORD)
        assert not op.cautery_enable_held()  # armed or not: nobody holds the key yet
        op.release_cautery_enable()
        assert not op.cautery_enable_held()
    finally:
        os.close(master)
        os.close(slave)


def test_the_words_arm_and_the_held_key_holds(pty_pair: tuple[int, int]) -> None:
    """Typed 'cut' arms; the enable is then held only while SPACE repeats, released when it stops, held again
    when it is pressed again, and never after the console disarms it."""
    master, slave = pty_pair
    op, shown = _console(" Move\n", "CUT", fd=slave)
    assert op.confirm_motion({}) and op.arm_cautery_enable()
    assert any("hold SPACE" in m for m in shown), shown
    assert not op.cautery_enable_held()
    for _ in range(2):  # hold, let go, hold again
        writer = threading.Thread(target=_hold_space, args=(master, 0.8))
        writer.start()
        assert _within(op.cautery_enable_held, 0.8), "SPACE held for 0.8 s never held the enable"
        writer.join()
        assert _within(lambda: not op.cautery_enable_held(), 0.5), "letting go did not release the enable"
    writer = threading.Thread(target=_hold_space, args=(master, 0.8))
    writer.start()
    assert _within(op.cautery_enable_held, 0.8)
    op.release_cautery_enable()  # the end of the motion, an abort: the key no longer counts
    assert not op.cautery_enable_held()
    writer.join()
    assert not op.cautery_enable_held()


def test_without_a_terminal_the_enable_cannot_be_armed() -> None:
    """A typed word alone (a pipe, a script) would leave the electrode enabled with nobody's hand on it."""
    r, w = os.pipe()
    try:
        op, shown = _console("move", "cut", fd=r)
        assert op.confirm_motion({})
        assert op.arm_cautery_enable() is False and not op.cautery_enable_held()
        assert any("no cut" in m and "not a terminal" in m for m in shown), shown
    finally:
        os.close(r)
        os.close(w)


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


def test_an_abort_stops_the_motion_before_it_waits_for_the_console() -> None:
    """The console's release joins its key reader (up to its poll interval, longer under load): the arm's
    stop must not wait behind it — 50 ms at 0.05 m/s is 2.5 mm more travel."""
    from runtime.cell_config import load_cell_config
    from runtime.trial import TrialOptions, TrialRunner

    order: list[str] = []

    class SlowRelease(PreapprovedOperator):
        def release_cautery_enable(self) -> None:
            order.append("console released")
            time.sleep(0.05)
            super().release_cautery_enable()

    class Motion:
        def abort(self, reason: str) -> None:
            order.append("motion stopped")

    runner = TrialRunner(load_cell_config("sim"), TrialOptions(seed=0), SlowRelease())
    runner._executor = Motion()
    runner.abort("test")
    assert order == ["motion stopped", "console released"]
