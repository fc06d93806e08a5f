"""The manifest's perception section and the runtime's perception settings are exact inverses."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from models.manifest import OutlierMethod, PerceptionSpec
from models.training.pipeline import perception_spec
from runtime.perception import PerceptionSettings
from runtime.perception.crop import CropBox
from runtime.perception.manifest_bridge import manifest_perception_from_settings, perception_settings_from_manifest
from runtime.perception.outliers import GridOutlierFilter, RadiusOutlierFilter, StatisticalOutlierFilter


@pytest.mark.parametrize(
    "outliers",
    [None, GridOutlierFilter(0.005, 4), StatisticalOutlierFilter(12, 1.5), RadiusOutlierFilter(0.006, 3)],
)
@pytest.mark.parametrize("voxel", [None, 0.003])
@pytest.mark.parametrize("grid", [None, 0.012])
def test_round_trip(outliers, voxel, grid) -> None:
    s = PerceptionSettings(
        crop=CropBox(min=(-0.1, -0.55, 0.028), max=(0.1, -0.3, 0.12)),
        depth_range=(0.08, 0.45),
        voxel_size=voxel,
        outliers=outliers,
        sampling_grid=grid,
        n_points=256,
        min_points=600,
    )
    spec = manifest_perception_from_settings(s)
    assert perception_settings_from_manifest(spec) == s
    assert PerceptionSpec.model_validate(spec.model_dump()) == spec


def test_a_training_run_records_exactly_the_runtime_defaults() -> None:
    """The manifest a training run writes gives back the settings its clouds were made with (the grid outlier
    filter once went into manifests as a radius filter, so deployed stacks filtered differently)."""
    spec, exact = perception_spec()
    assert perception_settings_from_manifest(spec) == PerceptionSettings()
    assert exact == PerceptionSettings().to_dict()
    assert spec.outlier.method is OutlierMethod.GRID and spec.sampling_grid == PerceptionSettings().sampling_grid


def test_a_manifest_without_a_sampling_grid_samples_the_filtered_points() -> None:
    """Stacks made before the sampling grid existed keep loading, and are run as they were trained."""
    d = manifest_perception_from_settings(PerceptionSettings(sampling_grid=None)).model_dump()
    del d["sampling_grid"]
    assert perception_settings_from_manifest(PerceptionSpec.model_validate(d)).sampling_grid is None


def test_a_sampling_grid_finer_than_the_voxel_grid_is_refused() -> None:
    d = manifest_perception_from_settings(PerceptionSettings()).model_dump()
    d["sampling_grid"] = 0.001
    with pytest.raises(ValidationError, match="sampling_grid 0.001 must be >= voxel_size 0.002"):
        PerceptionSpec.model_validate(d)
