"""The executor keeps Python's cyclic GC out of a motion (runtime.executor.collector_pause)."""

from __future__ import annotations

import gc

import pytest

from runtime.executor import collector_paused


def test_collector_is_off_and_frozen_inside_and_restored_after() -> None:
    assert gc.isenabled()
    junk = [[i] for i in range(1000)]  # tracked objects alive across the freeze
    with collector_paused():
        assert not gc.isenabled()
        assert gc.get_freeze_count() >= len(junk)
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0


def test_collector_restored_when_the_motion_raises() -> None:
    with pytest.raises(RuntimeError, match="boom"):
        with collector_paused():
            raise RuntimeError("boom")
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0


def test_a_disabled_collector_stays_disabled() -> None:
    gc.disable()
    try:
        with collector_paused():
            assert not gc.isenabled()
        assert not gc.isenabled()
    finally:
        gc.enable()
