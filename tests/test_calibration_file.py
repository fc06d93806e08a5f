"""The calibration file: round trip, atomic save, and every refusal of ``load_calibration``."""

from __future__ import annotations

import copy
import json
import os
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from calibration import (
    CalibratedTransform,
    Calibration,
    CalibrationMalformed,
    CalibrationMethod,
    CalibrationMismatch,
    CalibrationMissing,
    CalibrationStale,
    CameraCalibration,
    DistortionModel,
    ResidualBounds,
    Residuals,
    ResidualTooLarge,
    StreamIntrinsics,
    TransformName,
    calibration_to_json,
    data_dir,
    load_calibration,
    parse_calibration,
    save_calibration,
    save_fit_data,
)
from calibration.errors import CalibrationError
from calibration.transform import make_transform, rotation_angle

DATE = datetime(2025, 3, 1, 9, 30, tzinfo=timezone.utc)
NOW = DATE + timedelta(days=2)
MAX_AGE = timedelta(days=30)
SERIAL = "123622270123"


def _transform(
    name: TransformName,
    method: CalibrationMethod,
    seed: int,
    data: Path,
    sha: str,
    per_point: np.ndarray,
    date: datetime = DATE,
) -> CalibratedTransform:
    T = _matrix(name, seed)
    return CalibratedTransform(
        name=name,
        matrix=T,
        method=method,
        date=date,
        residuals=Residuals.from_per_point(per_point),
        bounds=ResidualBounds(rms=1e-3, max=3e-3),
        data_path=data,
        data_sha256=sha,
    )


def _matrix(name: TransformName, seed: int) -> np.ndarray:
    """A random rigid transform for ``name``, its translation within reach (a tool tip within 0.5 m)."""
    rng = np.random.default_rng(seed)
    scale = 0.1 if name is TransformName.T_FLANGE_TCP else 0.5
    return make_transform(Rotation.from_rotvec(rng.normal(size=3)).as_matrix(), rng.normal(0, scale, 3))


def _fitted(name: TransformName) -> dict[str, np.ndarray]:
    """What the routines keep of the fitted result in ``name``'s fit data (seeds as in make_calibration)."""
    seeds = {TransformName.T_BASE_CAMERA: 0, TransformName.T_FLANGE_TCP: 1, TransformName.T_BASE_TASK: 2}
    if name is TransformName.T_BASE_CAMERA:
        return {"T_base_camera": _matrix(name, 0)}
    if name is TransformName.T_FLANGE_TCP:
        return {"tip_flange": _matrix(name, 1)[:3, 3]}
    return {"T_base_task_final": _matrix(name, seeds[name]), "T_flange_tcp": _matrix(TransformName.T_FLANGE_TCP, 1)}


def make_calibration(folder: Path, stem: str = "cell", **dates: datetime) -> tuple[Path, Calibration]:
    """A valid calibration of a med7 cell whose fit data (holding the fitted transforms, as the routines
    write them) are written beside ``folder/<stem>.json``."""
    path = folder / f"{stem}.json"
    ddir = data_dir(path)
    rng = np.random.default_rng(0)
    specs = [
        (TransformName.T_BASE_CAMERA, CalibrationMethod.SPHERE_REGISTRATION, "handeye.npz", 15),
        (TransformName.T_FLANGE_TCP, CalibrationMethod.PIVOT, "pivot.npz", 10),
        (TransformName.T_BASE_TASK, CalibrationMethod.TOUCHED_POINTS, "task.npz", 20),
    ]
    ts = {}
    for i, (name, method, fname, n) in enumerate(specs):
        per_point = np.abs(rng.normal(0, 2e-4, n))
        sha = save_fit_data(
            ddir / fname, {"points": rng.normal(size=(n, 3)), "errors": per_point, **_fitted(name)}
        )
        ts[name.value] = _transform(
            name, method, i, ddir / fname, sha, per_point, dates.get(name.value, DATE)
        )
    cam = CameraCalibration(
        serial=SERIAL,
        depth_scale=1e-4,
        intrinsics=(
            StreamIntrinsics(
                848,
                480,
                426.6,
                426.6,
                434.6,
                240.3,
                DistortionModel.BROWN_CONRADY,
                (0.01, -0.02, 0.0, 0.0, 0.003),
            ),
            StreamIntrinsics(424, 240, 213.3, 213.3, 217.3, 120.1),
        ),
    )
    return path, Calibration(cell="bench1", robot_model="med7", camera=cam, **ts)


