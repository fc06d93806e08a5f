"""Perception settings: validation at construction, strict dict round trip (the manifest carries them)."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime.errors import CauteryRuntimeError
from runtime.perception import (
    CropBox,
    GridOutlierFilter,
    InvalidPerceptionSettings,
    PerceptionError,
    PerceptionSettings,
    RadiusOutlierFilter,
    StatisticalOutlierFilter,
)

FAST = settings(max_examples=60, deadline=None)

finite = st.floats(-1.0, 1.0, allow_nan=False)
bad_number = st.one_of(
    st.just(math.nan), st.just(math.inf), st.just(-math.inf), st.just("0.1"), st.just(None), st.just(True)
)


@st.composite
def crop_boxes(draw: st.DrawFn) -> CropBox:
    lo = [draw(finite) for _ in range(3)]
    ext = [draw(st.floats(1e-3, 1.0)) for _ in range(3)]
    return CropBox(min=tuple(lo), max=tuple(a + e for a, e in zip(lo, ext, strict=True)))


outlier_filters = st.one_of(
    st.none(),
    st.builds(GridOutlierFilter, cell_size=st.floats(1e-4, 0.05), min_neighbours=st.integers(1, 256)),
    st.builds(StatisticalOutlierFilter, neighbours=st.integers(1, 256), std_ratio=st.floats(0.01, 100.0)),
    st.builds(RadiusOutlierFilter, radius=st.floats(1e-4, 0.1), min_neighbours=st.integers(1, 256)),
)


@st.composite
def valid_settings(draw: st.DrawFn) -> PerceptionSettings:
    d_min = draw(st.floats(1e-3, 5.0))
    d_max = d_min + draw(st.floats(1e-3, 5.0))
    outliers = draw(outlier_filters)
    n_points = draw(st.integers(1, 4096))
    need = max(n_points, outliers.min_input_points if outliers is not None else 0)
    voxel = draw(st.one_of(st.none(), st.floats(1e-4, 0.05)))
    return PerceptionSettings(
        crop=draw(crop_boxes()),
        depth_range=(d_min, d_max),
        voxel_size=voxel,
        outliers=outliers,
        sampling_grid=draw(st.one_of(st.none(), st.floats(1e-4 if voxel is None else voxel, 0.05))),
        n_points=n_points,
        min_points=need + draw(st.integers(0, 10000)),
    )


@FAST
@given(valid_settings())
def test_dict_round_trip_through_json(s: PerceptionSettings) -> None:
    d = s.to_dict()
    assert PerceptionSettings.from_dict(d) == s
    assert PerceptionSettings.from_dict(json.loads(json.dumps(d))) == s


def test_defaults_match_the_mock_cell() -> None:
    s = PerceptionSettings()
    assert s.crop.min == (-0.12, -0.57, 0.027) and s.crop.max == (0.12, -0.33, 0.15)
    assert s.n_points == 256 and s.min_points >= s.n_points
    assert s.crop.min[2] > 0.025  # the table plane is cropped away


KEYS = ["crop", "depth_range", "voxel_size", "outliers", "sampling_grid", "n_points", "min_points"]


@FAST
@given(valid_settings(), st.sampled_from(KEYS))
def test_from_dict_refuses_missing_and_unknown_keys(s: PerceptionSettings, key: str) -> None:
    d = s.to_dict()
    del d[key]
    with pytest.raises(InvalidPerceptionSettings) as e:
        PerceptionSettings.from_dict(d)
    assert key in str(e.value)
    d = s.to_dict()
    d["colour"] = 1
    with pytest.raises(InvalidPerceptionSettings, match="colour"):
        PerceptionSettings.from_dict(d)


@FAST
@given(bad_number, st.sampled_from(["voxel_size", "sampling_grid", "n_points", "min_points"]))
def test_refuses_bad_scalars(value: object, key: str) -> None:
    d = PerceptionSettings().to_dict()
    if key in ("voxel_size", "sampling_grid") and value is None:
        return  # None is valid there (no pre-downsample, no sampling grid)
    d[key] = value
    with pytest.raises(InvalidPerceptionSettings) as e:
        PerceptionSettings.from_dict(d)
    assert e.value.field == key and "allowed" in str(e.value)


@FAST
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.integers(0, 2))
def test_crop_box_needs_min_below_max(a: float, b: float, axis: int) -> None:
    lo, hi = [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]
    lo[axis], hi[axis] = a, b
    if a < b:
        assert CropBox(min=tuple(lo), max=tuple(hi)).extent[axis] == pytest.approx(b - a)
    else:
        with pytest.raises(InvalidPerceptionSettings, match=f"crop.max\\[{axis}\\]"):
            CropBox(min=tuple(lo), max=tuple(hi))


@FAST
@given(st.floats(-10.0, 10.0), st.floats(-10.0, 10.0))
def test_depth_range_must_be_positive_and_increasing(a: float, b: float) -> None:
    if 0.0 < a < b <= 10.0:
        assert PerceptionSettings(depth_range=(a, b)).depth_range == (a, b)
    else:
        with pytest.raises(InvalidPerceptionSettings, match="depth_range"):
            PerceptionSettings(depth_range=(a, b))


@FAST
@given(st.integers(1, 1000), st.integers(0, 2000))
def test_min_points_at_least_n_points(n: int, m: int) -> None:
    if m >= n and m >= GridOutlierFilter().min_input_points:
        assert PerceptionSettings(n_points=n, min_points=m).min_points == m
    else:
        with pytest.raises(InvalidPerceptionSettings, match="min_points"):
            PerceptionSettings(n_points=n, min_points=m)


@FAST
@given(st.one_of(st.none(), st.floats(1e-4, 0.05)), st.floats(-0.1, 0.1))
def test_sampling_grid_is_no_finer_than_the_voxel_grid(voxel: float | None, grid: float) -> None:
    ok = 0.0 < grid <= 0.05 and (voxel is None or grid >= voxel)
    if ok:
        assert PerceptionSettings(voxel_size=voxel, sampling_grid=grid).sampling_grid == grid
    else:
        with pytest.raises(InvalidPerceptionSettings) as e:
            PerceptionSettings(voxel_size=voxel, sampling_grid=grid)
        assert e.value.field == "sampling_grid" and str(voxel if voxel is not None else 0.0) in str(e.value)


def test_outlier_dicts() -> None:
    base = PerceptionSettings().to_dict()
    for d in (
        {"method": "none"},
        {"method": "grid", "cell_size": 0.004, "min_neighbours": 6},
        {"method": "statistical", "neighbours": 16, "std_ratio": 2.5},
        {"method": "radius", "radius": 0.006, "min_neighbours": 4},
    ):
        s = PerceptionSettings.from_dict({**base, "outliers": d})
        assert s.to_dict()["outliers"] == d
    with pytest.raises(InvalidPerceptionSettings, match="grid") as e:
        PerceptionSettings.from_dict({**base, "outliers": {"method": "median"}})
    assert "statistical" in str(e.value)  # lists the valid options
    with pytest.raises(InvalidPerceptionSettings, match="std_ratio"):
        PerceptionSettings.from_dict({**base, "outliers": {"method": "statistical", "neighbours": 16}})
    with pytest.raises(InvalidPerceptionSettings, match="outliers.std_ratio"):
        StatisticalOutlierFilter(std_ratio=0.0)
    with pytest.raises(InvalidPerceptionSettings, match="outliers.neighbours"):
        StatisticalOutlierFilter(neighbours=0)
    with pytest.raises(InvalidPerceptionSettings, match="outliers.radius"):
        RadiusOutlierFilter(radius=-1.0)


def test_errors_share_the_runtime_root() -> None:
    with pytest.raises(CauteryRuntimeError):
        PerceptionSettings(n_points=0)
    assert issubclass(InvalidPerceptionSettings, PerceptionError)
