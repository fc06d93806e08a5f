"""Farthest-point sampling: exactness, determinism, coverage, order invariance, refusals."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from runtime.perception import NonFiniteInput, PerceptionStage, TooFewPoints, farthest_point_sampling

FAST = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def naive_fps(points: np.ndarray, n: int) -> np.ndarray:
    """The plain O(N·n) algorithm with the documented rule (no pruning), ties by input index."""
    p64 = points.astype(np.float64)
    centre = 0.5 * (p64.min(axis=0) + p64.max(axis=0))
    i = int(np.argmax(((p64 - centre) ** 2).sum(axis=1)))
    q = points.astype(np.float32)
    dist = np.full(len(q), np.inf, dtype=np.float32)
    out = []
    for _ in range(n):
        out.append(i)
        d = q - q[i]
        d = d * d
        dist = np.minimum(dist, (d[:, 0] + d[:, 1]) + d[:, 2])
        i = int(np.argmax(dist))
    return np.asarray(out)


def covering_radius(points: np.ndarray, sample: np.ndarray) -> float:
    """Largest distance from a point to its nearest sample [m]."""
    d, _ = cKDTree(sample.astype(np.float64)).query(points.astype(np.float64))
    return float(d.max())


def random_cloud(seed: int, n: int, scale: tuple[float, float, float]) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (rng.random((n, 3)) * np.asarray(scale) + [-0.1, -0.55, 0.03]).astype(np.float32)


cloud_params = st.tuples(
    st.integers(0, 2**31 - 1),
    st.integers(300, 3000),
    st.sampled_from([(0.2, 0.2, 0.05), (0.2, 0.002, 0.06), (1e-6, 0.2, 0.2), (0.05, 0.3, 0.0)]),
)


@FAST
@given(cloud_params, st.integers(1, 256))
def test_equals_plain_algorithm(params: tuple[int, int, tuple[float, float, float]], n: int) -> None:
    """The slab pruning is exact: same indices, same order as the unpruned algorithm."""
    pts = random_cloud(*params)
    got = farthest_point_sampling(pts, n)
    assert got.shape == (n,)
    assert np.array_equal(got, naive_fps(pts, n))


@FAST
@given(cloud_params, st.integers(0, 2**31 - 1))
def test_order_invariance(params: tuple[int, int, tuple[float, float, float]], perm_seed: int) -> None:
    """Permuting the input selects the same points in the same order (no exact ties in a random cloud)."""
    pts = random_cloud(*params)
    perm = np.random.default_rng(perm_seed).permutation(len(pts))
    a = pts[farthest_point_sampling(pts, 128)]
    b = pts[perm][farthest_point_sampling(pts[perm], 128)]
    assert np.array_equal(a, b)


@FAST
@given(st.integers(0, 2**31 - 1), st.sampled_from([np.float32, np.float64]))
def test_deterministic_and_distinct(seed: int, dtype: type) -> None:
    pts = random_cloud(seed, 2000, (0.2, 0.2, 0.05)).astype(dtype)
    a = farthest_point_sampling(pts, 256)
    b = farthest_point_sampling(pts.copy(), 256)
    assert a.dtype == np.intp
    assert np.array_equal(a, b)
    assert len(np.unique(a)) == 256
    assert np.array_equal(pts, random_cloud(seed, 2000, (0.2, 0.2, 0.05)).astype(dtype))  # input untouched


def test_start_is_farthest_from_bounding_box_centre() -> None:
    pts = random_cloud(3, 1000, (0.2, 0.2, 0.05))
    far = np.array([[0.5, 0.5, 0.5]], dtype=np.float32)
    pts = np.concatenate([pts[:500], far, pts[500:]])
    idx = farthest_point_sampling(pts, 2)
    assert idx[0] == 500
    # the second is the point farthest from it
    assert idx[1] == int(np.argmax(((pts.astype(np.float64) - far) ** 2).sum(axis=1)))


def test_coverage_beats_random_subsets_and_is_separated() -> None:
    """Coverage: the max nearest-sample distance is well below a random subset's; Gonzalez separation."""
    pts = random_cloud(7, 20000, (0.2, 0.2, 0.02))
    idx = farthest_point_sampling(pts, 256)
    sample = pts[idx].astype(np.float64)
    r_fps = covering_radius(pts, sample)
    rng = np.random.default_rng(0)
    r_random = [covering_radius(pts, pts[rng.choice(len(pts), 256, replace=False)]) for _ in range(5)]
    assert r_fps < 0.7 * min(r_random)
    # farthest-point samples are r-separated (r = final covering radius), which makes FPS a 2-approximation
    d, _ = cKDTree(sample).query(sample, k=2)
    assert d[:, 1].min() >= r_fps * (1 - 1e-5)
    # a 20 cm square with 256 samples: a hexagonal packing would give ~7.7 mm; FPS stays within 2x of that
    assert r_fps < 2 * 0.2 / np.sqrt(256 * 3 * np.sqrt(3) / 2)


def test_exactly_n_points_of_a_grid_with_ties() -> None:
    """A regular grid is full of exact ties: still exactly n distinct, deterministic samples."""
    g = np.stack(np.meshgrid(np.arange(40), np.arange(40), [0.0], indexing="ij"), axis=-1).reshape(-1, 3)
    pts = (g * 0.005).astype(np.float32)
    a = farthest_point_sampling(pts, 256)
    assert len(np.unique(a)) == 256
    assert np.array_equal(a, farthest_point_sampling(pts, 256))


def test_refuses_fewer_points_than_requested() -> None:
    pts = random_cloud(1, 100, (0.1, 0.1, 0.1))
    with pytest.raises(TooFewPoints) as e:
        farthest_point_sampling(pts, 256)
    assert (e.value.stage, e.value.count, e.value.minimum) == (PerceptionStage.SAMPLING, 100, 256)
    assert "100 < minimum 256" in str(e.value)


def test_refuses_to_duplicate_when_too_few_distinct_points() -> None:
    distinct = random_cloud(2, 10, (0.1, 0.1, 0.1))
    pts = np.repeat(distinct, 50, axis=0)  # 500 points, 10 distinct
    with pytest.raises(TooFewPoints) as e:
        farthest_point_sampling(pts, 11)
    assert (e.value.stage, e.value.count, e.value.minimum) == (PerceptionStage.SAMPLING, 10, 11)
    assert len(np.unique(pts[farthest_point_sampling(pts, 10)], axis=0)) == 10


def test_refuses_non_finite_points() -> None:
    pts = random_cloud(4, 1000, (0.1, 0.1, 0.1))
    pts[3, 1] = np.nan
    pts[9, 2] = np.inf
    with pytest.raises(NonFiniteInput) as e:
        farthest_point_sampling(pts, 10)
    assert (e.value.array, e.value.count) == ("points", 2)