def load(path: Path, **kw: Any) -> Calibration:
    args: dict[str, Any] = dict(expected_serial=SERIAL, expected_robot="med7", max_age=MAX_AGE, now=NOW)
    args.update(kw)
    return load_calibration(path, **args)


def test_round_trip(tmp_path: Path) -> None:
    path, cal = make_calibration(tmp_path)
    save_calibration(path, cal)
    doc = json.loads(path.read_text())
    assert doc["format_version"] == 1 and doc["T_base_camera"]["data"] == "cell.data/handeye.npz"
    got = load(path, expected_cell="bench1", resolution=(848, 480))
    for a, b in zip(got.transforms(), cal.transforms(), strict=True):
        np.testing.assert_allclose(a.matrix, b.matrix, atol=1e-12)
        assert rotation_angle(a.matrix, b.matrix) < 1e-9
        assert a.method == b.method and a.date == b.date and a.data_sha256 == b.data_sha256
        np.testing.assert_array_equal(a.residuals.per_point, b.residuals.per_point)
        assert a.data_path.resolve() == b.data_path.resolve()
    assert got.camera == cal.camera
    assert got.camera.for_resolution(424, 240).fx == 213.3
    np.testing.assert_allclose(
        got.T_task_camera(), np.linalg.inv(cal.T_base_task.matrix) @ cal.T_base_camera.matrix, atol=1e-9
    )
    # no temp files left behind by the atomic writes
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cell.data", "cell.json"]
    assert sorted(p.name for p in data_dir(path).iterdir()) == ["handeye.npz", "pivot.npz", "task.npz"]


def test_save_is_atomic_and_refuses_unwritable_content(tmp_path: Path) -> None:
    path, cal = make_calibration(tmp_path)
    save_calibration(path, cal)
    before = path.read_bytes()
    outside = tmp_path.parent / "elsewhere.npz"
    bad = Calibration(
        cell=cal.cell,
        robot_model=cal.robot_model,
        camera=cal.camera,
        T_base_camera=CalibratedTransform(
            name=TransformName.T_BASE_CAMERA,
            matrix=cal.T_base_camera.matrix,
            method=cal.T_base_camera.method,
            date=DATE,
            residuals=cal.T_base_camera.residuals,
            bounds=cal.T_base_camera.bounds,
            data_path=outside,
            data_sha256=cal.T_base_camera.data_sha256,
        ),
        T_flange_tcp=cal.T_flange_tcp,
        T_base_task=cal.T_base_task,
    )
    with pytest.raises(CalibrationError, match="beside the calibration file"):
        save_calibration(path, bad)
    assert path.read_bytes() == before
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_missing(tmp_path: Path) -> None:
    with pytest.raises(CalibrationMissing, match=r"does not exist; calibrate this cell: cautery calibrate all --cell "):
        load(tmp_path / "nope.json")  # the command that writes it (the bare `cautery calibrate` only shows help)
    path, cal = make_calibration(tmp_path)
    save_calibration(path, cal)
    (data_dir(path) / "pivot.npz").unlink()
    with pytest.raises(CalibrationMissing, match="fit data of T_flange_tcp"):
        load(path)
    assert load(path, verify_data=False).cell == "bench1"


