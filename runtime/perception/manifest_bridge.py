"""Perception settings ⇄ a model manifest's ``perception`` section.

A stack's manifest records how its training clouds were processed (``models.manifest.PerceptionSpec``); the
runtime must process live clouds the same way. These two functions are exact inverses, so a stack trained
with ``PerceptionSettings`` ``s`` gives back ``s`` at run time.
"""

from __future__ import annotations

from models.manifest import OutlierMethod as ManifestOutlierMethod
from models.manifest import OutlierSpec, PerceptionSpec
from runtime.perception.crop import CropBox
from runtime.perception.outliers import GridOutlierFilter, RadiusOutlierFilter, StatisticalOutlierFilter
from runtime.perception.settings import PerceptionSettings

__all__ = ["perception_settings_from_manifest", "manifest_perception_from_settings"]


def perception_settings_from_manifest(spec: PerceptionSpec) -> PerceptionSettings:
    """The runtime's :class:`PerceptionSettings` for a manifest's perception section."""
    o = spec.outlier
    outliers: GridOutlierFilter | StatisticalOutlierFilter | RadiusOutlierFilter | None
    if o.method is ManifestOutlierMethod.NONE:
        outliers = None
    elif o.method is ManifestOutlierMethod.GRID:
        outliers = GridOutlierFilter(cell_size=o.cell_size, min_neighbours=o.min_neighbours)
    elif o.method is ManifestOutlierMethod.STATISTICAL:
        outliers = StatisticalOutlierFilter(neighbours=o.neighbours, std_ratio=o.std_ratio)
    else:
        outliers = RadiusOutlierFilter(radius=o.radius, min_neighbours=o.min_neighbours)
    return PerceptionSettings(
        crop=CropBox(min=spec.crop_min, max=spec.crop_max),
        depth_range=(spec.depth_min, spec.depth_max),
        voxel_size=spec.voxel_size,
        outliers=outliers,
        sampling_grid=spec.sampling_grid,
        n_points=spec.n_points,
        min_points=spec.min_points,
    )


def manifest_perception_from_settings(s: PerceptionSettings) -> PerceptionSpec:
    """The manifest's perception section recording ``s`` (inverse of :func:`perception_settings_from_manifest`)."""
    f = s.outliers
    if f is None:
        outlier = OutlierSpec(method=ManifestOutlierMethod.NONE)
    elif isinstance(f, GridOutlierFilter):
        outlier = OutlierSpec(method=ManifestOutlierMethod.GRID, cell_size=f.cell_size, min_neighbours=f.min_neighbours)
    elif isinstance(f, StatisticalOutlierFilter):
        outlier = OutlierSpec(method=ManifestOutlierMethod.STATISTICAL, neighbours=f.neighbours, std_ratio=f.std_ratio)
    else:
        outlier = OutlierSpec(method=ManifestOutlierMethod.RADIUS, radius=f.radius, min_neighbours=f.min_neighbours)
    return PerceptionSpec(
        crop_min=s.crop.min,  # three floats (CropBox validates them)
        crop_max=s.crop.max,
        depth_min=float(s.depth_range[0]),
        depth_max=float(s.depth_range[1]),
        voxel_size=None if s.voxel_size is None else float(s.voxel_size),
        outlier=outlier,
        sampling_grid=None if s.sampling_grid is None else float(s.sampling_grid),
        n_points=int(s.n_points),
        min_points=int(s.min_points),
    )
