"""The operator's side of a calibration: guiding text per step, prompts through a callable.

On a real cell the CLI passes ``typer.prompt``/``typer.echo``; in the sim cell and in tests
:meth:`OperatorSession.auto` answers every prompt with "go" and keeps the transcript. Every prompt accepts
``q`` (or ``n``, ``no``, ``quit``, ``abort``) to abort: :class:`OperatorAborted`, nothing more is moved or saved.
Before the arm moves by itself (hand-eye pose set, check points) the operator types ``move``
(:meth:`OperatorSession.confirm_motion`): Enter alone is not enough.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from enum import Enum

from runtime.calibration_routines.errors import OperatorAborted

__all__ = ["Step", "GUIDE", "ABORT_ANSWERS", "MOTION_WORD", "OperatorSession"]


class Step(str, Enum):
    """The calibration steps, in the order a new cell runs them."""

    INTRINSICS = "intrinsics"
    HANDEYE = "handeye"
    PIVOT = "pivot"
    TASK = "task"
    CHECK = "check"


GUIDE: dict[Step, str] = {
    Step.INTRINSICS: (
        "Intrinsics: the D405's depth intrinsics and depth scale are read from the stream (per resolution; "
        "run once per resolution the cell uses). Nothing moves."
    ),
    Step.HANDEYE: (
        "Camera to base (hand-eye): mount the 15 mm fiducial sphere on its flange stalk, clear the view "
        "between the arm and the camera, keep the cautery unit OFF. Jog the arm so that the sphere is about "
        "15-20 cm in front of the camera; the arm will then move by itself through the pose set around that "
        "pose (small translations and 10-20 degree tilts) and stop at each for a depth capture. Keep the "
        "e-stop in reach."
    ),
    Step.PIVOT: (
        "Tool tip (pivot): fit the cautery tool, cautery unit OFF. Put the tip into the pivot divot and, with "
        "the arm in hand-guiding mode, tilt the tool through the requested orientations (about 20 degrees, all "
        "around, and rolled) WITHOUT lifting the tip. Confirm each pose when the arm is still."
    ),
    Step.TASK: (
        "Task frame: with the calibrated tool (run 'pivot' first), touch each mark of the task fixture with "
        "the tip in the order asked (origin, x-axis marks, plane marks), lightly, the arm still. Confirm each "
        "touch."
    ),
    Step.CHECK: (
        "Check: the arm moves the calibrated tip to known points (just above the fixture marks and to the "
        "task start point). At each, measure the tip's offset from where it should be and type it in mm "
        "(Enter to skip a point)."
    ),
}
"""What the operator is told at the start of each step on a real cell."""

ABORT_ANSWERS = frozenset({"q", "n", "no", "quit", "abort"})
"""Answers that abort the calibration at any prompt."""

MOTION_WORD = "move"
"""The word the operator types before the arm moves by itself (a keypress is too easy to give by accident)."""


class OperatorSession:
    """Guides an operator step by step.

    Args:
        prompt: asks a question, returns the answer (``typer.prompt``-like).
        say: shows a line of guidance (``typer.echo``-like).
        automatic: True in the sim cell: no one is there; prompts are answered "go" (and recorded).
    """

    def __init__(self, prompt: Callable[[str], str], say: Callable[[str], None], automatic: bool = False) -> None:
        if not callable(prompt) or not callable(say):
            raise TypeError("OperatorSession needs callable prompt and say")
        self._prompt = prompt
        self._say = say
        self.automatic = bool(automatic)
        self.transcript: list[str] = []

    @classmethod
    def auto(cls, say: Callable[[str], None] | None = None) -> OperatorSession:
        """The sim cell's session: every prompt answered "go" (Enter); guidance recorded (and shown)."""
        sink: Callable[[str], None] = say if say is not None else (lambda _text: None)
        return cls(lambda _text: "", sink, automatic=True)

    def say(self, text: str) -> None:
        """Show one line of guidance."""
        self.transcript.append(text)
        self._say(text)

    def guide(self, step: Step) -> None:
        """Show the guiding text of ``step``."""
        self.say(f"[{step.value}] {GUIDE[step]}")

    def _ask(self, step: Step, text: str) -> str:
        self.transcript.append(f"? {text}")
        answer = str(self._prompt(text))
        if answer.strip().lower() in ABORT_ANSWERS:
            raise OperatorAborted(step.value, answer)
        return answer

    def confirm(self, step: Step, text: str) -> None:
        """Ask the operator to do ``text`` and press Enter; :class:`OperatorAborted` on an abort answer."""
        self._ask(step, f"{text} [Enter: done/go, q: abort]")

    def confirm_motion(self, step: Step, text: str) -> None:
        """Before the arm moves by itself: the operator must type :data:`MOTION_WORD`; any other answer (Enter
        included) raises :class:`OperatorAborted` and nothing moves. The automatic (sim) session confirms."""
        answer = self._ask(step, f"{text} — type '{MOTION_WORD}' to let the arm move [anything else: abort]")
        if not self.automatic and answer.strip().lower() != MOTION_WORD:
            raise OperatorAborted(step.value, answer)

    def ask_mm(self, step: Step, text: str) -> float | None:
        """Ask for a length in millimetres; returns metres [m], or None when skipped (empty answer).

        Re-asks (up to 3 times) on an answer that is not a finite number >= 0.
        """
        for _ in range(3):
            answer = self._ask(step, f"{text} [mm, Enter: skip, q: abort]").strip()
            if not answer:
                return None
            try:
                v = float(answer)
            except ValueError:
                self.say(f"'{answer}' is not a number of millimetres")
                continue
            if math.isfinite(v) and v >= 0.0:
                return v * 1e-3
            self.say(f"{answer} mm: need a finite length >= 0")
        return None