def _write(path: Path, doc: Any) -> None:
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc))


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: "{not json", "Invalid JSON"),
        (lambda d: d.update(extra=1), "extra = 1: Extra inputs are not permitted"),
        (lambda d: d["camera"].update(serail="x"), "camera.serail"),
        (lambda d: d.pop("T_base_task"), "T_base_task"),
        (lambda d: d.update(format_version=2), "format_version 2 is not supported"),
        (lambda d: d["T_base_camera"].update(date="2025-03-01T09:30:00"), "timezone"),
        (lambda d: d["T_base_camera"].update(quat_xyzw=[0, 0, 0, 0.9]), "quaternion norm"),
        (lambda d: d["T_flange_tcp"]["residuals"].update(rms=1e-6), "rms .* does not match per_point"),
        (lambda d: d["T_flange_tcp"]["residuals"].update(per_point=[]), "per_point"),
        (lambda d: d["T_base_task"].update(method="pivot"), "method 'pivot' not allowed"),
        (lambda d: d["T_base_task"].update(method="guess"), "T_base_task.method"),
        (lambda d: d["T_base_task"]["bounds"].update(rms=0.5), "bounds.rms"),
        (lambda d: d["T_base_task"].update(data="/etc/passwd"), "must be relative"),
        (lambda d: d["T_base_task"].update(data="../x.npz"), "must be relative"),
        (lambda d: d["camera"]["intrinsics"][0].update(ppx=900.0), "principal point"),
        (lambda d: d["camera"]["intrinsics"][0].update(width="848"), "width"),
        (lambda d: d["camera"]["intrinsics"].append(d["camera"]["intrinsics"][0]), "duplicate resolutions"),
        (lambda d: d["camera"].update(depth_scale=0), "depth_scale"),
        (lambda d: d["T_base_camera"].update(xyz=[0, 0]), "xyz"),
    ],
)
def test_malformed(tmp_path: Path, mutate: Any, message: str) -> None:
    path, cal = make_calibration(tmp_path)
    doc = json.loads(calibration_to_json(cal, base_dir=tmp_path))
    out = mutate(doc)
    _write(path, out if isinstance(out, str) else doc)
    with pytest.raises(CalibrationMalformed, match=message) as e:
        load(path)
    assert str(path) in str(e.value)


def test_a_key_written_twice_is_refused(tmp_path: Path) -> None:
    """pydantic's JSON reader keeps the last of two equal keys: a pasted second T_base_task would win."""
    path, cal = make_calibration(tmp_path)
    text = calibration_to_json(cal, base_dir=tmp_path)
    assert text.count('"serial"') == 1
    path.write_text(text.replace('"serial"', '"serial": "other", "serial"', 1))
    with pytest.raises(CalibrationMalformed, match="the key 'serial' is written twice") as e:
        load(path)
    assert str(path) in str(e.value)


def test_nan_is_refused(tmp_path: Path) -> None:
    path, cal = make_calibration(tmp_path)
    text = calibration_to_json(cal, base_dir=tmp_path)
    doc = json.loads(text)
    doc["T_base_camera"]["xyz"][0] = float("nan")
    path.write_text(json.dumps(doc))  # json writes the NaN token
    with pytest.raises(CalibrationMalformed, match="T_base_camera.xyz"):
        load(path)


def test_data_tampered(tmp_path: Path) -> None:
    path, cal = make_calibration(tmp_path)
    save_calibration(path, cal)
    save_fit_data(data_dir(path) / "handeye.npz", {"points": np.zeros((3, 3))})
    with pytest.raises(CalibrationMalformed, match="T_base_camera: fit data .* has sha256"):
        load(path)


def test_mismatch(tmp_path: Path) -> None:
    path, cal = make_calibration(tmp_path)
    save_calibration(path, cal)
    with pytest.raises(
        CalibrationMismatch, match=f"camera serial '{SERIAL}', but this cell has camera serial 'x1'"
    ):
        load(path, expected_serial="x1")
    with pytest.raises(
        CalibrationMismatch, match="robot model 'med7', but this cell has robot model 'med14'"
    ):
        load(path, expected_robot="med14")
    with pytest.raises(CalibrationMismatch, match="cell 'bench1'"):
        load(path, expected_cell="bench2")
    with pytest.raises(CalibrationMismatch, match="848x480, 424x240"):
        load(path, resolution=(1280, 720))


