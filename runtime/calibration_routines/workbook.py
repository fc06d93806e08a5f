"""The calibration workbook: parts of a calibration kept beside the file until all of them exist.

``cautery calibrate intrinsics|handeye|pivot|task`` each fit one part, at different times (the operator may
redo one). The file format holds all of them at once, so each part is kept as JSON in
``<file stem>.data/parts/<part>.json`` (its fit data ``.npz`` beside, in ``<file stem>.data/``) and the
calibration file is (re)written by :meth:`CalibrationWorkbook.write` whenever every part is there — through
``calibration.save_calibration``, which validates what it writes.

Dependencies: the task frame is touched with the calibrated tool, so its part records the sha256 of the tool
part it used; if the pivot is redone afterwards the task frame must be redone too (refused otherwise).
Camera intrinsics are merged per resolution (another serial or depth scale is refused).

Every fit writes its data to a file of its own (``<step>-<UTC time>.npz``), never over the data the calibration
file in use pins by sha256: while a redone step waits for the steps that depend on it (a pivot redone, the task
frame not yet), the file on disk stays loadable, so the cell opens for the rest of the calibration. A cell opened
for anything else refuses such a file while the workbook holds parts it does not (:meth:`pending`): the file no
longer says what was last measured.
"""

from __future__ import annotations

import hashlib
import json
import math
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from calibration import (
    CalibratedTransform,
    Calibration,
    CalibrationError,
    CalibrationMethod,
    CalibrationMismatch,
    CameraCalibration,
    DistortionModel,
    ResidualBounds,
    Residuals,
    StreamIntrinsics,
    TransformName,
    data_dir,
    save_calibration,
)
from calibration.calibration_file import file_sha256
from runtime.calibration_routines.errors import CalibrationIncomplete
from safety.numeric import real_array

__all__ = ["PART_COMMAND", "CalibrationWorkbook", "sim_truth_record"]

PART_COMMAND: dict[str, str] = {
    "camera": "cautery calibrate intrinsics",
    TransformName.T_BASE_CAMERA.value: "cautery calibrate handeye",
    TransformName.T_FLANGE_TCP.value: "cautery calibrate pivot",
    TransformName.T_BASE_TASK.value: "cautery calibrate task",
}
"""The command that produces each part."""

_FIT_DATA = {
    TransformName.T_BASE_CAMERA: "handeye",
    TransformName.T_FLANGE_TCP: "pivot",
    TransformName.T_BASE_TASK: "task",
}
"""The stem of each fit's data file (``<stem>-<UTC time>.npz``)."""


