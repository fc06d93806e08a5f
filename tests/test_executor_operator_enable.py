"""The loop reads the operator's enable as exactly True / False, anything else as "unknown" (no re-arm)."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from runtime.executor.streaming_loop import read_operator_enable
from safety import CauteryInterlock


def test_bools_pass_through() -> None:
    assert read_operator_enable(lambda: True) is True
    assert read_operator_enable(lambda: False) is False


def test_a_raising_callback_is_unknown_not_a_release() -> None:
    def boom() -> bool:
        raise RuntimeError("pedal driver gone")

    assert read_operator_enable(boom) is None


@given(st.one_of(st.none(), st.integers(), st.floats(allow_nan=True), st.text(max_size=5), st.lists(st.booleans())))
def test_property_anything_but_a_bool_is_unknown(v: object) -> None:
    assert read_operator_enable(lambda: v) is None


def test_a_glitch_after_a_cut_cannot_re_arm_energy_through_the_loops_reading() -> None:
    """Held → energy cut (here by leaving the target) → a glitching enable → held again: still no energy; only a
    real release (False) and a new press re-arm it."""
    il = CauteryInterlock(0.01)
    il.set_operator_enable(read_operator_enable(lambda: True), 0.0)
    assert il.evaluate(0.0, True, 0.001, False, True).allowed
    assert not il.evaluate(0.001, True, 0.05, False, True).allowed  # energy cut: too far from the target
    for glitch in (lambda: None, lambda: 1, lambda: (_ for _ in ()).throw(OSError("usb"))):
        il.set_operator_enable(read_operator_enable(glitch), 0.002)
    il.set_operator_enable(read_operator_enable(lambda: True), 0.003)
    assert not il.evaluate(0.003, True, 0.001, False, True).allowed, "a glitch re-armed the cautery"
    il.set_operator_enable(read_operator_enable(lambda: False), 0.004)
    il.set_operator_enable(read_operator_enable(lambda: True), 0.005)
    assert il.evaluate(0.005, True, 0.001, False, True).allowed
