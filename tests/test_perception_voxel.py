"""Voxel pre-downsample: centroids per occupied voxel, fixed grid, deterministic, dense == sparse path."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime.perception import voxel_downsample

FAST = settings(max_examples=30, deadline=None)

# (seed, points, spread in voxels, voxel size [m]); a spread of <= 20 voxels keeps the dense grid small
clouds = st.tuples(st.integers(0, 2**31 - 1), st.integers(1, 800), st.floats(0.1, 20.0), st.floats(5e-4, 0.02))


def cloud(seed: int, n: int, spread: float) -> np.ndarray:
    """``spread`` in voxels is scaled by the caller; points around (0, -0.45, 0.05) [m], float32."""
    rng = np.random.default_rng(seed)
    return (rng.normal(0.0, spread, (n, 3)) + [0.0, -0.45, 0.05]).astype(np.float32)


@FAST
@given(clouds)
def test_matches_a_reference_grouping(params: tuple[int, int, float, float]) -> None:
    seed, n, spread, v = params
    pts = cloud(seed, n, spread * v)
    origin = np.array([-0.12, -0.57, 0.027])
    groups: dict[tuple[int, ...], list[np.ndarray]] = defaultdict(list)
    for p in pts.astype(np.float64):
        groups[tuple(np.floor((p - origin) / v).astype(int))].append(p)
    keys = sorted(groups)
    ref = np.array([np.mean(groups[k], axis=0) for k in keys], dtype=np.float32)
    got = voxel_downsample(pts, v, (-0.12, -0.57, 0.027))
    assert got.shape == (len(keys), 3) and got.dtype == np.float32
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-7)


@FAST
@given(clouds)
def test_dense_and_sparse_paths_are_bit_identical(params: tuple[int, int, float, float]) -> None:
    seed, n, spread, v = params
    pts = cloud(seed, n, spread * v)
    a = voxel_downsample(pts, v, dense=True)
    b = voxel_downsample(pts, v, dense=False)
    assert np.array_equal(a, b)
    assert np.array_equal(a, voxel_downsample(pts.copy(), v))


@FAST
@given(clouds, st.integers(0, 2**31 - 1))
def test_input_order_changes_at_most_the_last_bits(params: tuple[int, int, float, float], perm: int) -> None:
    seed, n, spread, v = params
    pts = cloud(seed, n, spread * v)
    shuffled = pts[np.random.default_rng(perm).permutation(n)]
    np.testing.assert_allclose(voxel_downsample(shuffled, v), voxel_downsample(pts, v), rtol=0, atol=1e-7)


def test_grid_is_fixed_not_fitted_to_the_data() -> None:
    """A voxel's centroid does not depend on the other voxels' points."""
    v = 0.002
    a = np.array([[0.0011, 0.0011, 0.0011], [0.0013, 0.0013, 0.0013]], dtype=np.float32)
    b = np.vstack([a, [[0.0501, 0.0, 0.0]]]).astype(np.float32)
    assert len(voxel_downsample(a, v)) == 1 and len(voxel_downsample(b, v)) == 2
    assert np.array_equal(voxel_downsample(a, v)[0], voxel_downsample(b, v)[0])
    # a point just across a fixed boundary starts a new voxel
    c = np.vstack([a, [[0.0021, 0.0011, 0.0011]]]).astype(np.float32)
    assert len(voxel_downsample(c, v)) == 2
