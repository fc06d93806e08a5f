"""The calibration workbook's part files (``<stem>.data/parts/*.json``) read back: a damaged part — any leaf
replaced, any bytes — is a ``CalibrationError`` naming the part ("redo it"), never a traceback in
``cautery calibrate``; a valid one round-trips exactly."""

from __future__ import annotations

import copy
import json
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from calibration import CalibrationError, TransformName
from runtime.calibration_routines.workbook import CalibrationWorkbook
from tests.test_calibration_file import make_calibration

_leaf = st.none() | st.booleans() | st.integers(-3, 3) | st.floats(allow_nan=True) | st.text(max_size=4)
_json = st.recursive(_leaf, lambda x: st.lists(x, max_size=3) | st.dictionaries(st.text(max_size=4), x, max_size=3),
                     max_leaves=10)  # fmt: skip


@pytest.fixture(scope="module")
def book(tmp_path_factory: pytest.TempPathFactory) -> tuple[CalibrationWorkbook, dict[str, Any]]:
    """A workbook holding every part of a valid calibration, and each part's JSON document."""
    folder = tmp_path_factory.mktemp("wb")
    _, cal = make_calibration(folder)
    wb = CalibrationWorkbook(folder / "cell.json", "cell", "med7")
    wb.put_camera(cal.camera)
    for t in cal.transforms():
        wb.put_transform(t)
    docs = {p.stem: json.loads(p.read_text()) for p in wb.parts.glob("*.json")}
    return wb, docs


def _paths(doc: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    if isinstance(doc, dict):
        return [p for k, v in doc.items() for p in _paths(v, (*prefix, k))] or [prefix]
    if isinstance(doc, list):
        return [p for i, v in enumerate(doc) for p in _paths(v, (*prefix, i))] or [prefix]
    return [prefix]


def _read(wb: CalibrationWorkbook, part: str) -> Any:
    return wb.camera() if part == "camera" else wb.transform(TransformName(part))


def test_parts_round_trip(book: tuple[CalibrationWorkbook, dict[str, Any]]) -> None:
    wb, docs = book
    assert set(docs) == {"camera", "T_base_camera", "T_flange_tcp", "T_base_task"}
    assert wb.missing() == []
    t = wb.transform(TransformName.T_BASE_TASK)
    assert t is not None and np.asarray(docs["T_base_task"]["matrix"]).tolist() == t.matrix.tolist()


@given(data=st.data())
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_a_damaged_part_reads_back_or_is_refused(book: tuple[CalibrationWorkbook, dict[str, Any]], data: Any) -> None:
    wb, docs = book
    part = data.draw(st.sampled_from(sorted(docs)))
    doc = copy.deepcopy(docs[part])
    path = data.draw(st.sampled_from(_paths(doc)))
    value = data.draw(_json)
    if path:
        node = doc
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value
    else:
        doc = value
    f = wb.parts / f"{part}.json"
    original = f.read_bytes()
    try:
        f.write_text(json.dumps(doc))
        try:
            _read(wb, part)
            wb.missing()
        except CalibrationError as e:
            assert f"{part}.json" in str(e) and "redo it" in str(e)
    finally:
        f.write_bytes(original)


@pytest.mark.parametrize(
    "part, path, value",
    [
        ("camera", ("depth_scale",), "0.0001"),
        ("camera", ("intrinsics", 0, "fy"), True),
        ("camera", ("intrinsics", 0, "height"), 480.9),
        ("camera", ("intrinsics", 0, "coeffs", 0), "0"),
        ("T_base_task", ("matrix", 0, 3), "0.1"),
        ("T_base_task", ("residuals", "rms"), True),
        ("T_flange_tcp", ("bounds", "max"), "0.001"),
    ],
)
def test_a_number_written_as_text_or_a_bool_is_a_malformed_part(
    book: tuple[CalibrationWorkbook, dict[str, Any]], part: str, path: tuple[Any, ...], value: object
) -> None:
    """float() and numpy parse "0.0001" and take true for 1.0 (a focal length of 1 px): a hand-edited part
    must be refused, not read as some other number."""
    wb, docs = book
    doc = copy.deepcopy(docs[part])
    node = doc
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    f = wb.parts / f"{part}.json"
    original = f.read_bytes()
    try:
        f.write_text(json.dumps(doc))
        with pytest.raises(CalibrationError, match="malformed: expected (a number|an integer)"):
            _read(wb, part)
    finally:
        f.write_bytes(original)


@given(raw=st.binary(max_size=40), part=st.sampled_from(["camera", "T_base_task", "T_flange_tcp"]))
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_a_part_of_any_bytes_is_refused(
    book: tuple[CalibrationWorkbook, dict[str, Any]], raw: bytes, part: str
) -> None:
    wb, _ = book
    f = wb.parts / f"{part}.json"
    original = f.read_bytes()
    try:
        f.write_bytes(raw)
        with pytest.raises(CalibrationError, match="malformed: .*redo it"):
            _read(wb, part)
            wb.missing()
    finally:
        f.write_bytes(original)
