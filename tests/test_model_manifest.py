"""The manifest contract: strict validation (Hypothesis), runtime I/O contract, noise, squash, OOD metric."""

from __future__ import annotations

import copy
import json
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from models.defaults import AUTHORS_OBSERVATION, paper_stack_spec
from models.errors import ManifestError, ModelError, ModelInputError
from models.manifest import (
    FORMAT_VERSION,
    FileSpec,
    Manifest,
    NoiseConvention,
    NoiseSpec,
    OutlierMethod,
    OutlierSpec,
    StackFiles,
    StackRole,
    contract_io,
    manifest_from_dict,
    manifest_from_json,
)
from models.ood import chamfer_distance

HSET = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _valid_dict() -> dict[str, Any]:
    spec = paper_stack_spec(data="unit test", tool="tests", seed=3, metrics={"x.y": 1.5})
    files = {}
    for i, role in enumerate(StackRole):
        ins, outs = contract_io(role, spec.points, spec.latent)
        files[role.value] = FileSpec(
            file=f"{role.value}.onnx", sha256=f"{i:x}" * 64, inputs=ins, outputs=outs
        )
    return json.loads(Manifest.build(spec, StackFiles(**files)).to_json())


BASE = _valid_dict()


def _set(d: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    out = copy.deepcopy(d)
    node: Any = out
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    last = keys[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return out


def _refused(data: dict[str, Any], field: str) -> ManifestError:
    with pytest.raises(ManifestError) as info:
        manifest_from_dict(data)
    err = info.value
    assert any(f == field or f.startswith(field + ".") or field.startswith(f + ".") for f in err.fields), (
        f"{field!r} not among {err.fields}: {err}"
    )
    return err


def test_valid_manifest_round_trips_and_starts_with_format_version() -> None:
    m = manifest_from_dict(BASE)
    assert manifest_from_json(m.to_json()) == m
    assert next(iter(json.loads(m.to_json()))) == "format_version"
    assert m.format_version == FORMAT_VERSION
    assert m.hashes()["reward"] == "2" * 64
    assert m.spec().action_box == m.action_box


@pytest.mark.parametrize(
    "field",
    ["noise", "noise.convention", "return_normalisation", "return_normalisation.scale", "perception",
     "perception.sampling_grid", "perception.crop_min", "horizon", "rollouts", "points", "ood", "start",
     "perception.outlier", "perception.outlier.method", "perception.outlier.cell_size",
     "perception.outlier.min_neighbours", "observation.layout", "ood.metric", "ood.calibration",
     "provenance.seed", "provenance.metrics", "files.policy.outputs.1.dtype"],
)  # fmt: skip
def test_every_contract_field_must_be_stated(field: str) -> None:
    """A manifest that leaves out its noise convention would sample with std instead of the authors' std²
    (4.5x the noise at log_std -1.5), one without its perception would see clouds it was never trained on,
    one without its outlier cell size filtered with 0.004 m whatever training used: a field left out, at any
    depth, is refused, named by its full dotted path, never filled with a default."""
    data = copy.deepcopy(BASE)
    node: Any = data
    keys = field.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    del node[keys[-1]]
    err = _refused(data, field)
    assert field in str(err) and "missing" in str(err)


def test_an_empty_outlier_section_is_not_a_default_grid_filter() -> None:
    """``"outlier": {}`` loaded as a grid filter with cell_size 0.004 m and min_neighbours 6, whatever the
    training clouds were filtered with; the method is what is missing (the settings needed depend on it)."""
    err = _refused(_set(BASE, "perception.outlier", {}), "perception.outlier.method")
    assert err.fields == ("perception.outlier.method",) and "missing" in str(err)


@HSET
@given(
    method=st.sampled_from(list(OutlierMethod)),
    dropped=st.sets(st.sampled_from(sorted(set(OutlierSpec.model_fields) - {"method"}))),
)
def test_outlier_settings_are_stated_for_the_method_that_reads_them(method: OutlierMethod, dropped: set[str]) -> None:
    """The settings the stated method reads must be stated (each one left out is named, with its full path);
    the other methods' settings may be left out — they are not used."""
    outlier = {k: v for k, v in BASE["perception"]["outlier"].items() if k not in dropped}
    data = _set(BASE, "perception.outlier", {**outlier, "method": method.value})
    needed = [k for k in OutlierSpec.model_fields if k in dropped and k in OutlierSpec.SETTINGS[method]]
    if needed:
        err = _refused(data, f"perception.outlier.{needed[0]}")
        assert err.fields == tuple(f"perception.outlier.{k}" for k in needed), err
        assert f"{method.value}: {', '.join(OutlierSpec.SETTINGS[method]) or '-'}" in str(err)
        return
    got = manifest_from_dict(data).perception.outlier
    assert got.method is method
    for k in OutlierSpec.SETTINGS[method]:
        assert getattr(got, k) == BASE["perception"]["outlier"][k]


non_ints = st.one_of(st.floats(allow_nan=False), st.text(max_size=5), st.booleans(), st.none())


@HSET
@given(
    field=st.sampled_from(["points", "latent", "horizon", "rollouts", "perception.n_points"]),
    value=st.one_of(st.integers(max_value=0), st.integers(min_value=100_001), non_ints),
)
def test_sizes_out_of_bounds_or_not_int_are_refused(field: str, value: Any) -> None:
    _refused(_set(BASE, field, value), field)


@HSET
@given(
    value=st.one_of(
        st.floats(max_value=0.0), st.floats(min_value=1.0001), st.just(math.nan), st.just(math.inf)
    )
)
def test_ood_threshold_must_be_positive_finite(value: float) -> None:
    _refused(_set(BASE, "ood.threshold", value), "ood.threshold")


@HSET
@given(value=st.floats(min_value=1e-9, max_value=1.0))
def test_ood_threshold_in_range_is_accepted(value: float) -> None:
    assert manifest_from_dict(_set(BASE, "ood.threshold", value)).ood.threshold == value


@HSET
@given(value=st.text(max_size=15).filter(lambda s: s not in ("std", "std_squared")))
def test_noise_convention_must_be_known(value: str) -> None:
    err = _refused(_set(BASE, "noise.convention", value), "noise.convention")
    assert "std_squared" in str(err)  # the message lists the valid options


@HSET
@given(
    role=st.sampled_from([r.value for r in StackRole]),
    value=st.text(max_size=70).filter(lambda s: len(s) != 64 or any(c not in "0123456789abcdef" for c in s)),
)
def test_sha256_must_be_64_lowercase_hex(role: str, value: str) -> None:
    _refused(_set(BASE, f"files.{role}.sha256", value), f"files.{role}.sha256")


@HSET
@given(
    role=st.sampled_from([r.value for r in StackRole]),
    value=st.sampled_from(["../x.onnx", "/abs.onnx", "a/b.onnx", "x.onnx.bak", "", ".onnx", "x y.onnx"]),
)
def test_file_names_are_plain_onnx_names(role: str, value: str) -> None:
    _refused(_set(BASE, f"files.{role}.file", value), f"files.{role}.file")


@HSET
@given(axis=st.integers(0, 2), gap=st.floats(min_value=0.0, max_value=1.0))
def test_action_box_min_must_be_below_max(axis: int, gap: float) -> None:
    hi = BASE["action_box"]["max"][axis]
    err = _refused(_set(BASE, f"action_box.min.{axis}", hi + gap), "action_box")
    assert f"min.{'xyz'[axis]}" in str(err)


@HSET
@given(value=st.integers().filter(lambda v: v != FORMAT_VERSION))
def test_format_version_is_checked(value: int) -> None:
    err = _refused(_set(BASE, "format_version", value), "format_version")
    assert "[1]" in str(err)


@HSET
@given(
    section=st.sampled_from(
        ["", "files.policy", "noise", "ood", "perception", "perception.outlier", "provenance"]
    ),
    key=st.from_regex(r"\A[a-z_]{1,12}\Z"),
)
def test_unknown_fields_are_refused(section: str, key: str) -> None:
    node: Any = BASE
    for k in filter(None, section.split(".")):
        node = node[k]
    if key in node:
        return
    path = f"{section}.{key}" if section else key
    err = _refused(_set(BASE, path, 1), path)
    assert "unknown field" in str(err)


@HSET
@given(index=st.integers(0, 2), value=st.sampled_from([math.nan, math.inf, -math.inf]))
def test_start_must_be_finite(index: int, value: float) -> None:
    _refused(_set(BASE, f"start.{index}", value), "start")


@HSET
@given(value=st.floats(max_value=0.0))
def test_return_scale_must_be_positive(value: float) -> None:
    _refused(_set(BASE, "return_normalisation.scale", value), "return_normalisation.scale")


@HSET
@given(
    value=st.sampled_from(
        [["latent", "latent"], ["eef", "eef"], ["eef"], ["latent", "eef", "eef"], ["x", "eef"]]
    )
)
def test_observation_layout_must_hold_latent_and_eef_once(value: list[str]) -> None:
    _refused(_set(BASE, "observation.layout", value), "observation.layout")


@HSET
@given(value=st.sampled_from(["yesterday", "2024-13-01T00:00:00+00:00", "2024-01-01T00:00:00", ""]))
def test_provenance_created_must_be_iso_with_zone(value: str) -> None:
    _refused(_set(BASE, "provenance.created", value), "provenance.created")


def test_graph_io_in_manifest_must_be_the_runtime_contract() -> None:
    bad = _set(BASE, "files.policy.outputs.0.name", "action")
    with pytest.raises(ManifestError) as info:
        manifest_from_dict(bad)
    assert "files.policy.outputs" in str(info.value)
    bad = _set(BASE, "files.reward.inputs.1.shape", ["N", 4])
    with pytest.raises(ManifestError) as info:
        manifest_from_dict(bad)
    assert "files.reward.inputs" in str(info.value)


def test_sizes_must_agree_between_sections() -> None:
    with pytest.raises(ManifestError, match="perception.n_points"):
        manifest_from_dict(_set(BASE, "perception.n_points", 128))
    with pytest.raises(ManifestError, match="observation.size"):
        manifest_from_dict(_set(BASE, "observation.size", 300))


def test_not_json_is_refused_with_position() -> None:
    with pytest.raises(ManifestError, match="line 1"):
        manifest_from_json("{not json")


def test_a_key_written_twice_is_refused() -> None:
    """A JSON reader keeps the last of two equal keys: the first value would be silently overridden."""
    text = json.dumps(BASE)
    assert manifest_from_dict(BASE) == manifest_from_json(text)
    assert text.count('"n_points": ') == 1
    nested = text.replace('"n_points": ', '"n_points": 4096, "n_points": ', 1)
    with pytest.raises(ManifestError, match="the key 'n_points' is written twice") as ei:
        manifest_from_json(nested, "m.json")
    assert "m.json" in str(ei.value)
    top = "{" + '"format_version": 99, ' + text[1:]
    with pytest.raises(ManifestError, match="the key 'format_version' is written twice"):
        manifest_from_json(top)


def test_contract_io_shapes() -> None:
    ins, outs = contract_io(StackRole.POLICY, 256, 256)
    assert [(t.name, t.shape) for t in ins] == [("latent", (1, 256)), ("eef", ("N", 3))]
    assert [(t.name, t.shape) for t in outs] == [("mean", ("N", 3)), ("log_std", (3,))]
    ins, outs = contract_io(StackRole.ENCODER, 128, 64)
    assert ins[0].shape == ("B", 128, 3) and outs[0].shape == ("B", 64)


@HSET
@given(log_std=st.lists(st.floats(-5, 2), min_size=3, max_size=3))
def test_noise_conventions(log_std: list[float]) -> None:
    ls = np.asarray(log_std)
    np.testing.assert_allclose(NoiseSpec(convention=NoiseConvention.STD).effective_std(ls), np.exp(ls))
    np.testing.assert_allclose(
        NoiseSpec(convention=NoiseConvention.STD_SQUARED).effective_std(ls), np.exp(ls) ** 2
    )


@HSET
@given(raw=st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=3))
def test_squash_lands_in_the_box_and_is_monotone(raw: list[float]) -> None:
    box = manifest_from_dict(BASE).action_box
    p = box.squash(np.asarray(raw))
    assert np.all(p >= np.asarray(box.min)) and np.all(p <= np.asarray(box.max))
    q = box.squash(np.asarray(raw) + 1.0)
    assert np.all(q >= p)
    np.testing.assert_allclose(box.squash(np.zeros(3)), (np.asarray(box.min) + np.asarray(box.max)) / 2)


def test_return_normalisation_matches_the_authors_formula() -> None:
    m = manifest_from_dict(BASE)
    r = np.array([-1915.0, -1916.0])
    expected = (r - (-61.79318511295319) * 31) / 0.22390996351244896
    np.testing.assert_allclose(m.return_normalisation.apply(r, n_steps=31), expected)


def test_authors_observation_is_eef_first() -> None:
    assert [p.value for p in AUTHORS_OBSERVATION.layout] == ["eef", "latent"]


@HSET
@given(seed=st.integers(0, 2**32 - 1), shift=st.floats(-0.1, 0.1))
def test_chamfer_distance_properties(seed: int, shift: float) -> None:
    rng = np.random.default_rng(seed)
    a = rng.random((40, 3)) * 0.1
    b = rng.random((30, 3)) * 0.1
    assert chamfer_distance(a, a) == pytest.approx(0.0, abs=1e-15)
    assert chamfer_distance(a, b) == pytest.approx(chamfer_distance(b, a))
    brute = np.mean([min(np.sum((x - y) ** 2) for y in b) for x in a]) + np.mean(
        [min(np.sum((x - y) ** 2) for x in a) for y in b]
    )
    assert chamfer_distance(a, b) == pytest.approx(brute, rel=1e-9, abs=1e-15)
    # a rigid shift of one single-point cloud against another: exactly the squared shift
    assert chamfer_distance(a[:1], a[:1] + [shift, 0, 0]) == pytest.approx(2 * shift**2, rel=1e-9, abs=1e-15)


def test_chamfer_refuses_bad_shapes_and_ood_fails_closed_on_nan() -> None:
    with pytest.raises(ModelInputError):
        chamfer_distance(np.zeros((0, 3)), np.zeros((3, 3)))
    with pytest.raises(ModelInputError):
        chamfer_distance(np.zeros((4, 2)), np.zeros((3, 3)))
    ood = manifest_from_dict(BASE).ood
    assert ood.is_out_of_distribution(float("nan"))
    assert ood.is_out_of_distribution(ood.threshold * 1.01)
    assert not ood.is_out_of_distribution(ood.threshold * 0.99)


_CALIBRATION = {"n_clouds": 500, "mean": 1.9e-05, "std": 3.6e-06, "p95": 2.5e-05, "p99": 2.7e-05, "max": 3.0e-05}


@HSET
@given(margin=st.floats(min_value=0.01, max_value=1000.0))
def test_a_calibrated_ood_threshold_far_above_its_data_is_refused(margin: float) -> None:
    """helper-59 set a trained stack's threshold to 1 m² (its calibration's p99: 2.7e-5 m²): ``models verify``
    said OK and a trial cut 117 mm from the target on a noisy scene. A calibrated gate's threshold is now at
    most OOD_MARGIN_MAX × its p99 (training writes ``ood_margin`` × p99, the margin in [1, 3])."""
    from models.manifest import OOD_MARGIN_MAX

    threshold = margin * _CALIBRATION["p99"]
    d = _set(_set(BASE, "ood.calibration", dict(_CALIBRATION)), "ood.threshold", threshold)
    if threshold <= OOD_MARGIN_MAX * _CALIBRATION["p99"]:
        assert manifest_from_dict(d).ood.threshold == threshold
    else:
        err = _refused(d, "ood.threshold")
        assert f"more than {OOD_MARGIN_MAX:g} × the calibration's p99" in str(err) and "re-calibrated" in str(err)
    # an uncalibrated gate (random weights, an imported checkpoint) is held to the plain bounds only
    assert manifest_from_dict(_set(BASE, "ood.threshold", min(threshold, 1.0))).ood.calibration is None


def test_training_refuses_an_ood_margin_the_manifest_would_refuse() -> None:
    from models.manifest import OOD_MARGIN_MAX
    from models.training.config import TrainingConfig

    assert TrainingConfig(ood_margin=OOD_MARGIN_MAX).ood_margin == OOD_MARGIN_MAX
    for bad in (0.99, OOD_MARGIN_MAX * 1.01, math.nan):
        with pytest.raises(ModelError, match=r"ood_margin must be in \[1, 3\]"):
            TrainingConfig(ood_margin=bad)
