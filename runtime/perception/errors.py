"""Typed refusals of the perception pipeline (root: ``runtime.errors.CauteryRuntimeError``).

Every refusal carries the offending value, the bound it broke and, where it applies, the stage, so the
operator sees *which* check failed and *by how much* (issue 4: "a typed refusal that says which and how
many").
"""

from __future__ import annotations

from collections.abc import Sequence

from runtime.errors import CauteryRuntimeError
from runtime.perception.stage import PerceptionStage

__all__ = [
    "PerceptionError",
    "InvalidPerceptionSettings",
    "InvalidTransform",
    "UnsupportedDistortion",
    "NonFiniteInput",
    "EmptyCrop",
    "TooFewPoints",
]


class PerceptionError(CauteryRuntimeError):
    """Root of every error raised by ``runtime.perception``: no cloud, so no plan and no motion."""


class InvalidPerceptionSettings(PerceptionError):
    """A perception setting is outside what is allowed (names the field, the value and the bounds)."""

    def __init__(self, field: str, value: object, allowed: str) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"perception settings: {field} = {value!r} is invalid; allowed: {allowed}")


class InvalidTransform(PerceptionError):
    """``T_task_camera`` is not a 4×4 rigid transform (names the defect and the measured error)."""

    def __init__(self, name: str, defect: str, value: object, allowed: str) -> None:
        self.name = name
        self.defect = defect
        self.value = value
        self.allowed = allowed
        shown = f"{value:.3g}" if isinstance(value, float) else repr(value)
        super().__init__(f"{name} is not a rigid transform: {defect} = {shown}; allowed: {allowed}")


class UnsupportedDistortion(PerceptionError):
    """The intrinsics use a distortion model that deprojection does not implement."""

    def __init__(self, model: str, supported: Sequence[str]) -> None:
        self.model = model
        self.supported = tuple(supported)
        super().__init__(
            f"deprojection: distortion model {model!r} is not supported; supported: {', '.join(self.supported)}"
        )


class NonFiniteInput(PerceptionError):
    """An input array holds NaN or infinite values (names the array and how many of its entries)."""

    def __init__(self, array: str, count: int, total: int) -> None:
        self.array = array
        self.count = count
        self.total = total
        super().__init__(f"perception input {array!r} holds {count} non-finite value(s) out of {total}")


class EmptyCrop(PerceptionError):
    """No point of the frame lies inside the crop box (the tissue is missing, or the calibration is off)."""

    def __init__(
        self, valid_points: int, box_min: tuple[float, float, float], box_max: tuple[float, float, float]
    ) -> None:
        self.valid_points = valid_points
        self.box_min = box_min
        self.box_max = box_max
        super().__init__(
            f"crop box is empty: 0 of {valid_points} valid point(s) lie in the task-frame box "
            f"min {_fmt(box_min)} max {_fmt(box_max)} [m]"
        )


class TooFewPoints(PerceptionError):
    """Fewer points than required survive a stage (names the stage, the count and the minimum)."""

    def __init__(self, stage: PerceptionStage, count: int, minimum: int) -> None:
        self.stage = stage
        self.count = count
        self.minimum = minimum
        super().__init__(f"too few points after stage {stage.value!r}: {count} < minimum {minimum}")


def _fmt(v: tuple[float, float, float]) -> str:
    return "(" + ", ".join(f"{x:.4f}" for x in v) + ")"
