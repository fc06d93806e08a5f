"""The operator's side of a trial: confirming the plan before any motion, holding the cautery enable.

Two consoles: :class:`TerminalOperator` asks on the terminal (a typed confirmation — a keypress is too easy to
give by accident), and :class:`PreapprovedOperator` for the mock cell and tests only (``--yes``), which a real
cell refuses.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from typing import Any, Protocol

__all__ = ["OperatorConsole", "TerminalOperator", "PreapprovedOperator", "CONFIRM_WORD", "ENABLE_WORD", "is_word"]

CONFIRM_WORD = "move"
ENABLE_WORD = "cut"


class OperatorConsole(Protocol):
    """What the trial asks of the operator."""

    def confirm_motion(self, summary: dict[str, Any]) -> bool:
        """Show the plan; True only on an explicit confirmation. Any other answer declines."""
        ...

    def arm_cautery_enable(self) -> bool:
        """Ask for the cautery enable before the motion starts; True when the operator holds it."""
        ...

    def cautery_enable_held(self) -> bool:
        """Polled every control cycle during the cut (must not block): is the enable still held?"""
        ...

    def release_cautery_enable(self) -> None:
        """Drop the enable (end of the cut, abort, fault)."""
        ...


def is_word(answer: str, word: str) -> bool:
    """True only when ``answer`` is ``word`` typed out (case and surrounding white space ignored)."""
    return answer.strip().lower() == word


class _EnableFlag:
    def __init__(self) -> None:
        self._held = threading.Event()

    def cautery_enable_held(self) -> bool:
        return self._held.is_set()

    def release_cautery_enable(self) -> None:
        self._held.clear()


class TerminalOperator(_EnableFlag):
    """Asks on the terminal. The plan must be confirmed by typing ``move``; the cautery enable by ``cut``.

    The enable stays held until the cut ends or the trial stops (Ctrl-C at any time releases it and aborts).
    End of input (Ctrl-D, a closed stdin) declines, as any other answer does: no motion.
    """

    def __init__(self, ask: Callable[[str], str] = input, show: Callable[[str], None] | None = None) -> None:
        super().__init__()
        self._ask = ask
        self._show = show or (lambda s: print(s, file=sys.stderr))

    def _answer(self, prompt: str) -> str:
        """The operator's answer; end of input (Ctrl-D, a closed stdin) is no answer: it declines."""
        try:
            return str(self._ask(prompt))
        except EOFError:
            self._show("(end of input: declined)")
            return ""

    def confirm_motion(self, summary: dict[str, Any]) -> bool:
        answer = self._answer(f"Type '{CONFIRM_WORD}' to approach the planned point (anything else cancels): ")
        return is_word(answer, CONFIRM_WORD)

    def arm_cautery_enable(self) -> bool:
        answer = self._answer(
            f"Type '{ENABLE_WORD}' to hold the cautery enable for the cut (anything else: no cut): "
        )
        if is_word(answer, ENABLE_WORD):
            self._held.set()
            return True
        return False


class PreapprovedOperator(_EnableFlag):
    """``--yes``: confirms the plan and holds the enable without asking. Mock cell and tests only."""

    def confirm_motion(self, summary: dict[str, Any]) -> bool:
        return True

    def arm_cautery_enable(self) -> bool:
        self._held.set()
        return True
