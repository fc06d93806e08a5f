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
    """A workbook holding every part of a valid calibration, that calibration written to its file, and the
    file loaded back (what the runtime compares the parts with)."""
    from calibration import save_calibration
    from tests.test_calibration_file import load

    folder.mkdir(parents=True, exist_ok=True)
    path, cal = make_calibration(folder)
    save_calibration(path, cal)
    wb = CalibrationWorkbook(path, "cell", "med7")
    wb.put_camera(cal.camera)
    for t in cal.transforms():
        wb.put_transform(t)
    return wb, load(path)


def _redo(wb: CalibrationWorkbook, held: Any, hours: float) -> Any:
    """``held`` fitted again ``hours`` after (or, negative, before) its date: new fit data in a file of its own."""
    from dataclasses import replace
    from datetime import timedelta

    from calibration import save_fit_data

    data = wb.new_fit_data_path(held.name)
    sha = save_fit_data(data, {"points": np.full((3, 3), hours)})
    part = replace(held, date=held.date + timedelta(hours=hours), data_path=data, data_sha256=sha)
    wb.put_transform(part)
    return part


def test_pending_is_empty_while_the_file_holds_every_part_and_names_each_step_redone_since(tmp_path: Any) -> None:
    """The runtime refuses a calibration file whose workbook holds a step redone since it was written
    (``runtime.cell``); this is what it goes by."""
    from dataclasses import replace
    from datetime import timedelta

    wb, cal = _written_book(tmp_path / "a")
    assert wb.pending(cal) == [] and wb.missing() == []
    # the pivot redone: new fit data in a file of its own, a later date; the task frame is now stale
    _redo(wb, cal.T_flange_tcp, 1.0)
    pending = wb.pending(cal)
    assert any(m.startswith("T_flange_tcp refitted ") for m in pending), pending
    assert pending[-1].startswith("to finish: ") and "T_base_task again" in pending[-1], pending
    assert not any(m.startswith(("T_base_camera", "T_base_task refitted", "camera")) for m in pending), pending
    # the same fit data under a later date is a redone step too
    wb2, cal2 = _written_book(tmp_path / "b")
    wb2.put_transform(replace(cal2.T_base_camera, date=cal2.T_base_camera.date + timedelta(seconds=1)))
    assert wb2.pending(cal2)[0].startswith("T_base_camera refitted ")
    assert wb2.pending(cal2)[-1] == "every part is there but the file was not rewritten: run the last step again"
    # camera intrinsics other than the file's (a focal length re-read)
    wb3, cal3 = _written_book(tmp_path / "c")
    i = cal3.camera.intrinsics[0]
    wb3.put_camera(replace(cal3.camera, intrinsics=(replace(i, fx=i.fx + 1.0),)))
    assert wb3.pending(cal3)[0].startswith("camera intrinsics differ from the file's ")


def test_parts_older_than_the_file_are_not_a_step_redone_and_their_folder_is_named(tmp_path: Any) -> None:
    """An older fit in the parts (the file restored from a newer copy, or copied onto another calibration's
    parts) is not "to finish": the advice to rewrite the file from the parts would replace the file with older
    fits. The folder is named instead."""
    wb, cal = _written_book(tmp_path)
    _redo(wb, cal.T_base_task, -24.0)
    pending = wb.pending(cal)
    assert len(pending) == 1 and "holds a T_base_task fit of " in pending[0], pending
    assert f"clear {wb.parts}" in pending[0] and "to finish" not in pending[0] and "refitted" not in pending[0]


def test_the_same_intrinsics_in_another_order_are_the_files(tmp_path: Any) -> None:
    """The camera part lists its resolutions in another order than the file (a part written by hand or by
    another version): the same intrinsics, not a camera re-read."""
    wb, cal = _written_book(tmp_path)
    part = wb.parts / "camera.json"
    doc = json.loads(part.read_text())
    assert len(doc["intrinsics"]) == 2
    doc["intrinsics"].reverse()
    part.write_text(json.dumps(doc))
    assert wb.camera() is not None and wb.camera().intrinsics != cal.camera.intrinsics  # type: ignore[union-attr]
    assert wb.pending(cal) == []


def test_the_cell_refuses_a_file_being_redone_unless_a_calibration_step_opens_it(tmp_path: Any) -> None:
    """``runtime.cell._real_frames`` (every cell with a calibration file): the file being redone is refused
    with the step and what finishes it, opened for ``calibrating``; a copy renamed to another suffix is
    judged by the same parts (they lie beside it, by its stem)."""
    import shutil

    from runtime.cell import CellError, _real_frames
    from runtime.cell_config import cell_config_from_dict, load_cell_config
    from tests.test_calibration_file import SERIAL

    wb, cal = _written_book(tmp_path)
    renamed = shutil.copy(wb.out, wb.out.with_suffix(".cal"))

    def config(file: Any) -> Any:
        data = load_cell_config("sim").model_dump(mode="json")
        data["name"] = "bench1"
        data["calibration"] = {"file": str(file), "max_age_days": 3650}
        return cell_config_from_dict(data)

    for file in (wb.out, renamed):
        assert _real_frames(config(file), SERIAL).source == str(file)
    _redo(wb, cal.T_flange_tcp, 1.0)
    for file in (wb.out, renamed):
        with pytest.raises(CellError, match=r"is being redone and is not rewritten yet — T_flange_tcp refitted .*"
                                            r"to finish: T_base_task again"):  # fmt: skip
            _real_frames(config(file), SERIAL)
        frames = _real_frames(config(file), SERIAL, calibrating=True)
        assert np.array_equal(frames.T_flange_tcp, cal.T_flange_tcp.matrix)  # the file's, not the new part's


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
