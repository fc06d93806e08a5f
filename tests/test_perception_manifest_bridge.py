"""The manifest's perception section and the runtime's perception settings are exact inverses."""

from __future__ import annotations

import pytest

from models.manifest import PerceptionSpec
from runtime.perception import PerceptionSettings
from runtime.perception.crop import CropBox
from runtime.perception.manifest_bridge import manifest_perception_from_settings, perception_settings_from_manifest
from runtime.perception.outliers import GridOutlierFilter, RadiusOutlierFilter, StatisticalOutlierFilter


@pytest.mark.parametrize(
    "outliers",
    [None, GridOutlierFilter(0.005, 4), StatisticalOutlierFilter(12, 1.5), RadiusOutlierFilter(0.006, 3)],
)
@pytest.mark.parametrize("voxel", [None, 0.003])
def test_round_trip(outliers, voxel) -> None:
    s = PerceptionSettings(
        crop=CropBox(min=(-0.1, -0.55, 0.028), max=(0.1, -0.3, 0.12)),
        depth_range=(0.08, 0.45),
        voxel_size=voxel,
        outliers=outliers,
        n_points=256,
        min_points=600,
    )
    spec = manifest_perception_from_settings(s)
    assert perception_settings_from_manifest(spec) == s
    assert PerceptionSpec.model_validate(spec.model_dump()) == spec


def test_defaults_agree() -> None:
    assert perception_settings_from_manifest(PerceptionSpec()) == PerceptionSettings()
