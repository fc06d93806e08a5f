"""Voxel-grid pre-downsample: one point, the centroid, per occupied voxel of a grid fixed in the task frame."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from runtime.perception.errors import InvalidPerceptionSettings

__all__ = ["voxel_downsample", "voxel_downsample_columns", "voxel_indices"]

_DENSE_CELLS = 1 << 22
"""Largest bounding grid (cells) handled with a dense lookup table; larger ones go through ``np.unique``."""


def voxel_indices(
    cols: npt.NDArray[np.floating], voxel_size: float, origin: tuple[float, float, float]
) -> npt.NDArray[np.int64]:
    """Integer voxel coordinates ``floor((p - origin) / voxel_size)``, float64 arithmetic.

    Args:
        cols: coordinates as rows x, y, z, shape (3, N) [m].
        voxel_size: cube edge [m], > 0.
        origin: a corner of the grid, shape (3,) [m].
    Returns:
        shape (3, N) int64.
    """
    o = np.asarray(origin, dtype=np.float64).reshape(3, 1)
    return np.floor((np.asarray(cols, dtype=np.float64) - o) / voxel_size).astype(np.int64)


def voxel_downsample_columns(
    cols: npt.NDArray[np.floating],
    voxel_size: float,
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
    *,
    dense: bool | None = None,
) -> npt.NDArray[np.float32]:
    """``voxel_downsample`` on coordinates stored as rows: (3, N) in, (3, M) float32 out."""
    n = int(cols.shape[1])
    if n == 0:
        return np.zeros((3, 0), dtype=np.float32)
    ijk = voxel_indices(cols, voxel_size, origin)
    lo = ijk.min(axis=1)
    dims = ijk.max(axis=1) - lo + 1
    lin = ((ijk[0] - lo[0]) * dims[1] + (ijk[1] - lo[1])) * dims[2] + (ijk[2] - lo[2])
    cells = int(dims[0]) * int(dims[1]) * int(dims[2])
    if dense and cells > _DENSE_CELLS:
        raise InvalidPerceptionSettings("dense", dense, f"False or None for a grid of {cells} > {_DENSE_CELLS} cells")
    if dense if dense is not None else cells <= _DENSE_CELLS:
        occupied_mask = np.zeros(cells, dtype=bool)
        occupied_mask[lin] = True
        occupied = np.flatnonzero(occupied_mask)
        m = int(occupied.size)
        lut = np.empty(cells, dtype=np.int32)
        lut[occupied] = np.arange(m, dtype=np.int32)
        inverse = lut[lin]
    else:
        occupied, inverse = np.unique(lin, return_inverse=True)
        inverse = inverse.reshape(-1)
        m = int(occupied.size)
    counts = np.bincount(inverse, minlength=m)
    out = np.empty((3, m), dtype=np.float32)
    for a in range(3):
        out[a] = np.bincount(inverse, weights=cols[a], minlength=m) / counts
    return out


def voxel_downsample(
    points: npt.NDArray[np.floating],
    voxel_size: float,
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
    *,
    dense: bool | None = None,
) -> npt.NDArray[np.float32]:
    """Replace the points of each occupied voxel by their centroid.

    The grid is fixed in the frame of the points (the task frame; the pipeline puts ``origin`` at the crop
    box's lower corner): voxel (i, j, k) is the cube ``origin + [i, i+1) × [j, j+1) × [k, k+1)`` times
    ``voxel_size``. Output order is ascending (i, j, k), lexicographic; centroids are float64 sums taken in
    input order, divided by the count, rounded to float32, so the same input always gives bit-identical
    output.

    Args:
        points: shape (N, 3) [m], finite.
        voxel_size: cube edge [m], > 0.
        origin: a corner of the grid, shape (3,) [m].
        dense: force the dense lookup (True, refused above 4M cells) or the ``np.unique`` path (False); None
            picks by grid size. Both give bit-identical results.
    Returns:
        centroids, shape (M, 3) float32, M <= N (one per occupied voxel).
    """
    cols = np.ascontiguousarray(np.asarray(points).T)
    return np.ascontiguousarray(voxel_downsample_columns(cols, voxel_size, origin, dense=dense).T)
