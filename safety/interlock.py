"""The cautery interlock: energy only during the cut, near the target, with the operator's enable held,
no e-stop, and the supervisor healthy. Every condition must hold; anything unclear denies.

:func:`cautery_allowed` is the pure rule. :class:`CauteryInterlock` adds two stateful safeguards: the
operator's enable is a dead-man signal that expires if not refreshed, and once energy has been cut by a
denial the operator must release the enable and press it again before energy is allowed again.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from enum import Enum

import numpy as np

from safety.errors import SafetyError
from safety.numeric import as_float, require_number

__all__ = ["InterlockReason", "Decision", "cautery_allowed", "CauteryInterlock"]


class InterlockReason(str, Enum):
    """Why energy is denied."""

    NOT_CUT_PHASE = "not_cut_phase"
    """The trial is not in its cut phase."""
    TOO_FAR = "too_far"
    """The tip is farther from the target than allowed."""
    DISTANCE_UNKNOWN = "distance_unknown"
    """The tip-to-target distance or its limit is NaN, infinite or negative."""
    ENABLE_NOT_HELD = "enable_not_held"
    """The operator's enable is not held."""
    ENABLE_STALE = "enable_stale"
    """The operator's enable was not refreshed within its timeout."""
    REARM_REQUIRED = "rearm_required"
    """Energy was cut; the operator must release and press the enable again."""
    ESTOP = "estop"
    """The e-stop is triggered (or its state is unknown)."""
    SUPERVISOR_FAULT = "supervisor_fault"
    """The setpoint supervisor is not in RUNNING with the last setpoint accepted."""


def _is_true(x: object) -> bool:
    """Strictly True: a bool or numpy bool that is true. Anything else (None, 1, "yes") is not."""
    return isinstance(x, (bool, np.bool_)) and bool(x)


def _is_false(x: object) -> bool:
    """Strictly False: a bool or numpy bool that is false."""
    return isinstance(x, (bool, np.bool_)) and not bool(x)


@dataclass(frozen=True)
class Decision:
    """The interlock's answer.

    Attributes:
        allowed: True only when ``reasons`` is empty.
        reasons: every reason energy is denied (empty when allowed).
        tip_to_target: the distance the decision was made on [m].
        max_distance: the limit it was compared with [m].
    """

    allowed: bool
    reasons: tuple[InterlockReason, ...]
    tip_to_target: float = math.nan
    max_distance: float = math.nan

    def __post_init__(self) -> None:
        if self.allowed != (len(self.reasons) == 0):
            raise SafetyError(f"Decision: allowed={self.allowed} contradicts reasons {self.reasons}")

    def __str__(self) -> str:
        if self.allowed:
            return "cautery allowed"
        return "cautery denied: " + ", ".join(r.value for r in self.reasons)


def cautery_allowed(
    phase_is_cut: bool,
    tip_to_target: float,
    max_distance: float,
    operator_enable_held: bool,
    estop: bool,
    supervisor_ok: bool,
) -> Decision:
    """Energy allowed only when ALL hold (pure function).

    Args:
        phase_is_cut: the trial is in its cut phase (must be exactly True).
        tip_to_target: distance from the tool tip to the target point [m], finite and >= 0.
        max_distance: largest allowed distance [m], finite and > 0.
        operator_enable_held: the operator holds the enable (must be exactly True).
        estop: the e-stop is triggered (must be exactly False to allow).
        supervisor_ok: the supervisor is RUNNING and accepted the last setpoint (must be exactly True).
    """
    reasons: list[InterlockReason] = []
    if not _is_true(phase_is_cut):
        reasons.append(InterlockReason.NOT_CUT_PHASE)
    d = as_float(tip_to_target)  # anything that is not a real number is NaN: denied
    dmax = as_float(max_distance)
    if not (math.isfinite(d) and d >= 0.0 and math.isfinite(dmax) and dmax > 0.0):
        reasons.append(InterlockReason.DISTANCE_UNKNOWN)
    elif not d <= dmax:
        reasons.append(InterlockReason.TOO_FAR)
    if not _is_true(operator_enable_held):
        reasons.append(InterlockReason.ENABLE_NOT_HELD)
    if not _is_false(estop):
        reasons.append(InterlockReason.ESTOP)
    if not _is_true(supervisor_ok):
        reasons.append(InterlockReason.SUPERVISOR_FAULT)
    return Decision(not reasons, tuple(reasons), d, dmax)


