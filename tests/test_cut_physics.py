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