def test_residual_over_bound(tmp_path: Path) -> None:
    path, cal = make_calibration(tmp_path)
    doc = json.loads(calibration_to_json(cal, base_dir=tmp_path))
    rec = doc["T_flange_tcp"]
    per_point = [1.2e-3] * 9 + [2e-3]  # rms 1.302 mm > bound 1 mm, max 2 mm < 3 mm
    rec["residuals"] = {
        "per_point": per_point,
        "rms": float(np.sqrt(np.mean(np.square(per_point)))),
        "max": 2e-3,
    }
    _write(path, doc)
    msg = r"T_flange_tcp \(pivot\): residual rms 1.302 mm exceeds its bound 1.000 mm"
    with pytest.raises(ResidualTooLarge, match=msg):
        load(path)
    per_point = [1e-4] * 19 + [4e-3]  # rms 0.9 mm < 1 mm, max 4 mm > 3 mm
    rec["residuals"] = {
        "per_point": per_point,
        "rms": float(np.sqrt(np.mean(np.square(per_point)))),
        "max": 4e-3,
    }
    _write(path, doc)
    with pytest.raises(ResidualTooLarge, match="residual max 4.000 mm exceeds its bound 3.000 mm"):
        load(path)


def test_stale_and_future(tmp_path: Path) -> None:
    path, cal = make_calibration(tmp_path, T_base_task=DATE - timedelta(days=40))
    save_calibration(path, cal)
    with pytest.raises(CalibrationStale, match="T_base_task: calibrated .* older than its validity"):
        load(path)
    assert load(path, max_age=timedelta(days=60)).cell == "bench1"
    with pytest.raises(CalibrationStale, match="T_base_camera: .*dated in the future"):
        load(path, max_age=timedelta(days=60), now=DATE - timedelta(hours=1))
    with pytest.raises(CalibrationError, match="timezone-aware"):
        load(path, now=datetime(2025, 3, 2))


# ---- property tests of the validator: any mutation parses consistently or is CalibrationMalformed ----

_BASE_DIR = Path("/nonexistent/calib")


def _valid_doc() -> dict[str, Any]:
    per_point = [1e-4, 2e-4, 3e-4]
    rms = float(np.sqrt(np.mean(np.square(per_point))))
    rec = {
        "xyz": [0.1, -0.2, 0.3],
        "quat_xyzw": [0.0, 0.0, 0.0, 1.0],
        "date": "2025-03-01T09:30:00+01:00",
        "residuals": {"rms": rms, "max": 3e-4, "per_point": per_point},
        "bounds": {"rms": 1e-3, "max": 3e-3},
        "data": "cell.data/x.npz",
        "data_sha256": "ab" * 32,
    }
    return {
        "format_version": 1,
        "cell": "bench1",
        "robot_model": "med7",
        "camera": {
            "serial": SERIAL,
            "depth_scale": 1e-4,
            "intrinsics": [
                {
                    "width": 848,
                    "height": 480,
                    "fx": 426.6,
                    "fy": 426.6,
                    "ppx": 434.6,
                    "ppy": 240.3,
                    "model": "none",
                    "coeffs": [0.0, 0.0, 0.0, 0.0, 0.0],
                }
            ],
        },
        "T_base_camera": {**copy.deepcopy(rec), "method": "sphere_joint_offset"},
        "T_flange_tcp": {**copy.deepcopy(rec), "method": "pivot"},
        "T_base_task": {**copy.deepcopy(rec), "method": "touched_points"},
    }


def _leaves(x: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    if isinstance(x, dict):
        return [p for k, v in x.items() for p in _leaves(v, (*path, k))] + [path]
    if isinstance(x, list):
        return [p for i, v in enumerate(x) for p in _leaves(v, (*path, i))] + [path]
    return [path]


_LEAVES = [p for p in _leaves(_valid_doc()) if p]
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**6), 10**6) | st.floats() | st.text(max_size=12),
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c, max_size=3),
    max_leaves=6,
)


