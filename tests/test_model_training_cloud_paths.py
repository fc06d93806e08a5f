"""Training clouds go through the camera path and perception settings the runtime uses (and say which).

- ``DataParams.camera`` picks the path (virtual D405 by default) and is validated; a record from before the
  field existed means the renderer, so older stacks are evaluated on the clouds they were trained on;
- ``render_scene_clouds`` / ``scene_clouds`` honour explicit perception settings (what evaluation passes
  from a stack's manifest), and the cache key tells settings apart.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from models.errors import ModelError
from models.training.cloud_dataset import CloudSource, cloud_settings_key, render_scene_clouds, scene_clouds
from models.training.config import CAMERA_PATHS, DataParams
from runtime.perception import PerceptionSettings

SEEDS = [3_000_000, 3_000_001]


def test_the_default_camera_path_is_the_virtual_d405_and_each_value_is_a_cloud_source() -> None:
    assert DataParams().camera == CloudSource.VIRTUAL_D405.value
    assert {CloudSource(c) for c in CAMERA_PATHS} == set(CloudSource)


@settings(max_examples=40, deadline=None)
@given(st.one_of(st.text(max_size=20), st.integers(), st.none()))
def test_an_unknown_camera_path_is_refused_naming_the_options(value: object) -> None:
    if value in CAMERA_PATHS:
        return
    with pytest.raises(ModelError) as e:
        DataParams(camera=value)  # type: ignore[arg-type]
    assert "virtual_d405" in str(e.value) and "renderer" in str(e.value)


def test_a_record_without_a_camera_path_means_the_renderer() -> None:
    d = DataParams().to_dict()
    del d["camera"]
    assert DataParams.from_dict(d).camera == "renderer"
    assert DataParams.from_dict(DataParams().to_dict()) == DataParams()
    assert DataParams(camera="renderer").key() != DataParams().key()


def test_rendering_honours_explicit_perception_settings() -> None:
    grid, flat = PerceptionSettings(), PerceptionSettings(sampling_grid=None)
    a, att_a = render_scene_clouds(SEEDS, 0.0005, CloudSource.RENDERER, grid)
    b, att_b = render_scene_clouds(SEEDS, 0.0005, CloudSource.RENDERER, flat)
    c, _ = render_scene_clouds(SEEDS, 0.0005, CloudSource.RENDERER)  # default settings: the grid
    assert np.array_equal(att_a, att_b) and a.shape == b.shape == (2, 256, 3)
    assert np.array_equal(a, c) and not np.array_equal(a, b)
    assert cloud_settings_key(SEEDS, 0.0005, CloudSource.RENDERER, flat) != cloud_settings_key(
        SEEDS, 0.0005, CloudSource.RENDERER
    )
    assert cloud_settings_key(SEEDS, 0.0005, CloudSource.RENDERER, grid) == cloud_settings_key(
        SEEDS, 0.0005, CloudSource.RENDERER
    )


def test_the_cache_keeps_clouds_of_other_settings_apart(tmp_path) -> None:
    flat = PerceptionSettings(sampling_grid=None)
    a = scene_clouds(SEEDS, tmp_path, "t", 0.0005, 1, False, CloudSource.RENDERER, flat)
    b = scene_clouds(SEEDS, tmp_path, "t", 0.0005, 1, False, CloudSource.RENDERER)
    assert len(list(tmp_path.iterdir())) == 2
    assert not np.array_equal(a.points, b.points)
    again = scene_clouds(SEEDS, tmp_path, "t", 0.0005, 1, False, CloudSource.RENDERER, flat)
    assert np.array_equal(again.points, a.points)
