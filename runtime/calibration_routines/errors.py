"""Errors of the calibration routines (motion, operator, sessions). Fit refusals stay ``CalibrationError``.

The routines raise two families: the ``calibration`` package's refusals (:class:`calibration.CalibrationError`:
too few poses, fiducial not found in pose k, residual over bound, ...) and these, rooted at
:class:`runtime.errors.CauteryRuntimeError`, for what happens in the cell around the fits.
"""

from __future__ import annotations

from runtime.errors import CauteryRuntimeError

__all__ = [
    "CalibrationRoutineError",
    "MotionRefused",
    "MotionFault",
    "IKFailed",
    "OperatorAborted",
    "CalibrationIncomplete",
]


class CalibrationRoutineError(CauteryRuntimeError):
    """Root of the calibration routines' own errors."""


class MotionRefused(CalibrationRoutineError):
    """A planned motion was refused before anything was sent (limits, workspace box, tool speed).

    Attributes: what (the check), value, bound, sample (the trajectory sample index, or None).
    """

    def __init__(self, what: str, value: float, bound: float, sample: int | None = None, detail: str = "") -> None:
        self.what = what
        self.value = value
        self.bound = bound
        self.sample = sample
        at = f" at sample {sample}" if sample is not None else ""
        tail = f": {detail}" if detail else ""
        super().__init__(f"motion refused{at}: {what} {value:.6g} outside its bound {bound:.6g}{tail}")


class MotionFault(CalibrationRoutineError):
    """The arm was stopped during a calibration motion (supervisor violation, e-stop, stale state, exception).

    Attributes: reasons (the violations' texts, value and bound included).
    """

    def __init__(self, reasons: list[str]) -> None:
        self.reasons = list(reasons)
        body = "; ".join(self.reasons) if self.reasons else "unknown"
        super().__init__(f"calibration motion stopped (cautery off, arm held): {body}")


class IKFailed(CalibrationRoutineError):
    """No joint solution reaches a flange pose within tolerance and the joint limits.

    Attributes: position_error [m], rotation_error [rad], tolerance (position [m], rotation [rad]).
    """

    def __init__(self, position_error: float, rotation_error: float, tol: tuple[float, float], why: str) -> None:
        self.position_error = position_error
        self.rotation_error = rotation_error
        self.tolerance = tol
        super().__init__(
            f"inverse kinematics failed ({why}): residual {position_error * 1e3:.4f} mm / "
            f"{rotation_error:.3g} rad, tolerance {tol[0] * 1e3:.4f} mm / {tol[1]:.3g} rad"
        )


class OperatorAborted(CalibrationRoutineError):
    """The operator answered a prompt with abort (``q``/``n``); nothing more is moved or saved."""

    def __init__(self, step: str, answer: str) -> None:
        self.step = step
        self.answer = answer
        super().__init__(f"calibration aborted by the operator at step {step!r} (answer {answer!r})")


class CalibrationIncomplete(CalibrationRoutineError):
    """The calibration file cannot be assembled yet: parts are missing or were fitted from other parts.

    Attributes: missing (the parts to (re)do, with the command that does each).
    """

    def __init__(self, missing: list[str]) -> None:
        self.missing = list(missing)
        super().__init__("calibration incomplete; still to do: " + "; ".join(self.missing))