class _Enable(Enum):
    """What the interlock knows about the operator's enable."""

    HELD = "held"
    """Pressed, with a valid time (fresh or not is decided at evaluation)."""
    RELEASED = "released"
    """Explicitly released (``held`` exactly False): the only input that re-arms."""
    UNKNOWN = "unknown"
    """Neither: a non-bool ``held`` or a pressed enable without a valid time. Not held, and not a release."""


class CauteryInterlock:
    """Stateful interlock: the pure rule plus a dead-man enable and re-arming after a cut-off.

    Args:
        max_distance: largest tip-to-target distance with energy on [m], finite and > 0.
        enable_timeout: the operator's enable counts as held only if refreshed within this time [s], > 0.

    Re-arming: once energy has been allowed, any denial that is not caused by an explicit release of the
    enable (``held`` exactly ``False``) requires a release and a new press before energy is allowed again.
    An unclear enable input (not a bool, or a press without a finite time) counts as *not held* and is *not*
    a release, so a glitching input can neither energise nor re-arm.

    Thread-safe: :meth:`set_operator_enable` may be called from the operator-input thread while
    :meth:`evaluate` runs in the control loop. No method raises for bad values.
    """

    def __init__(self, max_distance: float, enable_timeout: float = 0.2) -> None:
        self.max_distance = require_number("max_distance", max_distance, "m", low=0.0, low_open=True)
        self.enable_timeout = require_number("enable_timeout", enable_timeout, "s", low=0.0, low_open=True)
        self._lock = threading.Lock()
        self._enable = _Enable.RELEASED
        self._held_time = -math.inf
        self._needs_rearm = False
        self._last = Decision(False, (InterlockReason.ENABLE_NOT_HELD,))

    def set_operator_enable(self, held: bool | None, now: float) -> None:
        """Record the operator's enable state at monotonic time ``now`` [s] (call on every refresh).

        ``held`` exactly True with a finite ``now`` is a press; exactly False is a release (which clears the
        re-arm requirement); anything else (None, 1, NaN time, ...) is "unknown": not held, not a release.
        """
        t = as_float(now)
        with self._lock:
            if _is_true(held) and math.isfinite(t):
                self._enable = _Enable.HELD
                self._held_time = t
            elif _is_false(held):
                self._enable = _Enable.RELEASED
                self._needs_rearm = False
            else:
                self._enable = _Enable.UNKNOWN

    def evaluate(
        self, now: float, phase_is_cut: bool, tip_to_target: float, estop: bool, supervisor_ok: bool
    ) -> Decision:
        """The decision at monotonic time ``now`` [s]; see :func:`cautery_allowed` for the arguments.

        A ``now`` that is not a finite number denies (the enable cannot be judged fresh)."""
        t = as_float(now)
        with self._lock:
            held = self._enable is _Enable.HELD
            age = t - self._held_time
            fresh = held and (0.0 <= age <= self.enable_timeout)
            d = cautery_allowed(phase_is_cut, tip_to_target, self.max_distance, fresh, estop, supervisor_ok)
            extra: list[InterlockReason] = []
            if held and not fresh:
                extra.append(InterlockReason.ENABLE_STALE)
            if self._needs_rearm:
                extra.append(InterlockReason.REARM_REQUIRED)
            if extra:
                d = Decision(False, d.reasons + tuple(extra), d.tip_to_target, d.max_distance)
            if self._last.allowed and not d.allowed and self._enable is not _Enable.RELEASED:
                # Energy was cut without an explicit release: require a release before the next cut.
                self._needs_rearm = True
            self._last = d
            return d

    @property
    def allowed(self) -> bool:
        """The last decision's answer (False before the first evaluation)."""
        with self._lock:
            return self._last.allowed

    @property
    def last_decision(self) -> Decision:
        with self._lock:
            return self._last

    def deny(self) -> None:
        """Deny now; unless the enable is released, keep denying until the operator releases and presses it
        again."""
        with self._lock:
            self._needs_rearm = self._enable is not _Enable.RELEASED
            self._last = Decision(False, (InterlockReason.REARM_REQUIRED,))
