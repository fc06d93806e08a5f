"""The paper's convergence rule on constructed sequences."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from runtime.errors import CauteryRuntimeError
from runtime.planner.convergence import (
    ConvergenceSettings,
    ConvergenceStatus,
    find_convergence,
    running_mean_std_deltas,
)


def _reference_deltas(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Brute force: recompute mean/std of 0..t for every t with numpy."""
    m = np.array([P[: t + 1].mean(axis=0) for t in range(len(P))])
    s = np.array([P[: t + 1].std(axis=0) for t in range(len(P))])
    return np.linalg.norm(np.diff(m, axis=0), axis=1), np.linalg.norm(np.diff(s, axis=0), axis=1)


def test_converging_sequence_truncates_where_motion_settles() -> None:
    start = np.array([0.0, -0.3, 0.05])
    target = np.array([0.01, -0.40, 0.03])
    t = np.arange(31)[:, None]
    P = target + (start - target) * np.exp(-t / 3.0)  # exponential approach
    r = find_convergence(P)
    assert r.status is ConvergenceStatus.CONVERGED
    assert r.index is not None and 1 < r.index < 30
    np.testing.assert_allclose(r.end_point, P[r.index])
    assert np.linalg.norm(r.end_point - target) < 0.01
    # nothing before k satisfies both thresholds
    assert not np.any((r.mean_deltas[: r.index - 1] <= 0.005) & (r.std_deltas[: r.index - 1] <= 0.001))


def test_never_converging_sequence_has_no_plan() -> None:
    # steady motion of 2 cm per step: the running mean moves by 1 cm per step, forever
    t = np.arange(31)[:, None]
    P = np.array([0.0, -0.3, 0.05]) + t * np.array([0.02, 0.0, 0.0])
    r = find_convergence(P)
    assert r.status is ConvergenceStatus.NOT_CONVERGED
    assert r.index is None and r.end_point is None and not r.converged


def test_converging_at_step_1() -> None:
    P = np.tile([0.0, -0.4, 0.03], (31, 1))
    P[1:] += 1e-4
    r = find_convergence(P)
    assert r.index == 1


def test_thresholds_matter() -> None:
    t = np.arange(31)[:, None]
    P = np.array([0.0, -0.4, 0.03]) + np.array([0.05, 0.0, 0.0]) * np.exp(-t / 4.0)
    loose = find_convergence(P, ConvergenceSettings(0.05, 0.05))
    strict = find_convergence(P, ConvergenceSettings(0.0005, 0.0001))
    assert loose.index is not None
    assert strict.index is None or strict.index > loose.index


@pytest.mark.parametrize("bad", [np.zeros((1, 3)), np.zeros((5, 2)), np.full((4, 3), np.nan)])
def test_bad_input_refused(bad: np.ndarray) -> None:
    with pytest.raises(CauteryRuntimeError):
        find_convergence(bad)


@pytest.mark.parametrize("v", [0.0, -1.0, float("nan"), 2.0])
def test_bad_settings_refused(v: float) -> None:
    with pytest.raises(CauteryRuntimeError, match="threshold"):
        ConvergenceSettings(mean_threshold=v)


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(2, 40), st.just(3)), elements=st.floats(-0.5, 0.5)))
def test_running_deltas_match_brute_force(P: np.ndarray) -> None:  # the paper rule alone
    dm, ds = running_mean_std_deltas(P)
    rm, rs = _reference_deltas(P)
    np.testing.assert_allclose(dm, rm, atol=1e-9)
    np.testing.assert_allclose(ds, rs, atol=1e-6)
    r = find_convergence(P, ConvergenceSettings(max_step=None))
    if r.converged:
        k = r.index
        assert dm[k - 1] <= 0.005 and ds[k - 1] <= 0.001
        assert not np.any((dm[: k - 1] <= 0.005) & (ds[: k - 1] <= 0.001))
    else:
        assert not np.any((dm <= 0.005) & (ds <= 0.001))


def test_settle_guard_refuses_a_bounded_oscillation_the_paper_rule_accepts() -> None:
    """Corner-to-corner jumps in the paper's box: the paper's rule alone 'converges', the guard does not."""
    lo, hi = np.array([-0.1, -0.45, 0.03]), np.array([0.1, -0.35, 0.1])
    P = np.array([[0.0, -0.3, 0.05]] + [lo if t % 2 else hi for t in range(1, 31)])
    paper = find_convergence(P, ConvergenceSettings(max_step=None))
    assert paper.converged  # the paper's rule is fooled by the 1/t shrinking of the running mean
    assert not find_convergence(P).converged


def test_settle_guard_needs_the_last_two_steps_small() -> None:
    t = np.arange(31)[:, None]
    P = np.array([0.0, -0.4, 0.03]) + np.array([0.05, 0.0, 0.0]) * np.exp(-t / 3.0)
    r = find_convergence(P)
    assert r.converged
    steps = np.linalg.norm(np.diff(P, axis=0), axis=1)
    assert steps[r.index - 1] <= 0.015 and steps[r.index - 2] <= 0.015
    with pytest.raises(CauteryRuntimeError, match="settle_steps"):
        ConvergenceSettings(settle_steps=0)
    with pytest.raises(CauteryRuntimeError, match="max_step"):
        ConvergenceSettings(max_step=-1.0)
