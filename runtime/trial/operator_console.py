"""The operator's side of a trial: confirming the plan before any motion, holding the cautery enable.

Two consoles: :class:`TerminalOperator` asks on the terminal (a typed confirmation — a keypress is too easy to
give by accident) and takes the cautery enable as a key held down on it (a dead-man switch: energy only while
SPACE is held, off within ~0.15 s of letting go; :mod:`runtime.trial.terminal_hold_key`), and
:class:`PreapprovedOperator` for the mock cell and tests only (``--yes``), which a real cell refuses.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from typing import Any, Protocol

from runtime.errors import OperatorInputError
from runtime.trial.terminal_hold_key import TerminalHoldKey

__all__ = [
    "OperatorConsole",
    "HeldInput",
    "TerminalOperator",
    "PreapprovedOperator",
    "CONFIRM_WORD",
    "ENABLE_WORD",
    "is_word",
]

CONFIRM_WORD = "move"
ENABLE_WORD = "cut"


class OperatorConsole(Protocol):
    """What the trial asks of the operator."""

    def confirm_motion(self, summary: dict[str, Any]) -> bool:
        """Show the plan; True only on an explicit confirmation. Any other answer declines."""
        ...

    def arm_cautery_enable(self) -> bool:
        """Arm the cautery enable before the motion starts; True when armed (no motion otherwise). Armed, the
        enable counts as held only while the operator holds it (:meth:`cautery_enable_held`)."""
        ...

    def cautery_enable_held(self) -> bool:
        """Polled every control cycle during the cut (must not block): is the enable still held?"""
        ...

    def release_cautery_enable(self) -> None:
        """Disarm the enable (end of the motion, abort, fault): never held again in this trial."""
        ...

    @property
    def cut_cue(self) -> str:
        """Shown when the cut begins: what to hold now for energy ("" for nothing to say)."""
        ...


class HeldInput(Protocol):
    """A dead-man input the operator holds (a key on the terminal, a foot pedal)."""

    @property
    def key_name(self) -> str:
        """What the operator holds, as told to them ("SPACE", "the pedal")."""
        ...

    def start(self) -> None:
        """Begin reading; ``OperatorInputError`` when it cannot (then it is never held)."""
        ...

    def held(self) -> bool:
        """Is it held now? Never blocks (polled every control cycle)."""
        ...

    def stop(self) -> None:
        """Stop reading; released from then on. Idempotent, never raises."""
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


class TerminalOperator:
    """Asks on the terminal. The plan must be confirmed by typing ``move``, the cautery enable armed by typing
    ``cut``; then the enable is *held* only while the operator holds the hold key (SPACE) down during the cut.

    Letting go switches the energy off (within the key's repeat gap) and holding it again re-arms it; Ctrl-C at
    any time releases it and aborts. End of input (Ctrl-D, a closed stdin) declines, as any other answer does:
    no motion. Without a terminal to hold the key on, the enable cannot be armed: no motion (safety over
    convenience — a typed word alone would keep the electrode enabled with nobody's hand on it).

    Args:
        ask: reads one answer to a prompt (default ``input``).
        show: tells the operator something (default: standard error).
        hold: the held input (default: SPACE on standard input's terminal).
    """

    def __init__(
        self,
        ask: Callable[[str], str] = input,
        show: Callable[[str], None] | None = None,
        hold: HeldInput | None = None,
    ) -> None:
        self._ask = ask
        self._show = show or (lambda s: print(s, file=sys.stderr))
        self._hold: HeldInput = hold if hold is not None else TerminalHoldKey()
        self._armed = threading.Event()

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
        key = self._hold.key_name
        answer = self._answer(
            f"Type '{ENABLE_WORD}' to arm the cautery enable; during the cut, energy only while you hold {key} "
            "down (anything else: no cut): "
        )
        if not is_word(answer, ENABLE_WORD):
            return False
        try:
            self._hold.start()
        except OperatorInputError as e:
            self._show(f"(no cut: {e})")
            return False
        self._armed.set()
        self._show(f"cautery enable armed: hold {key} during the cut for energy; let go to switch it off")
        return True

    @property
    def cut_cue(self) -> str:
        """Shown when the cut begins: the moment to hold the enable (energy only while it is held)."""
        return f"hold {self._hold.key_name} now for energy; let go to switch it off"

    def cautery_enable_held(self) -> bool:
        return self._armed.is_set() and self._hold.held()

    def release_cautery_enable(self) -> None:
        self._armed.clear()
        self._hold.stop()


class PreapprovedOperator(_EnableFlag):
    """``--yes``: confirms the plan and holds the enable without asking. Mock cell and tests only."""

    cut_cue = "the enable is held for you (--yes, mock cell)"

    def confirm_motion(self, summary: dict[str, Any]) -> bool:
        return True

    def arm_cautery_enable(self) -> bool:
        self._held.set()
        return True
