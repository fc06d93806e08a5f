"""Outlier filters on a point cloud: grid neighbour count (default), statistical (k-NN), radius.

Every filter is a pure function of its input (the same cloud always keeps the same points).

- ``GridOutlierFilter``: cubes of ``cell_size`` fixed in the task frame; a point is kept when the 3×3×3 block
  of cells around its own holds at least ``min_neighbours`` other points. Integer counting on a grid: exact,
  ~1 ms for 20k points, which is what lets the runtime and the 10,000 training clouds afford it.
- ``StatisticalOutlierFilter``: the PCL / Open3D rule (``remove_statistical_outlier``): for each point the
  mean distance to its ``neighbours`` nearest other points; kept when that mean is at most
  ``mu + std_ratio·sigma`` over the cloud (``sigma`` with ddof = 1). ``scipy.spatial.cKDTree``; ~10–30 ms
  for 15k points here.
- ``RadiusOutlierFilter``: kept when at least ``min_neighbours`` other points lie within ``radius`` (cKDTree).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from runtime.perception._validate import as_float, as_int, check_keys
from runtime.perception.errors import InvalidPerceptionSettings, TooFewPoints
from runtime.perception.stage import PerceptionStage

__all__ = [
    "OutlierMethod",
    "GridOutlierFilter",
    "StatisticalOutlierFilter",
    "RadiusOutlierFilter",
    "OutlierFilter",
    "outlier_filter_from_dict",
    "outlier_filter_to_dict",
]

_MAX_NEIGHBOURS = 256


class OutlierMethod(str, Enum):
    """How outliers are removed (the ``method`` key of the settings dict)."""

    NONE = "none"
    GRID = "grid"
    STATISTICAL = "statistical"
    RADIUS = "radius"


_DENSE_CELLS = 1 << 22
"""Largest padded grid (cells) counted densely; larger ones use a sorted sparse count (same result)."""


@dataclass(frozen=True)
class GridOutlierFilter:
    """Drop points with few neighbours on a coarse grid fixed in the task frame.

    Cell (i, j, k) is the cube ``[i, i+1) × [j, j+1) × [k, k+1)`` times ``cell_size``. A point's neighbours
    are the other points in the 27 cells around and including its own (so they lie within 2·√3·cell_size).

    Attributes:
        cell_size: cube edge [m], in (0, 0.05].
        min_neighbours: other points required in the 3×3×3 block, in [1, 256].
    """

    cell_size: float = 0.004
    min_neighbours: int = 6

    def __post_init__(self) -> None:
        object.__setattr__(self, "cell_size", as_float("outliers.cell_size", self.cell_size, 0.0, 0.05, lo_open=True))
        as_int("outliers.min_neighbours", self.min_neighbours, 1, _MAX_NEIGHBOURS)

    @property
    def method(self) -> OutlierMethod:
        return OutlierMethod.GRID

    @property
    def min_input_points(self) -> int:
        """Fewest points for which any point can be kept."""
        return self.min_neighbours + 1

    def inlier_mask(self, points: npt.NDArray[np.floating], *, dense: bool | None = None) -> npt.NDArray[np.bool_]:
        """Which points to keep.

        Args:
            points: shape (N, 3) [m], finite.
            dense: force the dense (True, refused above 4M cells) or the sparse (False) count; None picks by
                grid size. Same result.
        Returns:
            shape (N,) bool, True where the 3×3×3 cell block holds >= ``min_neighbours`` other points.
        """
        n = int(points.shape[0])
        if n == 0:
            return np.zeros(0, dtype=bool)
        ijk = np.floor(np.asarray(points, dtype=np.float64).T / self.cell_size).astype(np.int64)  # (3, N)
        lo = ijk.min(axis=1) - 1
        dims = ijk.max(axis=1) - lo + 2  # one empty cell of padding on every side
        lin = ((ijk[0] - lo[0]) * dims[1] + (ijk[1] - lo[1])) * dims[2] + (ijk[2] - lo[2])
        cells = int(dims[0]) * int(dims[1]) * int(dims[2])
        if dense and cells > _DENSE_CELLS:
            raise InvalidPerceptionSettings(
                "dense", dense, f"False or None for a grid of {cells} > {_DENSE_CELLS} cells"
            )
        if dense if dense is not None else cells <= _DENSE_CELLS:
            c = np.bincount(lin, minlength=cells).astype(np.int32).reshape(tuple(int(d) for d in dims))
            c = c[:-2] + c[1:-1] + c[2:]
            c = c[:, :-2] + c[:, 1:-1] + c[:, 2:]
            c = c[:, :, :-2] + c[:, :, 1:-1] + c[:, :, 2:]
            block = c[ijk[0] - lo[0] - 1, ijk[1] - lo[1] - 1, ijk[2] - lo[2] - 1]
        else:
            uniq, inverse, counts = np.unique(lin, return_inverse=True, return_counts=True)
            total = np.zeros(uniq.size, dtype=np.int64)
            for dx in (-1, 0, 1):
                for dy in (-1, 0, 1):
                    for dz in (-1, 0, 1):
                        nb = uniq + (dx * int(dims[1]) + dy) * int(dims[2]) + dz
                        pos = np.minimum(np.searchsorted(uniq, nb), uniq.size - 1)
                        total += np.where(uniq[pos] == nb, counts[pos], 0)
            block = total[inverse.reshape(-1)]
        return np.asarray(block - 1 >= self.min_neighbours, dtype=bool)

    def to_dict(self) -> dict[str, object]:
        return {
            "method": self.method.value,
            "cell_size": self.cell_size,
            "min_neighbours": self.min_neighbours,
        }


@dataclass(frozen=True)
class StatisticalOutlierFilter:
    """Drop points whose mean distance to their k nearest neighbours is unusually large.

    Attributes:
        neighbours: k, the number of nearest other points averaged, in [1, 256].
        std_ratio: how many standard deviations above the cloud's mean a point's mean distance may lie,
            in (0, 100].
    """

    neighbours: int = 16
    std_ratio: float = 2.5

    def __post_init__(self) -> None:
        as_int("outliers.neighbours", self.neighbours, 1, _MAX_NEIGHBOURS)
        object.__setattr__(self, "std_ratio", as_float("outliers.std_ratio", self.std_ratio, 0.0, 100.0, lo_open=True))

    @property
    def method(self) -> OutlierMethod:
        return OutlierMethod.STATISTICAL

    @property
    def min_input_points(self) -> int:
        """Fewest points the filter can work on (k neighbours plus the point itself)."""
        return self.neighbours + 1

    def inlier_mask(self, points: npt.NDArray[np.floating]) -> npt.NDArray[np.bool_]:
        """Which points to keep.

        Args:
            points: shape (N, 3) [m], finite, N >= neighbours + 1.
        Returns:
            shape (N,) bool, True for inliers.
        Raises:
            TooFewPoints: N <= neighbours (stage OUTLIERS).
        """
        n = int(points.shape[0])
        if n < self.min_input_points:
            raise TooFewPoints(PerceptionStage.OUTLIERS, n, self.min_input_points)
        tree = cKDTree(np.asarray(points, dtype=np.float64))
        dist, _ = tree.query(tree.data, k=self.neighbours + 1, workers=1)
        # column 0 is a zero distance (the point itself, or an exact duplicate of it): drop one zero
        mean_d = dist[:, 1:].mean(axis=1)
        mu = float(mean_d.mean())
        sigma = float(mean_d.std(ddof=1)) if n > 1 else 0.0
        return np.asarray(mean_d <= mu + self.std_ratio * sigma, dtype=bool)

    def to_dict(self) -> dict[str, object]:
        return {"method": self.method.value, "neighbours": self.neighbours, "std_ratio": self.std_ratio}


@dataclass(frozen=True)
class RadiusOutlierFilter:
    """Drop points with fewer than ``min_neighbours`` other points within ``radius``.

    Attributes:
        radius: neighbourhood radius [m], in (0, 0.1].
        min_neighbours: other points required inside the radius, in [1, 256].
    """

    radius: float = 0.006
    min_neighbours: int = 4

    def __post_init__(self) -> None:
        object.__setattr__(self, "radius", as_float("outliers.radius", self.radius, 0.0, 0.1, lo_open=True))
        as_int("outliers.min_neighbours", self.min_neighbours, 1, _MAX_NEIGHBOURS)

    @property
    def method(self) -> OutlierMethod:
        return OutlierMethod.RADIUS

    @property
    def min_input_points(self) -> int:
        """Fewest points for which any point can be kept."""
        return self.min_neighbours + 1

    def inlier_mask(self, points: npt.NDArray[np.floating]) -> npt.NDArray[np.bool_]:
        """Which points to keep.

        Args:
            points: shape (N, 3) [m], finite.
        Returns:
            shape (N,) bool, True where at least ``min_neighbours`` other points lie within ``radius``
            (distance <= radius).
        """
        if points.shape[0] == 0:
            return np.zeros(0, dtype=bool)
        tree = cKDTree(np.asarray(points, dtype=np.float64))
        counts = tree.query_ball_point(tree.data, r=self.radius, return_length=True, workers=1)
        keep: npt.NDArray[np.bool_] = np.asarray(counts) - 1 >= self.min_neighbours
        return keep

    def to_dict(self) -> dict[str, object]:
        return {"method": self.method.value, "radius": self.radius, "min_neighbours": self.min_neighbours}


OutlierFilter = GridOutlierFilter | StatisticalOutlierFilter | RadiusOutlierFilter
"""Either outlier filter (``None`` in the settings means no outlier removal)."""


def outlier_filter_to_dict(f: OutlierFilter | None) -> dict[str, object]:
    """The settings dict of a filter; ``{"method": "none"}`` for no filter."""
    return {"method": OutlierMethod.NONE.value} if f is None else f.to_dict()


def outlier_filter_from_dict(d: Mapping[str, object]) -> OutlierFilter | None:
    """Inverse of ``outlier_filter_to_dict``; refuses unknown methods and missing or unknown keys."""
    if not isinstance(d, Mapping) or "method" not in d:
        raise InvalidPerceptionSettings("outliers", d, "a mapping with a 'method' key")
    methods = [m.value for m in OutlierMethod]
    try:
        method = OutlierMethod(d["method"])
    except (ValueError, TypeError):
        raise InvalidPerceptionSettings("outliers.method", d["method"], f"one of {methods}") from None
    if method is OutlierMethod.NONE:
        check_keys("outliers", d, ("method",))
        return None
    if method is OutlierMethod.GRID:
        m = check_keys("outliers", d, ("method", "cell_size", "min_neighbours"))
        return GridOutlierFilter(cell_size=m["cell_size"], min_neighbours=m["min_neighbours"])  # type: ignore[arg-type]
    if method is OutlierMethod.STATISTICAL:
        m = check_keys("outliers", d, ("method", "neighbours", "std_ratio"))
        return StatisticalOutlierFilter(neighbours=m["neighbours"], std_ratio=m["std_ratio"])  # type: ignore[arg-type]
    m = check_keys("outliers", d, ("method", "radius", "min_neighbours"))
    return RadiusOutlierFilter(radius=m["radius"], min_neighbours=m["min_neighbours"])  # type: ignore[arg-type]
