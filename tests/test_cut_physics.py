"""Cut physics: energised tip within the radius for the dwell time."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_mock.cut_physics import DEFAULT_CUT_DWELL, DEFAULT_CUT_RADIUS, CutTracker, DwellMode
from sim_mock.errors import SimError

A = np.array([0.5, -0.1, 0.03])
DT = 0.01  # 100 Hz, the mock ESU's rate


def run(
    tr: CutTracker, tips: list[np.ndarray] | np.ndarray, energised: list[bool] | bool, t0: float = 0.0
) -> float:
    """Feed samples at 100 Hz; the time of the cut or nan."""
    n = len(tips)
    on = [energised] * n if isinstance(energised, bool) else energised
    for i in range(n):
        st_ = tr.update(t0 + i * DT, tips[i], on[i])
        if st_.cut:
            return st_.cut_time
    return math.nan


def test_documented_defaults() -> None:
    assert DEFAULT_CUT_RADIUS == 0.003 and DEFAULT_CUT_DWELL == 1.0
    tr = CutTracker(A)
    assert (tr.radius, tr.dwell, tr.mode) == (0.003, 1.0, DwellMode.PER_BURST)


def test_dwell_at_the_attachment_cuts_after_the_dwell() -> None:
    tr = CutTracker(A)
    t_cut = run(tr, [A + [0.002, 0, 0]] * 200, True)
    assert t_cut == pytest.approx(1.0, abs=DT + 1e-9)
    assert tr.state.cut and tr.state.dwell >= 1.0


def test_outside_the_radius_or_without_energy_never_cuts() -> None:
    assert math.isnan(run(CutTracker(A), [A + [0.0031, 0, 0]] * 300, True))
    assert math.isnan(run(CutTracker(A), [A] * 300, False))


def test_switching_energy_off_resets_the_dwell() -> None:
    tr = CutTracker(A)
    on = ([True] * 80 + [False] * 5) * 3  # 0.8 s bursts
    assert math.isnan(run(tr, [A] * len(on), on))


def test_oscillation_cuts_per_burst_but_not_continuous() -> None:
    """±4 mm at 1 Hz about the attachment (the executor's cutting motion): inside ~54 % of the time."""
    t = np.arange(0, 3.0, DT)
    tips = A + np.outer(0.004 * np.sin(2 * np.pi * t), [1.0, 0.0, 0.0])
    t_cut = run(CutTracker(A), tips, True)
    assert 1.5 < t_cut < 2.6
    assert math.isnan(run(CutTracker(A, mode=DwellMode.CONTINUOUS), tips, True))


def test_gaps_do_not_count() -> None:
    tr = CutTracker(A, dwell=0.5, max_gap=0.1)
    for t in (0.0, 0.2, 0.4, 0.6, 0.8, 1.0):  # 0.2 s gaps: a stalled stream proves nothing
        assert not tr.update(t, A, True).cut
    assert tr.state.dwell == 0.0


def test_cut_latches() -> None:
    tr = CutTracker(A, dwell=0.05)
    run(tr, [A] * 10, True)
    assert tr.state.cut
    assert tr.update(1.0, A + [0.1, 0, 0], False).cut


def test_validation() -> None:
    with pytest.raises(SimError, match="radius"):
        CutTracker(A, radius=0.0)
    with pytest.raises(SimError, match="dwell"):
        CutTracker(A, dwell=-1.0)
    with pytest.raises(SimError, match="attachment"):
        CutTracker([0.0, math.nan, 0.0])
    with pytest.raises(SimError, match="valid"):
        CutTracker(A, mode="sometimes")  # type: ignore[arg-type]
    tr = CutTracker(A)
    tr.update(1.0, A, True)
    with pytest.raises(SimError, match="backwards"):
        tr.update(0.5, A, True)
    with pytest.raises(SimError, match="tip"):
        tr.update(2.0, [0.0, 0.0], True)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(0.0, 0.05), st.floats(-0.006, 0.006), st.booleans()), min_size=1, max_size=150
    ),
    st.sampled_from(list(DwellMode)),
)
def test_dwell_never_exceeds_energised_time_inside(
    samples: list[tuple[float, float, bool]], mode: DwellMode
) -> None:
    tr = CutTracker(A, radius=0.003, dwell=0.5, mode=mode)
    t = 0.0
    inside_time = 0.0
    prev_inside = False
    was_cut = False
    for dt, dx, on in samples:
        t += dt
        tip = A + [dx, 0.0, 0.0]
        s = tr.update(t, tip, on)
        inside = on and float(np.linalg.norm(tip - A)) <= 0.003
        if inside and prev_inside and dt <= tr.max_gap:
            inside_time += dt
        prev_inside = inside
        assert 0.0 <= s.dwell <= inside_time + 1e-12
        assert s.inside == inside
        assert s.cut or not was_cut  # monotone
        was_cut = s.cut
        if s.cut and not math.isnan(s.cut_time):
            assert s.cut_time <= t