def _real(v: object) -> float:
    """A JSON number as a float; text (``"0.5"``), a bool or null is a malformed part (TypeError)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise TypeError(f"expected a number, found {v!r}")
    return float(v)


def _int(v: object) -> int:
    """A JSON integer; ``480.9``, ``"480"`` or a bool is a malformed part (TypeError)."""
    if isinstance(v, bool) or not isinstance(v, int):
        raise TypeError(f"expected an integer, found {v!r}")
    return v


def _reals(v: object) -> np.ndarray:
    """A JSON array (nested) of numbers as float64; any text, bool or null in it is a malformed part."""
    a = real_array(v)
    if a is None or a.ndim == 0:
        raise TypeError(f"expected a number in every entry of an array, found {v!r}")
    return a


def _atomic_json(path: Path, doc: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    tmp.replace(path)


def sim_truth_record(seed: int, perturb_frames: bool) -> dict[str, Any]:
    """The sim truth a sim cell's calibration parts are measured in, as :meth:`CalibrationWorkbook.sim_truth`
    holds it: ``{"seed": int, "perturb_frames": bool}`` (``sim.seed`` and ``sim.perturb_frames`` draw the TRUE
    frames)."""
    return {"seed": int(seed), "perturb_frames": bool(perturb_frames)}


class CalibrationWorkbook:
    """Parts of one cell's calibration file ``out`` (``.json``).

    Args:
        out: the calibration file to (re)write.
        cell: the cell's name; robot_model: ``"med7"`` / ``"med14"``.
    """

    def __init__(self, out: str | Path, cell: str, robot_model: str) -> None:
        self.out = Path(out)
        if self.out.suffix != ".json":
            raise CalibrationError(f"calibration file must end in .json, got {str(self.out)!r}")
        self.cell = cell
        self.robot_model = robot_model
        self.data = data_dir(self.out)
        self.parts = self.data / "parts"

    def new_fit_data_path(self, name: TransformName, now: datetime | None = None) -> Path:
        """A file for the data of a new fit of ``name``: ``<stem>.data/<step>-<UTC time, µs>.npz`` (``now``,
        default the clock), one that does not exist yet — the data a written calibration file pins are never
        replaced (a redone step would otherwise break the file's sha256 before the file is rewritten)."""
        t = (now or datetime.now(timezone.utc)).astimezone(timezone.utc)
        base = f"{_FIT_DATA[name]}-{t.strftime('%Y%m%dT%H%M%S.%fZ')}"
        path = self.data / f"{base}.npz"
        k = 1
        while path.exists():
            path = self.data / f"{base}-{k}.npz"
            k += 1
        return path

    def _part(self, name: str) -> Path:
        return self.parts / f"{name}.json"

    # ------------------------------------------------------------------------------------------ sim truth
    def sim_truth(self) -> dict[str, Any] | None:
        """The sim truth the parts were measured in — ``{"seed": int, "perturb_frames": bool}`` (a sim cell's
        session keeps it, ``parts/sim.json``) — or None (a real cell's parts).

        Raises:
            CalibrationError: the part is not such a JSON object (named, with what to do).
        """
        path = self._part("sim")
        if not path.is_file():
            return None
        try:
            held = json.loads(path.read_text())
        except ValueError as e:  # JSON or UTF-8
            raise CalibrationError(f"calibration part {str(path)!r} is malformed: {e}; redo it") from e
        if (
            not isinstance(held, dict)
            or set(held) != {"seed", "perturb_frames"}
            or type(held["seed"]) is not int
            or type(held["perturb_frames"]) is not bool
        ):
            raise CalibrationError(
                f"calibration part {str(path)!r} must hold {{'seed': int, 'perturb_frames': bool}}, got "
                f"{held!r}; redo the calibration"
            )
        return held

    def put_sim_truth(self, seed: int, perturb_frames: bool) -> None:
        """Keep the sim truth of this session's parts (see :meth:`sim_truth`)."""
        path = self._part("sim")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(sim_truth_record(seed, perturb_frames)) + "\n")

    # ------------------------------------------------------------------------------------------ camera
    def put_camera(self, camera: CameraCalibration) -> CameraCalibration:
        """Record the camera; intrinsics merged per resolution with those already held.

        Raises:
            CalibrationMismatch: another serial or depth scale than the one held.
        """
        held = self.camera()
        intr: dict[tuple[int, int], StreamIntrinsics] = {}
        if held is not None:
            if held.serial != camera.serial:
                raise CalibrationMismatch("camera serial", held.serial, camera.serial)
            if not math.isclose(held.depth_scale, camera.depth_scale, rel_tol=1e-9):
                raise CalibrationMismatch("depth scale", held.depth_scale, camera.depth_scale)
            intr = {(i.width, i.height): i for i in held.intrinsics}
        for i in camera.intrinsics:
            intr[(i.width, i.height)] = i
        merged = CameraCalibration(
            serial=camera.serial, depth_scale=camera.depth_scale, intrinsics=tuple(intr.values())
        )
        doc = {
            "serial": merged.serial,
            "depth_scale": merged.depth_scale,
            "intrinsics": [
                {
                    "width": i.width,
                    "height": i.height,
                    "fx": i.fx,
                    "fy": i.fy,
                    "ppx": i.ppx,
                    "ppy": i.ppy,
                    "model": i.model.value,
                    "coeffs": list(i.coeffs),
                }
                for i in merged.intrinsics
            ],
        }
        _atomic_json(self._part("camera"), doc)
        return merged

    def camera(self) -> CameraCalibration | None:
        """The camera part, or None."""
        p = self._part("camera")
        if not p.is_file():
            return None
        try:
            d = json.loads(p.read_text())
            if not isinstance(d, dict):
                raise TypeError(f"expected a JSON object, found {type(d).__name__}")
            return CameraCalibration(
                serial=str(d["serial"]),
                depth_scale=_real(d["depth_scale"]),
                intrinsics=tuple(
                    StreamIntrinsics(
                        width=_int(i["width"]),
                        height=_int(i["height"]),
                        fx=_real(i["fx"]),
                        fy=_real(i["fy"]),
                        ppx=_real(i["ppx"]),
                        ppy=_real(i["ppy"]),
                        model=DistortionModel(i["model"]),
                        coeffs=tuple(_real(c) for c in i["coeffs"]),  # type: ignore[arg-type]
                    )
                    for i in d["intrinsics"]
                ),
            )
        except (KeyError, TypeError, ValueError, CalibrationError) as e:  # a value a part may not hold, too
            raise CalibrationError(f"calibration part {str(p)!r} is malformed: {e}; redo it") from e

    # -------------------------------------------------------------------------------------- transforms
    def put_transform(self, t: CalibratedTransform) -> None:
        """Record a fitted transform (its fit data must already be under ``<stem>.data/``)."""
        doc: dict[str, Any] = {
            "name": t.name.value,
            "matrix": np.asarray(t.matrix).tolist(),
            "method": t.method.value,
            "date": t.date.isoformat(),
            "residuals": {"per_point": t.residuals.per_point.tolist(), "rms": t.residuals.rms, "max": t.residuals.max},
            "bounds": {"rms": t.bounds.rms, "max": t.bounds.max},
            "data": t.data_path.resolve().relative_to(self.data.resolve()).as_posix(),
            "data_sha256": t.data_sha256,
        }
        if t.name is TransformName.T_BASE_TASK:
            tool = self._part(TransformName.T_FLANGE_TCP.value)
            if not tool.is_file():
                raise CalibrationIncomplete([f"the tool ({PART_COMMAND[TransformName.T_FLANGE_TCP.value]}) first"])
            doc["tool_part_sha256"] = file_sha256(tool)
        _atomic_json(self._part(t.name.value), doc)

    def transform(self, name: TransformName) -> CalibratedTransform | None:
        """The part ``name``, or None."""
        p = self._part(name.value)
        if not p.is_file():
            return None
        try:
            d = json.loads(p.read_text())
            if not isinstance(d, dict) or not isinstance(d.get("residuals"), dict):
                raise TypeError("expected a JSON object with a 'residuals' object")
            r = d["residuals"]
            return CalibratedTransform(
                name=TransformName(d["name"]),
                matrix=_reals(d["matrix"]),
                method=CalibrationMethod(d["method"]),
                date=datetime.fromisoformat(d["date"]),
                residuals=Residuals(per_point=_reals(r["per_point"]), rms=_real(r["rms"]), max=_real(r["max"])),
                bounds=ResidualBounds(rms=_real(d["bounds"]["rms"]), max=_real(d["bounds"]["max"])),
                data_path=self.data / str(d["data"]),
                data_sha256=str(d["data_sha256"]),
            )
        except (KeyError, TypeError, ValueError, CalibrationError) as e:  # a value a part may not hold, too
            raise CalibrationError(f"calibration part {str(p)!r} is malformed: {e}; redo it") from e

    def _task_tool_sha(self) -> str | None:
        p = self._part(TransformName.T_BASE_TASK.value)
        if not p.is_file():
            return None
        try:
            d = json.loads(p.read_text())
            return str(d["tool_part_sha256"]) if isinstance(d, dict) and "tool_part_sha256" in d else "None"
        except (UnicodeDecodeError, ValueError) as e:
            raise CalibrationError(f"calibration part {str(p)!r} is malformed: {e}; redo it") from e

    # ------------------------------------------------------------------------------------------- file
    def missing(self) -> list[str]:
        """What is still to do, each with its command (empty when the file can be written)."""
        out = []
        if self.camera() is None:
            out.append(f"camera intrinsics ({PART_COMMAND['camera']})")
        for name in TransformName:
            if self.transform(name) is None:
                out.append(f"{name.value} ({PART_COMMAND[name.value]})")
        tool = self._part(TransformName.T_FLANGE_TCP.value)
        task_sha = self._task_tool_sha()
        if tool.is_file() and task_sha is not None and task_sha != file_sha256(tool):
            out.append(f"T_base_task again: the tool was recalibrated since ({PART_COMMAND['T_base_task']})")
        return out

    def pending(self, written: Calibration) -> list[str]:
        """Why the calibration file ``written`` (loaded from :attr:`out`) is not what the workbook holds, with
        what to do; empty when the file says what was last measured.

        * a step redone since the file was written (its part is dated after the file's transform), then what is
          still to do to finish (e.g. the task frame again after the pivot), with the commands;
        * a part that differs from the file's but is not newer (parts of another calibration, e.g. an older
          file restored over newer parts): the parts folder is named, to be cleared or the step redone;
        * camera intrinsics that differ from the file's (compared per resolution; parts hold no date).

        A part that is missing is not a step redone: the file still holds the last fit.

        Raises:
            CalibrationError: a part is malformed (names it: "redo it").
            OSError: the parts cannot be read.
        """
        out = []
        camera = self.camera()
        if camera is not None:
            mine = {(i.width, i.height): i for i in camera.intrinsics}
            theirs = {(i.width, i.height): i for i in written.camera.intrinsics}
            same = (camera.serial, camera.depth_scale) == (written.camera.serial, written.camera.depth_scale)
            if not same or mine != theirs:
                out.append(f"camera intrinsics differ from the file's ({self._part('camera')})")
        redone = False
        for name in TransformName:
            part = self.transform(name)
            held: CalibratedTransform = getattr(written, name.value)
            if part is None or (part.data_sha256 == held.data_sha256 and part.date == held.date):
                continue
            if part.date > held.date:
                redone = True
                out.append(f"{name.value} refitted {part.date.isoformat()} ({self._part(name.value)})")
            else:
                out.append(
                    f"{self._part(name.value)} holds a {name.value} fit of {part.date.isoformat()}, not the file's "
                    f"of {held.date.isoformat()}: parts of another calibration (clear {self.parts} or redo the step)"
                )
        if redone:
            todo = self.missing()
            out.append(
                "to finish: " + "; ".join(todo)
                if todo
                else "every part is there but the file was not rewritten: run the last step again"
            )
        return out

    def assemble(self) -> Calibration:
        """The full :class:`Calibration` from the parts; :class:`CalibrationIncomplete` listing what is missing."""
        todo = self.missing()
        if todo:
            raise CalibrationIncomplete(todo)
        camera = self.camera()
        cam_t, tool_t, task_t = (self.transform(n) for n in TransformName)
        assert camera is not None and cam_t is not None and tool_t is not None and task_t is not None
        return Calibration(
            cell=self.cell,
            robot_model=self.robot_model,
            camera=camera,
            T_base_camera=cam_t,
            T_flange_tcp=tool_t,
            T_base_task=task_t,
        )

    def write(self) -> Path:
        """Assemble and write the calibration file (validated, atomic); returns its path."""
        save_calibration(self.out, self.assemble())
        return self.out

    def digest(self) -> str:
        """sha256 of the written calibration file."""
        return hashlib.sha256(self.out.read_bytes()).hexdigest()