def _set(doc: Any, path: tuple[Any, ...], value: Any) -> None:
    for k in path[:-1]:
        doc = doc[k]
    doc[path[-1]] = value


def test_valid_doc_parses() -> None:
    cal = parse_calibration(json.dumps(_valid_doc()), base_dir=_BASE_DIR)
    assert cal.T_base_camera.date.utcoffset() == timedelta(hours=1)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(_LEAVES), json_values)
def test_any_leaf_mutation_parses_consistently_or_is_malformed(path: tuple[Any, ...], value: Any) -> None:
    doc = _valid_doc()
    _set(doc, path, value)
    text = json.dumps(doc)
    try:
        cal = parse_calibration(text, base_dir=_BASE_DIR)
    except CalibrationMalformed:
        return
    # accepted: it must survive a serialise/parse round trip unchanged
    again = parse_calibration(calibration_to_json(cal, base_dir=_BASE_DIR), base_dir=_BASE_DIR)
    for a, b in zip(again.transforms(), cal.transforms(), strict=True):
        np.testing.assert_allclose(a.matrix, b.matrix, atol=1e-12)
        assert a.residuals == b.residuals
        assert (a.method, a.date, a.bounds, a.data_sha256) == (b.method, b.date, b.bounds, b.data_sha256)
    assert again.camera == cal.camera
    # and the runtime gate either accepts it or refuses it with a calibration error, nothing else
    try:
        again.check(expected_serial=SERIAL, expected_robot="med7", now=NOW, max_age=MAX_AGE)
    except CalibrationError:
        pass


@settings(max_examples=150, deadline=None)
@given(st.sampled_from([p for p in _LEAVES if isinstance(p[-1], str)]), st.text(min_size=1, max_size=8))
def test_removed_or_unknown_keys_are_always_malformed(path: tuple[Any, ...], key: str) -> None:
    doc = _valid_doc()
    parent: Any = doc
    for k in path[:-1]:
        parent = parent[k]
    removed = copy.deepcopy(doc)
    p2: Any = removed
    for k in path[:-1]:
        p2 = p2[k]
    del p2[path[-1]]
    with pytest.raises(CalibrationMalformed):
        parse_calibration(json.dumps(removed), base_dir=_BASE_DIR)
    if key not in parent:
        parent[key] = 0
        with pytest.raises(CalibrationMalformed, match="Extra inputs"):
            parse_calibration(json.dumps(doc), base_dir=_BASE_DIR)


def test_save_fit_data_is_atomic(tmp_path: Path) -> None:
    p = tmp_path / "d" / "x.npz"
    sha = save_fit_data(p, {"a": np.arange(3)})
    assert len(sha) == 64 and np.load(p)["a"].tolist() == [0, 1, 2]
    with pytest.raises(CalibrationError, match="object arrays"):
        save_fit_data(p, {"a": np.array([{}], dtype=object)})
    assert np.load(p)["a"].tolist() == [0, 1, 2]
    assert os.listdir(tmp_path / "d") == ["x.npz"]


# ------------------------------------------------------------------------------------------- file vs fit data
def _saved(tmp_path: Path) -> tuple[Path, dict[str, Any]]:
    path, cal = make_calibration(tmp_path)
    save_calibration(path, cal)
    return path, json.loads(path.read_text())


_NAMES = [n.value for n in TransformName]


@given(name=st.sampled_from(_NAMES), axis=st.integers(0, 2), delta=st.floats(1e-5, 0.05) | st.floats(-0.05, -1e-5))
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_a_transform_edited_after_its_fit_is_refused(tmp_path: Path, name: str, axis: int, delta: float) -> None:
    """A hand edit or a mis-merge of a transform's xyz (1 cm moves the cut 1 cm, and the workspace box moves
    with the task frame, so nothing else would catch it): refused, naming the transform and its fit data."""
    path, doc = _saved(tmp_path)
    doc[name]["xyz"][axis] += delta
    path.write_text(json.dumps(doc))
    with pytest.raises(CalibrationMalformed) as ei:
        load(path)
    msg = str(ei.value)
    assert "is not the fitted one" in msg and "tolerance 1e-06" in msg, msg
    assert f"{name}:" in msg or "T_flange_tcp matrix" in msg, msg  # the tool: its own fit and the task's


