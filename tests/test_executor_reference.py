"""Cartesian reference (Ruckig, online, 3 DoF): waypoints reached, norm limits held, slow group, checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import ruckig
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from runtime.cell_config import load_cell_config
from runtime.executor import (
    CartesianReference,
    ExecutorError,
    ReferenceLimits,
    TargetKind,
    cartesian_reference,
    transform_points,
)

CONTROL = load_cell_config("sim").control
LIMITS = ReferenceLimits.from_control(CONTROL)
START_BASE = np.array([0.5, 0.0, 0.05])  # sim home tip
BOX_LO = np.array([-0.1, -0.45, 0.03])
BOX_HI = np.array([0.1, -0.35, 0.1])


def _t_base_task() -> np.ndarray:
    """Nominal sim calibration: Rz(+90°), translation (0.2, 0, 0)."""
    T = np.eye(4)
    T[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    T[0, 3] = 0.2
    return T


T_BT = _t_base_task()


def _run(ref: CartesianReference, max_time: float = 60.0) -> dict[str, np.ndarray]:
    """Step until finished; return sampled p, v, a (N, 3), the speed limit in force and the target kind."""
    n_max = int(max_time / ref.dt)
    P, V, A, lim, kinds = [], [], [], [], []
    for _ in range(n_max):
        tgt = ref.target
        sp = ref.step()
        P.append(sp.p)
        V.append(sp.v)
        A.append(sp.a)
        lim.append(tgt.speed)
        kinds.append(tgt.kind)
        if sp.finished:
            break
    else:
        raise AssertionError(f"reference did not finish within {max_time} s")
    return {
        "p": np.array(P),
        "v": np.array(V),
        "a": np.array(A),
        "limit": np.array(lim),
        "kind": np.array(kinds, dtype=object),
    }


def _check_norm_limits(ref: CartesianReference, out: dict[str, np.ndarray], lim: ReferenceLimits) -> None:
    """Speed, acceleration, jerk norms within the tool limits: returned values and finite differences."""
    dt = ref.dt
    tol = 1 + 1e-6
    P = np.vstack([ref.start, out["p"]])
    V = np.vstack([np.zeros(3), out["v"]])
    A = np.vstack([np.zeros(3), out["a"]])
    assert np.all(np.isfinite(P)) and np.all(np.isfinite(V)) and np.all(np.isfinite(A))
    speed_fd = np.linalg.norm(np.diff(P, axis=0), axis=1) / dt
    acc_fd = np.linalg.norm(np.diff(V, axis=0), axis=1) / dt
    jerk_fd = np.linalg.norm(np.diff(A, axis=0), axis=1) / dt
    assert np.linalg.norm(V, axis=1).max() <= lim.tool_speed * tol
    assert speed_fd.max() <= lim.tool_speed * tol
    assert np.linalg.norm(A, axis=1).max() <= lim.tool_acceleration * tol
    assert acc_fd.max() <= lim.tool_acceleration * tol
    assert jerk_fd.max() <= lim.tool_jerk * tol
    # The slow limit applies to every sample produced while heading for a slow target.
    speeds = np.linalg.norm(out["v"], axis=1)
    assert np.all(speeds <= out["limit"] * tol)
    assert np.all(speed_fd <= out["limit"] * tol)


def test_passes_each_waypoint_and_reaches_the_last_exactly() -> None:
    wp = np.array([[0.0, -0.35, 0.09], [0.08, -0.38, 0.07], [-0.05, -0.44, 0.06], [0.02, -0.40, 0.035]])
    ref = CartesianReference(START_BASE, wp, T_BT, LIMITS, dt=0.005)
    out = _run(ref)
    wb = transform_points(T_BT, wp)
    for i, w in enumerate(wb[:-1]):
        d = np.linalg.norm(out["p"] - w, axis=1).min()
        assert d <= LIMITS.blend_radius + 1e-9, f"waypoint {i} missed by {d * 1e3:.3f} mm"
    np.testing.assert_allclose(out["p"][-1], wb[-1], atol=1e-12)
    np.testing.assert_allclose(out["v"][-1], 0.0, atol=1e-12)
    np.testing.assert_allclose(out["a"][-1], 0.0, atol=1e-12)
    np.testing.assert_allclose(ref.final_position, wb[-1], atol=1e-12)
    assert ref.finished
    # Intermediate waypoints are passed without stopping: the speed near them stays well above zero.
    for w in wb[:2]:
        k = int(np.argmin(np.linalg.norm(out["p"] - w, axis=1)))
        assert np.linalg.norm(out["v"][k]) > 0.2 * LIMITS.tool_speed / math.sqrt(3)
    _check_norm_limits(ref, out, LIMITS)
    # After finishing the reference holds the final point.
    again = ref.step()
    assert again.finished and np.array_equal(again.p, out["p"][-1])


def test_target_index_counts_up_through_the_waypoints() -> None:
    wp = np.array([[0.05, -0.35, 0.09], [0.08, -0.40, 0.07], [0.0, -0.42, 0.04]])
    ref = CartesianReference(START_BASE, wp, T_BT, LIMITS, dt=0.005)
    idx = []
    while True:
        sp = ref.step()
        idx.append(sp.target_index)
        if sp.finished:
            break
    assert idx[0] == 0 and idx[-1] == 2
    assert np.all(np.diff(idx) >= 0)
    assert set(idx) == {0, 1, 2}


def test_slow_group_comes_to_rest_at_its_boundary_then_moves_slowly() -> None:
    final = np.array([0.02, -0.42, 0.035])
    wp = np.array([[0.0, -0.38, 0.09], final + [0.01, 0.005, 0.02], final + [0.005, 0.0, 0.008], final])
    lim = LIMITS
    ref = CartesianReference(START_BASE, wp, T_BT, lim, dt=0.005)
    stops = [t for t in ref.targets if t.kind is TargetKind.STOP]
    assert len(stops) == 1
    fb = transform_points(T_BT, final)
    assert np.linalg.norm(stops[0].position - fb) == pytest.approx(lim.near_tissue_radius, abs=1e-9)
    slow = [t for t in ref.targets if t.speed == lim.tool_speed_near_tissue]
    assert len(slow) == 3  # the two waypoints inside the sphere and the final one
    out = _run(ref)
    # At rest exactly at the boundary point.
    at_stop = np.linalg.norm(out["p"] - stops[0].position, axis=1) < 1e-12
    assert at_stop.any()
    assert np.all(np.linalg.norm(out["v"][at_stop], axis=1) < 1e-12)
    # Everything after it obeys the near-tissue speed.
    k = int(np.flatnonzero(at_stop)[0])
    assert np.linalg.norm(out["v"][k:], axis=1).max() <= lim.tool_speed_near_tissue * (1 + 1e-6)
    assert np.linalg.norm(out["v"][:k], axis=1).max() > 2 * lim.tool_speed_near_tissue
    _check_norm_limits(ref, out, lim)


def test_start_inside_the_near_tissue_sphere_is_slow_throughout() -> None:
    start_task = np.array([0.0, -0.4, 0.05])
    final = start_task + [0.01, 0.0, -0.01]
    ref = CartesianReference(transform_points(T_BT, start_task), [final], T_BT, LIMITS, dt=0.005)
    assert [t.kind for t in ref.targets] == [TargetKind.FINAL]
    assert ref.targets[0].speed == LIMITS.tool_speed_near_tissue
    out = _run(ref)
    assert np.linalg.norm(out["v"], axis=1).max() <= LIMITS.tool_speed_near_tissue * (1 + 1e-6)


def test_a_path_that_loops_back_over_the_target_is_slow_wherever_it_is_near() -> None:
    """Start beside the target, pass 5 mm over it and away, then come back to it: the first pass is near the
    tissue too. Nowhere within the near-tissue radius may the tip move faster than the near-tissue speed."""
    final = np.array([0.0, -0.42, 0.035])
    start_task = final + [-0.06, 0.0, 0.005]
    wp = np.array([final + [0.0, 0.0, 0.005], final + [0.06, 0.0, 0.005], final])
    ref = CartesianReference(transform_points(T_BT, start_task), wp, T_BT, LIMITS, dt=0.005)
    out = _run(ref)
    near = np.linalg.norm(out["p"] - transform_points(T_BT, final), axis=1) < LIMITS.near_tissue_radius
    assert near[: len(near) // 2].any()  # the first pass is near it
    assert np.linalg.norm(out["v"][near], axis=1).max() <= LIMITS.tool_speed_near_tissue * (1 + 1e-6)
    _check_norm_limits(ref, out, LIMITS)


def test_close_waypoints_are_dropped_and_the_last_is_kept() -> None:
    wp = np.array(
        [
            [0.0, -0.3004, 0.05],  # 0.4 mm from the start: dropped
            [0.05, -0.35, 0.08],
            [0.0502, -0.3503, 0.0801],  # 0.37 mm from the previous: dropped
            [0.08, -0.40, 0.06],
            [0.0805, -0.4003, 0.0601],  # final, 0.6 mm from the previous: the previous is dropped
        ]
    )
    lim = ReferenceLimits(0.05, 0.01, 0.25, 2.0, near_tissue_radius=0.0)
    ref = CartesianReference(START_BASE, wp, T_BT, lim, dt=0.005)
    assert [t.source_index for t in ref.targets] == [1, 4]
    np.testing.assert_allclose(ref.targets[-1].position, transform_points(T_BT, wp[-1]))
    out = _run(ref)
    np.testing.assert_allclose(out["p"][-1], transform_points(T_BT, wp[-1]), atol=1e-12)


def _random_waypoints(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(BOX_LO, BOX_HI, size=(n, 3))


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_random_waypoint_sets_hold_the_limits(seed: int) -> None:
    rng = np.random.default_rng(seed)
    wp = _random_waypoints(rng, int(rng.integers(2, 9)))
    dt = [0.005, 0.001, 0.002, 0.01][seed]
    ref = CartesianReference(START_BASE, wp, T_BT, LIMITS, dt=dt)
    out = _run(ref)
    _check_norm_limits(ref, out, LIMITS)
    np.testing.assert_allclose(out["p"][-1], transform_points(T_BT, wp[-1]), atol=1e-12)
    # Observed (not guaranteed by Ruckig): blending never leaves the bounding box of start and waypoints.
    pts = np.vstack([ref.start, ref.waypoints_base])
    assert np.all(out["p"] >= pts.min(axis=0) - 1e-9) and np.all(out["p"] <= pts.max(axis=0) + 1e-9)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(1, 7),
    speed=st.floats(0.01, 0.25),
    acc=st.floats(0.05, 2.0),
    jerk=st.floats(0.5, 50.0),
    radius=st.floats(0.0, 0.05),
    blend=st.floats(0.0, 0.01),
)
# found by CI: a radius of ~1e-45 put the sphere-entry stop 5.6e-16 m from the final target; Ruckig raised
@example(
    seed=2**31 - 1,
    n=7,
    speed=0.042027991319247,
    acc=0.21281824317709602,
    jerk=21.41041554511508,
    radius=1.401298464324817e-45,
    blend=0.0005,
)
@example(seed=0, n=6, speed=0.010000000000000002, acc=1.0, jerk=1.0, radius=0.03125, blend=0.0)  # 124 s long
@example(seed=639, n=7, speed=0.01, acc=1.0, jerk=0.5, radius=0.0, blend=0.00390625)  # ends 7.6e-9 m off
def test_property_random_limits_and_waypoints(
    seed: int, n: int, speed: float, acc: float, jerk: float, radius: float, blend: float
) -> None:
    rng = np.random.default_rng(seed)
    lim = ReferenceLimits(speed, 0.3 * speed, acc, jerk, radius, blend_radius=blend)
    wp = _random_waypoints(rng, n)
    ref = CartesianReference(START_BASE, wp, T_BT, lim, dt=0.01)
    _check_target_shape(ref, lim)
    # the slowest limits make long motions (124 s for one case CI found): bound it by the plan's own estimate
    out = _run(ref, max_time=1.2 * ref.plan_duration() + 5.0)
    _check_norm_limits(ref, out, lim)
    # within the near-tissue sphere (less the blend radius, by which a blended path may leave the straight
    # segments the sphere test sees) the tip is never faster than the near-tissue speed
    near = np.linalg.norm(out["p"] - transform_points(T_BT, wp[-1]), axis=1) < radius - blend
    if near.any():
        assert np.linalg.norm(out["v"][near], axis=1).max() <= lim.tool_speed_near_tissue * (1 + 1e-6)
    # Ruckig ends within its own position precision, not exactly: 7.6e-9 m seen after a 90 s motion at the
    # lowest jerk (seed 639 below); the nominal limits of the tests above end within 1e-12 m
    np.testing.assert_allclose(out["p"][-1], transform_points(T_BT, wp[-1]), atol=1e-7)


def _check_target_shape(ref: CartesianReference, lim: ReferenceLimits) -> None:
    """No two consecutive targets (nor the start and the first) closer than the spacing floor; a slower
    segment is always entered from a STOP (from rest), never from a blend."""
    floor = max(lim.min_spacing, 1e-9)
    pts = [ref.start] + [t.position for t in ref.targets]
    if len(ref.targets) > 1:  # a lone final target may lie at the start (a move to where the tip is)
        gaps = [float(np.linalg.norm(b - a)) for a, b in zip(pts, pts[1:], strict=False)]
        assert all(g >= floor for g in gaps), (gaps, floor)
    for before, after in zip(ref.targets, ref.targets[1:], strict=False):
        if after.speed < before.speed:
            assert before.kind is TargetKind.STOP, (before, after)


@pytest.mark.parametrize("radius", [1.401298464324817e-45, 1e-12, 0.5e-3])
def test_a_near_zero_radius_or_an_entry_on_the_final_target_stops_at_the_waypoint_before(radius: float) -> None:
    """The sphere entry within min_spacing of the final target: no second target at (almost) the same point
    (Ruckig raised on such a segment); the waypoint before becomes the stop, the last segment runs slow."""
    lim = ReferenceLimits(0.05, 0.01, 0.5, 5.0, radius)
    wp = np.array([[0.0, -0.36, 0.06], [0.02, -0.40, 0.05]])
    ref = CartesianReference(START_BASE, wp, T_BT, lim, dt=0.001)
    assert [t.kind for t in ref.targets] == [TargetKind.STOP, TargetKind.FINAL]
    assert [t.speed for t in ref.targets] == [0.05, 0.01]
    _check_target_shape(ref, lim)
    out = _run(ref)
    np.testing.assert_allclose(out["p"][-1], transform_points(T_BT, wp[-1]), atol=1e-12)
    _check_norm_limits(ref, out, lim)


def test_waypoints_a_rounding_error_apart_are_one_even_with_min_spacing_zero() -> None:
    lim = ReferenceLimits(0.05, 0.01, 0.5, 5.0, 0.0, min_spacing=0.0)
    p = np.array([0.0, -0.40, 0.05])
    ref = CartesianReference(START_BASE, [p, p + 4e-16, p + 2e-3], T_BT, lim, dt=0.001)
    assert len(ref.targets) == 2
    _check_target_shape(ref, lim)
    _run(ref)


def test_an_exception_raised_by_ruckig_becomes_an_executor_error(monkeypatch: pytest.MonkeyPatch) -> None:
    class Raising(ruckig.Ruckig):  # type: ignore[misc]
        def update(self, inp: object, out: object) -> object:
            raise ruckig.RuckigError("[ruckig] error in step 2 in dof: 2")

    monkeypatch.setattr(cartesian_reference.ruckig, "Ruckig", Raising)
    ref = CartesianReference(START_BASE, [[0.0, -0.40, 0.05]], T_BT, LIMITS, dt=0.001)
    with pytest.raises(ExecutorError, match=r"ruckig raised heading for target 0 .*step 2") as info:
        ref.step()
    assert isinstance(info.value.__cause__, ruckig.RuckigError)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_advance_samples_exactly_what_step_samples_and_finishes_on_the_same_cycle(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    wp = _random_waypoints(rng, int(rng.integers(1, 6)))
    a = CartesianReference(START_BASE, wp, T_BT, LIMITS, dt=0.001)
    b = CartesianReference(START_BASE, wp, T_BT, LIMITS, dt=0.001)
    buffers: set[int] = set()
    cycles = 0
    while not a.finished:
        sp = a.step()
        p, v = b.advance()
        buffers.update((id(p), id(v)))
        assert p.tolist() == sp.p.tolist() and v.tolist() == sp.v.tolist()  # bit for bit
        assert b.finished == sp.finished == a.finished
        assert (b.target.kind, b.target.source_index) == (a.target.kind, a.target.source_index)
        cycles += 1
        assert cycles < 60_000
    assert b.finished and cycles > 10
    assert len(buffers) == 2  # the same two arrays every cycle: nothing allocated per cycle
    # finished: both keep returning the final sample; step() after advance() says finished
    p_end, v_end = b.advance()
    a_last = a.step()
    assert p_end.tolist() == a_last.p.tolist() and v_end.tolist() == a_last.v.tolist()
    assert float(np.abs(v_end).max()) < 1e-12  # at rest (Ruckig leaves rounding error: 8.7e-18 m/s seen)
    last = b.step()
    assert last.finished and last.p.tolist() == p_end.tolist() and b.step() is last
    assert (last.time, last.target_index) == (a_last.time, a_last.target_index)
    assert last.a.tolist() == a_last.a.tolist()
    np.testing.assert_allclose(p_end, transform_points(T_BT, wp[-1]), atol=1e-12)
    # and the other way round: a motion finished by step() gives its final sample to advance()
    p_after, v_after = a.advance()
    assert p_after.tolist() == a_last.p.tolist() and v_after.tolist() == a_last.v.tolist()


def test_a_ruckig_sample_that_is_not_finite_raises_an_executor_error(monkeypatch: pytest.MonkeyPatch) -> None:
    class NaNOutput(ruckig.OutputParameter):  # type: ignore[misc]
        @property
        def new_position(self) -> list[float]:
            return [math.nan, 0.0, 0.0]

    monkeypatch.setattr(cartesian_reference.ruckig, "OutputParameter", NaNOutput)
    for call in ("step", "advance"):
        ref = CartesianReference(START_BASE, [[0.0, -0.40, 0.05]], T_BT, LIMITS, dt=0.001)
        with pytest.raises(ExecutorError, match=r"not finite: p=\[nan"):
            getattr(ref, call)()


def test_plan_duration_estimates_the_executed_duration() -> None:
    rng = np.random.default_rng(7)
    for _ in range(3):
        wp = _random_waypoints(rng, 5)
        ref = CartesianReference(START_BASE, wp, T_BT, LIMITS, dt=0.005)
        est = ref.plan_duration()
        actual = _run(ref)["p"].shape[0] * ref.dt
        assert 0.6 * est <= actual <= 1.05 * est, (actual, est)


def test_task_waypoints_are_mapped_into_base() -> None:
    wp = np.array([[0.0, -0.40, 0.05]])
    ref = CartesianReference(START_BASE, wp, T_BT, LIMITS, dt=0.005)
    np.testing.assert_allclose(ref.final_position, [0.6, 0.0, 0.05], atol=1e-12)
    ident = CartesianReference(START_BASE, [[0.6, 0.0, 0.05]], np.eye(4), LIMITS, dt=0.005)
    np.testing.assert_allclose(ident.final_position, ref.final_position, atol=1e-12)


@pytest.mark.parametrize(
    ("waypoints", "fragment"),
    [
        ([[0.0, -0.4, 0.05], [0.0, math.nan, 0.05]], "waypoint 1"),
        ([[0.0, -0.4, 0.05], [0.0, -0.4, 0.05], [math.inf, 0.0, 0.0]], "waypoint 2"),
        ([[0.0, -0.4]], "shape (N, 3)"),
        (np.zeros((0, 3)), "N >= 1"),
        ([["a", "b", "c"]], "floats"),
    ],
)
def test_invalid_waypoints_are_refused(waypoints: object, fragment: str) -> None:
    with pytest.raises(ExecutorError, match=fragment.replace("(", r"\(").replace(")", r"\)")):
        CartesianReference(START_BASE, waypoints, T_BT, LIMITS, dt=0.005)  # type: ignore[arg-type]


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 10),
    bad=st.data(),
    value=st.sampled_from([math.nan, math.inf, -math.inf]),
)
def test_property_first_non_finite_waypoint_is_named(n: int, bad: st.DataObject, value: float) -> None:
    wp = np.tile([0.0, -0.4, 0.05], (n, 1))
    rows = bad.draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=n, unique=True))
    col = bad.draw(st.integers(0, 2))
    for r in rows:
        wp[r, col] = value
    with pytest.raises(ExecutorError, match=rf"waypoint {min(rows)} must be finite"):
        CartesianReference(START_BASE, wp, T_BT, LIMITS, dt=0.005)


def test_invalid_transform_start_period_and_limits_are_refused() -> None:
    bad_T = T_BT.copy()
    bad_T[0, 0] = 2.0
    with pytest.raises(ExecutorError, match="orthonormal"):
        CartesianReference(START_BASE, [[0, -0.4, 0.05]], bad_T, LIMITS, dt=0.005)
    with pytest.raises(ExecutorError, match="start"):
        CartesianReference([0.5, math.nan, 0.05], [[0, -0.4, 0.05]], T_BT, LIMITS, dt=0.005)
    with pytest.raises(ExecutorError, match="dt"):
        CartesianReference(START_BASE, [[0, -0.4, 0.05]], T_BT, LIMITS, dt=0.0)
    with pytest.raises(ExecutorError, match="tool_speed_near_tissue"):
        ReferenceLimits(0.05, 0.06, 0.25, 2.0, 0.03)
    with pytest.raises(ExecutorError, match="tool_jerk"):
        ReferenceLimits(0.05, 0.01, 0.25, math.nan, 0.03)
