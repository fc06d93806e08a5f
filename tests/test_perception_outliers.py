"""Outlier filters: the grid filter (dense == sparse, removes isolated points, keeps a surface), and the k-d
tree filters checked against Open3D's own ``remove_statistical_outlier`` / ``remove_radius_outlier``."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime.perception import (
    GridOutlierFilter,
    PerceptionStage,
    RadiusOutlierFilter,
    StatisticalOutlierFilter,
    TooFewPoints,
)

FAST = settings(max_examples=30, deadline=None)


def surface_with_outliers(seed: int, n_surface: int = 4000, n_out: int = 40) -> tuple[np.ndarray, ...]:
    """A noisy 20 cm x 20 cm sheet (z ~ 0.03) plus isolated points above it; and the outliers mask."""
    rng = np.random.default_rng(seed)
    xy = rng.random((n_surface, 2)) * 0.2 - [0.1, 0.55]
    z = 0.03 + 0.01 * np.sin(20 * xy[:, :1]) + rng.normal(0.0, 3e-4, (n_surface, 1))
    sheet = np.hstack([xy, z])
    out = rng.random((n_out, 3)) * [0.2, 0.2, 0.1] + [-0.1, -0.55, 0.045]
    pts = np.vstack([sheet, out]).astype(np.float32)
    is_out = np.r_[np.zeros(n_surface, bool), np.ones(n_out, bool)]
    return pts, is_out


def o3d_cloud(p: np.ndarray) -> o3d.geometry.PointCloud:
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p.astype(np.float64)))


def as_mask(indices: list[int], n: int) -> np.ndarray:
    m = np.zeros(n, dtype=bool)
    m[np.asarray(indices, dtype=np.int64)] = True
    return m


@FAST
@given(st.integers(0, 2**31 - 1), st.floats(2e-3, 0.02), st.integers(1, 30))
def test_grid_dense_and_sparse_counts_agree(seed: int, cell: float, k: int) -> None:
    pts, _ = surface_with_outliers(seed, 1500, 30)
    f = GridOutlierFilter(cell_size=cell, min_neighbours=k)
    assert np.array_equal(f.inlier_mask(pts, dense=True), f.inlier_mask(pts, dense=False))


@FAST
@given(st.integers(0, 2**31 - 1), st.floats(1e-3, 0.01), st.integers(1, 12))
def test_grid_count_matches_brute_force(seed: int, cell: float, k: int) -> None:
    pts, _ = surface_with_outliers(seed, 400, 10)
    ijk = np.floor(pts.astype(np.float64) / cell).astype(np.int64)
    cheb = np.abs(ijk[:, None, :] - ijk[None, :, :]).max(axis=2)
    others = (cheb <= 1).sum(axis=1) - 1
    assert np.array_equal(GridOutlierFilter(cell_size=cell, min_neighbours=k).inlier_mask(pts), others >= k)


def test_grid_removes_isolated_points_and_keeps_the_surface() -> None:
    pts, is_out = surface_with_outliers(5)
    keep = GridOutlierFilter().inlier_mask(pts)
    assert not keep[is_out].any()  # every isolated point goes
    assert keep[~is_out].mean() > 0.98  # the sheet stays (a few border points may go)
    assert np.array_equal(keep, GridOutlierFilter().inlier_mask(pts.copy()))


@pytest.mark.parametrize(("k", "ratio"), [(4, 0.5), (8, 1.0), (16, 2.0), (30, 3.0)])
def test_statistical_equals_open3d(k: int, ratio: float) -> None:
    """Open3D counts the point itself among ``nb_neighbors``: ours with k neighbours == Open3D's k + 1."""
    for seed in range(3):
        pts, _ = surface_with_outliers(seed, 3000, 50)
        _, idx = o3d_cloud(pts).remove_statistical_outlier(nb_neighbors=k + 1, std_ratio=ratio)
        mine = StatisticalOutlierFilter(neighbours=k, std_ratio=ratio).inlier_mask(pts)
        assert np.array_equal(mine, as_mask(idx, len(pts)))
        assert 0 < (~mine).sum() < len(pts) // 2


@pytest.mark.parametrize(("m", "radius"), [(1, 0.003), (3, 0.005), (6, 0.008)])
def test_radius_equals_open3d(m: int, radius: float) -> None:
    for seed in range(3):
        pts, is_out = surface_with_outliers(seed, 3000, 50)
        _, idx = o3d_cloud(pts).remove_radius_outlier(nb_points=m, radius=radius)
        mine = RadiusOutlierFilter(radius=radius, min_neighbours=m).inlier_mask(pts)
        assert np.array_equal(mine, as_mask(idx, len(pts)))
        assert not mine[is_out].all()


def test_statistical_refuses_fewer_points_than_neighbours() -> None:
    pts, _ = surface_with_outliers(0, 10, 0)
    with pytest.raises(TooFewPoints) as e:
        StatisticalOutlierFilter(neighbours=16).inlier_mask(pts)
    assert (e.value.stage, e.value.count, e.value.minimum) == (PerceptionStage.OUTLIERS, 10, 17)