def test_burst_summary_says_what_a_burst_had() -> None:
    """Each energised burst is summarised (samples, energised time, time counted, closest approach, longest
    gap); a new burst starts the summary afresh; energy off leaves the latest burst readable."""
    tr = CutTracker(A, radius=0.003, dwell=1.0, max_gap=0.1)
    assert tr.burst.samples == 0 and math.isnan(tr.burst.min_distance)
    t = 0.0
    for i in range(21):  # 0.2 s energised, within 2 mm for the first 0.1 s, then 4 mm (outside)
        off = 0.002 if i <= 10 else 0.004
        tr.update(t + i * DT, A + [off, 0, 0], True)
    t = 20 * DT
    tr.update(t + 0.25, A + [0.0015, 0, 0], True)  # a 0.25 s gap: longer than max_gap, counts nothing
    t += 0.25
    b = tr.burst
    assert b.samples == 22
    assert b.energised_time == pytest.approx(0.45)
    assert b.inside_time == pytest.approx(0.10)  # samples 0..10 inside: 10 intervals
    assert b.min_distance == pytest.approx(0.0015)
    assert b.longest_gap == pytest.approx(0.25)
    text = b.describe(tr.radius, tr.dwell, tr.max_gap)
    assert "within 3.0 mm for 0.100 s (a cut needs 1.000 s)" in text and "closest 1.50 mm" in text
    assert "longest sample gap 0.250 s" in text
    tr.update(t + 0.01, A, False)  # energy off: the summary stays
    assert tr.burst == b
    tr.update(t + 0.02, A + [0.001, 0, 0], True)  # a new burst
    tr.update(t + 0.03, A + [0.001, 0, 0], True)
    assert tr.burst.samples == 2 and tr.burst.inside_time == pytest.approx(0.01)
    assert tr.burst.min_distance == pytest.approx(0.001) and tr.burst.longest_gap == pytest.approx(0.01)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(0.0, 0.2), st.floats(-0.01, 0.01), st.booleans()),
        min_size=1,
        max_size=60,
    ),
    st.sampled_from(list(DwellMode)),
)
def test_burst_time_counted_never_exceeds_the_energised_time(
    samples: list[tuple[float, float, bool]], mode: DwellMode
) -> None:
    """Property: within a burst, the time counted is at most the energised time, the closest distance is
    the least energised distance, and (PER_BURST) the dwell equals the time counted; CONTINUOUS: at most."""
    tr = CutTracker(A, radius=0.003, dwell=60.0, mode=mode)
    t = 0.0
    burst_d: list[float] = []
    was_on = False
    for dt, dx, on in samples:
        t += dt
        s = tr.update(t, A + [dx, 0, 0], on)
        if on:
            burst_d = [abs(dx)] if not was_on else burst_d + [abs(dx)]
            b = tr.burst
            assert b.samples == len(burst_d)
            assert 0.0 <= b.inside_time <= b.energised_time + 1e-12
            assert b.min_distance == pytest.approx(min(burst_d))
            if mode is DwellMode.PER_BURST:
                assert s.dwell == pytest.approx(b.inside_time)
            else:
                assert s.dwell <= b.inside_time + 1e-12
        was_on = on


def test_end_burst_resets_the_dwell_and_starts_the_next_burst_afresh() -> None:
    tr = CutTracker(A, radius=0.003, dwell=0.5)
    assert tr.end_burst() is None  # none open
    for i in range(31):
        tr.update(i * DT, A, True)
    ended = tr.end_burst()
    assert ended is not None and ended.inside_time == pytest.approx(0.3)
    assert tr.state.dwell == 0.0 and tr.end_burst() is None  # ended once
    for i in range(31, 62):  # energised again with no unenergised sample in between
        s = tr.update(i * DT, A, True)
    assert not s.cut and s.dwell == pytest.approx(0.3) and tr.burst.samples == 31
