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


def _written_book(folder: Any) -> tuple[CalibrationWorkbook, Any]:
    """A workbook holding every part of a valid calibration, and that calibration written to its file."""
    from calibration import save_calibration

    path, cal = make_calibration(folder)
    save_calibration(path, cal)
    wb = CalibrationWorkbook(path, "cell", "med7")
    wb.put_camera(cal.camera)
    for t in cal.transforms():
        wb.put_transform(t)
    return wb, cal


def test_pending_is_empty_while_the_file_holds_every_part_and_names_each_step_redone_since(tmp_path: Any) -> None:
    """The runtime refuses a calibration file whose workbook holds a step redone since it was written
    (``runtime.cell``); this is what it goes by."""
    from dataclasses import replace
    from datetime import timedelta

    from calibration import save_fit_data

    wb, cal = _written_book(tmp_path)
    assert wb.pending(cal) == [] and wb.missing() == []
    # the pivot redone: new fit data in a file of its own, a later date; the task frame is now stale
    new_data = wb.new_fit_data_path(TransformName.T_FLANGE_TCP)
    sha = save_fit_data(new_data, {"points": np.ones((3, 3))})
    tool = replace(cal.T_flange_tcp, date=cal.T_flange_tcp.date + timedelta(hours=1), data_path=new_data,
                   data_sha256=sha)  # fmt: skip
    wb.put_transform(tool)
    pending = wb.pending(cal)
    assert any(m.startswith("T_flange_tcp refitted ") for m in pending), pending
    assert pending[-1].startswith("to finish: ") and "T_base_task again" in pending[-1], pending
    assert not any(m.startswith(("T_base_camera", "T_base_task refitted", "camera")) for m in pending), pending
    # the same fit data under another date is a redone step too
    wb2, cal2 = _written_book(tmp_path / "b")
    wb2.put_transform(replace(cal2.T_base_camera, date=cal2.T_base_camera.date + timedelta(seconds=1)))
    assert wb2.pending(cal2)[0].startswith("T_base_camera refitted ")
    assert wb2.pending(cal2)[-1] == "every part is there but the file was not rewritten: run the last step again"
    # new camera intrinsics (another resolution merged in)
    wb3, cal3 = _written_book(tmp_path / "c")
    i = cal3.camera.intrinsics[0]
    wb3.put_camera(replace(cal3.camera, intrinsics=(replace(i, width=640, height=360),)))
    assert wb3.pending(cal3)[0].startswith("camera intrinsics re-read ")


def test_a_new_fit_never_writes_over_the_data_of_another(tmp_path: Any) -> None:
    """Each fit's data go to a file of their own, even two fits stamped with the same time."""
    from datetime import datetime, timezone

    from calibration import save_fit_data

    wb = CalibrationWorkbook(tmp_path / "cell.json", "cell", "med7")
    now = datetime(2026, 12, 25, 3, 4, 5, 678901, tzinfo=timezone.utc)
    first = wb.new_fit_data_path(TransformName.T_FLANGE_TCP, now)
    assert first == wb.data / "pivot-20261225T030405.678901Z.npz"
    save_fit_data(first, {"a": np.zeros(2)})
    before = first.read_bytes()
    second = wb.new_fit_data_path(TransformName.T_FLANGE_TCP, now)
    assert second != first and not second.exists()
    save_fit_data(second, {"a": np.ones(2)})
    assert first.read_bytes() == before
    assert wb.new_fit_data_path(TransformName.T_BASE_TASK, now).name.startswith("task-20261225T030405")
