"""The executor keeps Python's cyclic GC out of a motion (runtime.executor.collector_pause)."""

from __future__ import annotations

import gc

import pytest

from runtime.executor import collector_paused, release_frozen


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


def _collections(generation: int) -> tuple[list[int], object]:
    seen: list[int] = []

    def cb(phase: str, info: dict[str, int]) -> None:
        if phase == "start" and info["generation"] == generation:
            seen.append(generation)

    gc.callbacks.append(cb)
    return seen, cb


def test_collect_false_runs_no_full_collection_and_still_freezes() -> None:
    seen, cb = _collections(2)
    try:
        junk = [[i] for i in range(1000)]
        with collector_paused(collect=False):
            assert not gc.isenabled()
            assert gc.get_freeze_count() >= len(junk)
        assert seen == []
        with collector_paused():  # the default collects: the callback sees it (the probe can fail)
            pass
        assert seen == [2]
    finally:
        gc.callbacks.remove(cb)


def test_unfreeze_false_also_freezes_what_the_motion_allocated() -> None:
    """The loop streams the hold after a motion: the first young collection after it must not traverse every
    container the motion allocated while the collector was off."""
    try:
        with collector_paused(unfreeze=False):
            before = gc.get_freeze_count()
            made = [[i] for i in range(20_000)]  # allocated with the collector off, still held
        assert gc.get_freeze_count() > before + 0.99 * len(made)
        tracked = {id(o) for o in gc.get_objects()}  # generations 0-2: frozen objects are not among them
        assert id(made) not in tracked and id(made[-1]) not in tracked
    finally:
        release_frozen()
    assert gc.get_freeze_count() == 0


def test_unfreeze_false_keeps_objects_frozen_until_released() -> None:
    junk = [[i] for i in range(1000)]
    try:
        with collector_paused(unfreeze=False):
            pass
        assert gc.isenabled()
        assert gc.get_freeze_count() >= len(junk)
    finally:
        release_frozen()
    assert gc.get_freeze_count() == 0