def test_an_unedited_file_matches_its_fit_data(tmp_path: Path) -> None:
    path, doc = _saved(tmp_path)
    doc["T_base_camera"]["xyz"][0] += 1e-8  # far below the tolerance: the file's text rounding
    path.write_text(json.dumps(doc))
    cal = load(path)  # taken, and as the file says it (not the fit data's value: 1e-8 off it, seen here)
    assert cal.T_base_camera.matrix[:3, 3].tolist() == pytest.approx(doc["T_base_camera"]["xyz"], abs=1e-12)


def test_a_task_frame_touched_with_another_tool_is_refused(tmp_path: Path) -> None:
    """The tool re-fitted after the task frame was touched with the earlier one: the task frame is not valid
    for the new tool (the marks were located with the old tip)."""
    path, doc = _saved(tmp_path)
    task_npz = data_dir(path) / "task.npz"
    arrays = dict(np.load(task_npz))
    arrays["T_flange_tcp"] = arrays["T_flange_tcp"].copy()
    arrays["T_flange_tcp"][2, 3] += 0.002  # the earlier pivot's tip, 2 mm off
    doc["T_base_task"]["data_sha256"] = save_fit_data(task_npz, arrays)
    path.write_text(json.dumps(doc))
    with pytest.raises(CalibrationMalformed, match=r"T_base_task: the file's T_flange_tcp matrix .* is not the fitted"):
        load(path)


def test_fit_data_without_the_fitted_transform_is_refused(tmp_path: Path) -> None:
    path, doc = _saved(tmp_path)
    npz = data_dir(path) / "handeye.npz"
    arrays = {k: v for k, v in np.load(npz).items() if k != "T_base_camera"}
    doc["T_base_camera"]["data_sha256"] = save_fit_data(npz, arrays)
    path.write_text(json.dumps(doc))
    with pytest.raises(CalibrationMalformed, match=r"holds none of \['T_base_camera'\] \(the fitted T_base_camera"):
        load(path)


@pytest.mark.parametrize(
    ("name", "xyz", "reach"),
    [
        ("T_flange_tcp", [0.0, 0.0, 150.0], "reaches 150.000 m, beyond 0.5 m"),  # the tool in millimetres
        ("T_base_camera", [400.0, -300.0, 600.0], "beyond 3.0 m"),
        ("T_base_task", [0.0, 3.5, 0.0], "reaches 3.500 m, beyond 3.0 m"),
    ],
)
def test_a_translation_beyond_reach_is_refused(tmp_path: Path, name: str, xyz: list[float], reach: str) -> None:
    path, doc = _saved(tmp_path)
    doc[name]["xyz"] = xyz
    path.write_text(json.dumps(doc))
    with pytest.raises(CalibrationMalformed, match="written in millimetres") as ei:
        load(path, verify_data=False)
    assert f"{name}.xyz" in str(ei.value) and reach in str(ei.value), str(ei.value)


@given(v=st.floats(min_value=0.0, max_value=1.7e308, allow_nan=False), n=st.integers(1, 5))
@settings(max_examples=60)
def test_residuals_of_any_finite_size_summarise_without_overflow(v: float, n: int) -> None:
    """A hand-edited file's per-point residual may be any finite number: its RMS is computed without overflow
    (it was inf, with a RuntimeWarning, for values above ~1e154) and equals the points' own."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        r = Residuals.from_per_point(np.full(n, v))
        assert r.rms == pytest.approx(v, rel=1e-12) and r.max == v and np.isfinite(r.rms)
        if v > 1e-6:  # (below, half the RMS is within the check's 1e-9 m tolerance)
            with pytest.raises(CalibrationError, match="rms .* does not match per_point"):
                Residuals(per_point=np.full(n, v), rms=v / 2.0, max=v)
