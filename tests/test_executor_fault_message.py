"""The operator's line for a loop fault (runtime.executor.streaming_loop.fault_message): the kind named once."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from runtime.executor.streaming_loop import FaultKind, fault_message
from safety import Violation, ViolationKind


def _v(kind: ViolationKind, message: str, index: int | None = None) -> Violation:
    return Violation(kind, 1.0, 0.0, index, message)


@pytest.mark.parametrize(
    ("kind", "violations", "expected"),
    [
        # an operator's abort: the loop's own e-stop-class violation restates the cause
        (FaultKind.ABORT, (_v(ViolationKind.ESTOP, "abort: operator abort (Ctrl-C)"),),
         "abort: operator abort (Ctrl-C)"),
        (FaultKind.ESTOP, (_v(ViolationKind.ESTOP, "e-stop from zenoh: cli: second operator"),),
         "estop: e-stop from zenoh: cli: second operator"),
        (FaultKind.DEADLINE, (_v(ViolationKind.DEADLINE, "11 consecutive control deadlines missed (allowed 10)"),),
         "deadline: 11 consecutive control deadlines missed (allowed 10)"),
        # a safety fault: each violation keeps its kind and index, which say what was violated
        (FaultKind.SAFETY, (_v(ViolationKind.WORKSPACE, "outside", 2), _v(ViolationKind.TOOL_SPEED, "fast")),
         "safety: workspace[2]: outside; tool_speed: fast"),
        # only the fault's own cause is shortened: an e-stop violation under another kind keeps its kind
        (FaultKind.SAFETY, (_v(ViolationKind.ESTOP, "e-stop from cli"),), "safety: estop: e-stop from cli"),
        (FaultKind.EXCEPTION, (_v(ViolationKind.INVALID_INPUT, "exception in the control cycle: ValueError: x"),),
         "exception: invalid_input: exception in the control cycle: ValueError: x"),
        (FaultKind.ESTOP, (), "estop"),
        # a violation without a message of its own reads as its value against its bound, the kind once
        (FaultKind.ESTOP, (Violation(ViolationKind.ESTOP, 1.0, 0.0),), "estop: value 1.0 vs bound 0.0"),
    ],
)
def test_the_message_names_the_kind_once_then_what_happened(
    kind: FaultKind, violations: tuple[Violation, ...], expected: str
) -> None:
    assert fault_message(kind, violations) == expected


_texts = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=30)


@given(
    st.sampled_from(FaultKind),
    st.lists(st.tuples(st.sampled_from(ViolationKind), _texts, st.one_of(st.none(), st.integers(0, 6))), max_size=4),
)
def test_every_violation_is_in_the_message_under_its_fault_kind(
    kind: FaultKind, items: list[tuple[ViolationKind, str, int | None]]
) -> None:
    violations = tuple(Violation(k, math.nan, math.nan, i, m) for k, m, i in items)
    text = fault_message(kind, violations)
    assert text == kind.value or text.startswith(f"{kind.value}: ")
    for v in violations:
        assert (v.message or str(v)) in text
