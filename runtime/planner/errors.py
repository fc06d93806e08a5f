"""Errors of the planner (root: :class:`PlannerError`, itself a ``runtime.errors.CauteryRuntimeError``).

Bad input (a cloud of the wrong shape, NaN, a bad seed), bad settings and a failing model are exceptions:
there is no plan and nothing moves. A plan the gate refuses or that does not converge is NOT an exception but
a :class:`~runtime.planner.planner.PlanResult` with that status.
"""

from __future__ import annotations

from runtime.errors import CauteryRuntimeError

__all__ = [
    "PlannerError",
    "InvalidPlannerSettings",
    "InvalidPlannerInput",
    "PlannerModelError",
    "RewriteParityError",
]


class PlannerError(CauteryRuntimeError):
    """Root of every error raised by ``runtime.planner``: no plan, no motion."""


class InvalidPlannerSettings(PlannerError):
    """A planner setting is outside what is allowed (names the field, the value and what is allowed)."""

    def __init__(self, field: str, value: object, allowed: str) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"planner settings: {field} = {value!r} is invalid; allowed: {allowed}")


class InvalidPlannerInput(PlannerError):
    """An input of ``Planner.plan`` is wrong (names the input, what was found and what is expected)."""

    def __init__(self, name: str, found: str, expected: str) -> None:
        self.name = name
        self.found = found
        self.expected = expected
        super().__init__(f"planner input {name}: {found}; expected {expected}")


class PlannerModelError(PlannerError):
    """A network of the stack failed or produced a non-finite value (the model error is chained)."""

    def __init__(self, stage: str, detail: str) -> None:
        self.stage = stage
        self.detail = detail
        super().__init__(f"planner stage {stage!r}: {detail} (fail closed: no plan)")


class RewriteParityError(PlannerModelError):
    """A load-time rewritten graph does not compute what the verified graph computes: the planner refuses the
    stack (names the file, the probe batch, the output, the deviation found and the tolerance)."""

    def __init__(self, file: str, probe: int, output: str, deviation: float, tolerance: float) -> None:
        self.file = file
        self.probe = probe
        self.output = output
        self.deviation = deviation
        self.tolerance = tolerance
        super().__init__(
            "load",
            f"{file}: the rewritten graph's output {output!r} deviates from the verified graph's by "
            f"{deviation:.3g} on probe batch {probe}; allowed at most {tolerance:.3g} (relative above 1)",
        )
