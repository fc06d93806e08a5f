"""The calibration file: one validated, versioned JSON document per cell, with its fit data beside it.

Layout (``format_version`` 1; SI units; unknown fields are refused; NaN/inf refused)::

    {
      "format_version": 1,
      "cell": "sim",
      "robot_model": "med7",
      "camera": {"serial": "...", "depth_scale": 0.0001,
                 "intrinsics": [{"width": 848, "height": 480, "fx": .., "fy": .., "ppx": .., "ppy": ..,
                                 "model": "brown_conrady", "coeffs": [k1, k2, p1, p2, k3]}]},
      "T_base_camera": {"xyz": [x, y, z], "quat_xyzw": [qx, qy, qz, qw],
                        "method": "sphere_registration", "date": "2025-01-01T12:00:00+00:00",
                        "residuals": {"rms": .., "max": .., "per_point": [..]},
                        "bounds": {"rms": .., "max": ..},
                        "data": "sim.data/handeye-20250101T120000.000000Z.npz", "data_sha256": "<64 hex>"},
      "T_flange_tcp": {...}, "T_base_task": {...}
    }

``T_a_b`` maps frame-b coordinates to frame a; ``xyz`` [m], quaternion ``(x, y, z, w)``; residuals and bounds
[m]. ``data`` is relative to the file's folder (kept beside it: ``<file stem>.data/``), and its sha256 is
checked on load. JSON, not YAML: no implicit typing, exact float round trip.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import tempfile
from collections.abc import Mapping
from datetime import datetime, timedelta, timezone
from pathlib import Path, PurePosixPath
from typing import Annotated, Any

import numpy as np
from pydantic import (
    AwareDatetime,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from calibration.calibration import (
    CalibratedTransform,
    Calibration,
    CalibrationMethod,
    CameraCalibration,
    DistortionModel,
    StreamIntrinsics,
    TransformName,
)
from calibration.errors import CalibrationError, CalibrationMalformed, CalibrationMissing
from calibration.residuals import ResidualBounds, Residuals
from calibration.transform import from_xyz_quat, to_xyz_quat

__all__ = [
    "FORMAT_VERSION",
    "BOUND_CEILING",
    "data_dir",
    "file_sha256",
    "save_fit_data",
    "parse_calibration",
    "calibration_to_json",
    "load_calibration",
    "save_calibration",
    "check_fit_data",
    "REACH",
    "FIT_MATCH_TOL",
]

FORMAT_VERSION = 1
REACH = {
    TransformName.T_BASE_CAMERA: 3.0,
    TransformName.T_BASE_TASK: 3.0,
    TransformName.T_FLANGE_TCP: 0.5,
}
"""The farthest each transform's translation may reach [m]: a camera or a task frame beyond 3 m of the arm's
base (an LBR Med reaches 0.8–0.82 m), or a tool tip beyond 0.5 m of the flange, is a file written in millimetres
or mis-edited — refused rather than moved to."""
FIT_MATCH_TOL = 1e-6
"""How closely a file's transform must equal the one its fit data holds [m, and for rotation-matrix entries]:
the file stores it as xyz + quaternion text (exact to ~1e-15); a hand edit or a mis-merge differs by far more."""
BOUND_CEILING = ResidualBounds(rms=5e-3, max=10e-3)
"""No file may declare looser residual bounds than these [m] (a file cannot vouch for itself)."""

_NAME = r"^[A-Za-z0-9_.-]+$"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class _Intrinsics(_Strict):
    width: int = Field(gt=0, le=10_000)
    height: int = Field(gt=0, le=10_000)
    fx: float = Field(gt=0)
    fy: float = Field(gt=0)
    ppx: float = Field(ge=0)
    ppy: float = Field(ge=0)
    model: DistortionModel
    coeffs: tuple[float, float, float, float, float]

    @model_validator(mode="after")
    def _pp(self) -> _Intrinsics:
        if self.ppx > self.width or self.ppy > self.height:
            raise ValueError(
                f"principal point ({self.ppx}, {self.ppy}) px outside the {self.width}x{self.height} image"
            )
        return self


class _Camera(_Strict):
    serial: str = Field(min_length=1, max_length=64, pattern=_NAME)
    depth_scale: float = Field(gt=0, lt=1)
    intrinsics: tuple[_Intrinsics, ...] = Field(min_length=1)

    @field_validator("intrinsics")
    @classmethod
    def _unique(cls, v: tuple[_Intrinsics, ...]) -> tuple[_Intrinsics, ...]:
        sizes = [(i.width, i.height) for i in v]
        if len(set(sizes)) != len(sizes):
            raise ValueError(f"duplicate resolutions {sizes}")
        return v


class _Residuals(_Strict):
    rms: float = Field(ge=0)
    max: float = Field(ge=0)
    per_point: tuple[Annotated[float, Field(ge=0)], ...] = Field(min_length=1)


class _Bounds(_Strict):
    rms: float = Field(gt=0, le=BOUND_CEILING.rms)
    max: float = Field(gt=0, le=BOUND_CEILING.max)

    @model_validator(mode="after")
    def _order(self) -> _Bounds:
        if self.max < self.rms:
            raise ValueError(f"bounds.max {self.max} m must be >= bounds.rms {self.rms} m")
        return self


class _Transform(_Strict):
    xyz: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float]
    method: CalibrationMethod
    date: AwareDatetime
    residuals: _Residuals
    bounds: _Bounds
    data: str = Field(min_length=1, max_length=255)
    data_sha256: str = Field(pattern=r"^[0-9a-f]{64}$")

    @field_validator("data")
    @classmethod
    def _relative(cls, v: str) -> str:
        p = PurePosixPath(v)
        if p.is_absolute() or ".." in p.parts or "\\" in v:
            raise ValueError(f"data path {v!r} must be relative to the calibration file, without '..'")
        return v


class _File(_Strict):
    format_version: int
    cell: str = Field(min_length=1, max_length=64, pattern=_NAME)
    robot_model: str = Field(min_length=1, max_length=32, pattern=_NAME)
    camera: _Camera
    T_base_camera: _Transform
    T_flange_tcp: _Transform
    T_base_task: _Transform

    @field_validator("format_version")
    @classmethod
    def _version(cls, v: int) -> int:
        if v != FORMAT_VERSION:
            raise ValueError(f"format_version {v} is not supported; this runtime reads {FORMAT_VERSION}")
        return v


def data_dir(path: str | Path) -> Path:
    """Folder holding the fit data of the calibration file ``path``: ``<stem>.data`` beside it."""
    p = Path(path)
    return p.with_name(p.stem + ".data")


def file_sha256(path: str | Path) -> str:
    """Lowercase hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _atomic_write(path: Path, payload: bytes) -> None:
    """Write ``payload`` to ``path`` atomically: temp file in the same folder, fsync, rename, fsync folder."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(payload)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    dfd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


def save_fit_data(path: str | Path, arrays: Mapping[str, Any]) -> str:
    """Write the arrays a fit used to an ``.npz`` file atomically; returns its sha256 (for the record).

    Args:
        path: destination, normally ``data_dir(calibration_file) / "<what>.npz"``.
        arrays: name → array (numeric or bool; no object arrays).
    """
    p = Path(path)
    if p.suffix != ".npz":
        raise CalibrationError(f"fit data must be an .npz file, got {str(p)!r}")
    clean: dict[str, np.ndarray[Any, Any]] = {}
    for k, v in arrays.items():
        a = np.asarray(v)
        if a.dtype == object:
            raise CalibrationError(f"fit data {k!r}: object arrays are not allowed (got dtype object)")
        clean[k] = a
    buf = io.BytesIO()
    np.savez(buf, **clean)  # type: ignore[arg-type]
    payload = buf.getvalue()
    _atomic_write(p, payload)
    return hashlib.sha256(payload).hexdigest()


def _format_errors(e: ValidationError) -> list[str]:
    out = []
    for err in e.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "<root>"
        shown = repr(err.get("input"))
        if len(shown) > 80:
            shown = shown[:77] + "..."
        out.append(f"{loc} = {shown}: {err['msg']}")
    return out


class _DuplicateKey(ValueError):
    def __init__(self, key: str) -> None:
        super().__init__(key)
        self.key = key


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """``json.loads`` object hook: the object as a dict, refusing a key written twice."""
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKey(k)
        out[k] = v
    return out


def parse_calibration(
    text: str | bytes, *, source: str | Path = "<text>", base_dir: str | Path = "."
) -> Calibration:
    """Validate a calibration document into a :class:`Calibration` (no file-system or validity checks).

    Args:
        text: the JSON document.
        source: its name in error messages.
        base_dir: folder the ``data`` paths are relative to (the file's folder).

    Raises:
        CalibrationMalformed: not JSON, schema violated (every bad field listed), or an inconsistent value
            (quaternion norm, residual summary not matching the per-point values, method not allowed, ...).
    """
    try:  # a key written twice: pydantic's JSON reader keeps the last one without a word
        json.loads(text, object_pairs_hook=_unique_keys)
    except _DuplicateKey as e:
        raise CalibrationMalformed(
            source, [f"the key {e.key!r} is written twice in one object; each key may appear once"]
        ) from e
    except (ValueError, RecursionError):  # not JSON (or not text): the validation below names it as ever
        pass
    try:
        m = _File.model_validate_json(text, strict=True)
    except ValidationError as e:
        raise CalibrationMalformed(source, _format_errors(e)) from e
    far = []
    for name in TransformName:
        xyz = getattr(m, name.value).xyz
        reach = math.sqrt(sum(v * v for v in xyz))
        if not reach <= REACH[name]:
            far.append(
                f"{name.value}.xyz {list(xyz)} reaches {reach:.3f} m, beyond {REACH[name]} m (metres expected; "
                "written in millimetres?)"
            )
    if far:
        raise CalibrationMalformed(source, far)
    base = Path(base_dir)
    try:
        camera = CameraCalibration(
            serial=m.camera.serial,
            depth_scale=m.camera.depth_scale,
            intrinsics=tuple(
                StreamIntrinsics(
                    width=i.width,
                    height=i.height,
                    fx=i.fx,
                    fy=i.fy,
                    ppx=i.ppx,
                    ppy=i.ppy,
                    model=i.model,
                    coeffs=i.coeffs,
                )
                for i in m.camera.intrinsics
            ),
        )
        transforms = {}
        for name in TransformName:
            t: _Transform = getattr(m, name.value)
            try:
                transforms[name.value] = CalibratedTransform(
                    name=name,
                    matrix=from_xyz_quat(t.xyz, t.quat_xyzw),
                    method=t.method,
                    date=t.date,
                    residuals=Residuals(
                        per_point=np.asarray(t.residuals.per_point), rms=t.residuals.rms, max=t.residuals.max
                    ),
                    bounds=ResidualBounds(rms=t.bounds.rms, max=t.bounds.max),
                    data_path=base / t.data,
                    data_sha256=t.data_sha256,
                )
            except CalibrationError as e:
                raise CalibrationError(f"{name.value}: {e}") from e
        return Calibration(cell=m.cell, robot_model=m.robot_model, camera=camera, **transforms)
    except CalibrationError as e:
        raise CalibrationMalformed(source, [str(e)]) from e


# What each transform's fit data holds of the fitted result: (the array's names, first found wins; the matrix it is
# part of; which part; required). The fit library's ``data_arrays`` write the first three kinds; the task-frame
# routine also records the final frame (after its fixture's offset) and the tool the marks were touched with.
_FITTED: dict[TransformName, tuple[tuple[tuple[str, ...], TransformName, str, bool], ...]] = {
    TransformName.T_BASE_CAMERA: ((("T_base_camera",), TransformName.T_BASE_CAMERA, "matrix", True),),
    TransformName.T_FLANGE_TCP: ((("tip_flange",), TransformName.T_FLANGE_TCP, "translation", True),),
    TransformName.T_BASE_TASK: (
        (("T_base_task_final", "T_base_task"), TransformName.T_BASE_TASK, "matrix", True),
        (("T_flange_tcp",), TransformName.T_FLANGE_TCP, "matrix", False),  # recorded by the routine
    ),
}


def check_fit_data(calibration: Calibration, source: str | Path) -> None:
    """Each transform of ``calibration`` must be the one its fit data (``.npz``, pinned by its sha256) holds:
    the file's values are what the arm moves with, the fit data is what was measured — a hand edit, a
    mis-merge, or a step re-run after another used it (the task frame touched with an earlier tool, where the
    fit data records that tool) would otherwise be believed.

    Raises:
        CalibrationMalformed: a fit data file that cannot be read, lacks the fitted array, or holds another
            value (naming the transform, the array, both values and the tolerance :data:`FIT_MATCH_TOL`).
    """
    problems: list[str] = []
    for t in calibration.transforms():
        try:
            with np.load(t.data_path, allow_pickle=False) as npz:
                names = set(npz.files)
                wanted = [k for keys, _, _, _ in _FITTED[t.name] for k in keys if k in names]
                arrays = {k: np.asarray(npz[k], dtype=np.float64) for k in wanted}
        except (OSError, ValueError, TypeError) as e:
            problems.append(f"{t.name.value}: fit data {str(t.data_path)!r} cannot be read as .npz: {e}")
            continue
        for keys, of, part, required in _FITTED[t.name]:
            M = getattr(calibration, of.value).matrix
            want = M[:3, 3] if part == "translation" else M
            key = next((k for k in keys if k in arrays), None)
            if key is None:
                if required:
                    problems.append(
                        f"{t.name.value}: fit data {str(t.data_path)!r} holds none of {list(keys)} (the fitted "
                        f"{of.value} {part}): the file's value cannot be checked against its fit"
                    )
                continue
            got = arrays[key]
            if got.shape != want.shape or not np.allclose(got, want, rtol=0.0, atol=FIT_MATCH_TOL):
                problems.append(
                    f"{t.name.value}: the file's {of.value} {part} {np.round(want, 6).tolist()} is not the "
                    f"fitted one in {str(t.data_path)!r} ({key}: {np.round(got, 6).tolist()}; tolerance "
                    f"{FIT_MATCH_TOL:g}): the file was edited by hand or mis-merged, or its fit data were replaced (by "
                    "hand, or a step re-run before fit data got files of their own) — re-run that step and every "
                    "step after it"
                )
    if problems:
        raise CalibrationMalformed(source, problems)


def _relative_data(p: Path, base: Path) -> str:
    full = p if p.is_absolute() else base / p
    try:
        rel = full.resolve().relative_to(base.resolve())
    except ValueError as e:
        raise CalibrationError(
            f"fit data {str(p)!r} must be kept beside the calibration file, under {str(base)!r}"
        ) from e
    return rel.as_posix()


def calibration_to_json(calibration: Calibration, *, base_dir: str | Path = ".") -> str:
    """Serialise a :class:`Calibration` to the file format (``data`` paths made relative to ``base_dir``)."""
    base = Path(base_dir)
    cam = calibration.camera
    doc: dict[str, Any] = {
        "format_version": FORMAT_VERSION,
        "cell": calibration.cell,
        "robot_model": calibration.robot_model,
        "camera": {
            "serial": cam.serial,
            "depth_scale": float(cam.depth_scale),
            "intrinsics": [
                {
                    "width": int(i.width),
                    "height": int(i.height),
                    "fx": float(i.fx),
                    "fy": float(i.fy),
                    "ppx": float(i.ppx),
                    "ppy": float(i.ppy),
                    "model": i.model.value,
                    "coeffs": [float(c) for c in i.coeffs],
                }
                for i in cam.intrinsics
            ],
        },
    }
    for t in calibration.transforms():
        xyz, q = to_xyz_quat(t.matrix)
        doc[t.name.value] = {
            "xyz": [float(v) for v in xyz],
            "quat_xyzw": [float(v) for v in q],
            "method": t.method.value,
            "date": t.date.isoformat(),
            "residuals": {
                "rms": float(t.residuals.rms),
                "max": float(t.residuals.max),
                "per_point": [float(v) for v in t.residuals.per_point],
            },
            "bounds": {"rms": float(t.bounds.rms), "max": float(t.bounds.max)},
            "data": _relative_data(t.data_path, base),
            "data_sha256": t.data_sha256,
        }
    for v in _floats(doc):
        if not math.isfinite(v):
            raise CalibrationError(f"calibration holds a non-finite value {v}; refusing to write it")
    return json.dumps(doc, indent=2, allow_nan=False) + "\n"


def _floats(x: Any) -> list[float]:
    if isinstance(x, float):
        return [x]
    if isinstance(x, dict):
        return [f for v in x.values() for f in _floats(v)]
    if isinstance(x, list):
        return [f for v in x for f in _floats(v)]
    return []


def save_calibration(path: str | Path, calibration: Calibration) -> None:
    """Write the calibration file atomically (temp file, fsync, rename), after re-validating what is written.

    The fit data files must already be written (see :func:`save_fit_data`) under the file's folder.
    """
    p = Path(path)
    if p.suffix != ".json":
        raise CalibrationError(f"calibration file must end in .json, got {str(p)!r}")
    text = calibration_to_json(calibration, base_dir=p.parent)
    parse_calibration(text, source=p, base_dir=p.parent)  # never write what we could not read back
    _atomic_write(p, text.encode("utf-8"))


def load_calibration(
    path: str | Path,
    *,
    expected_serial: str,
    expected_robot: str,
    max_age: timedelta,
    now: datetime | None = None,
    expected_cell: str | None = None,
    resolution: tuple[int, int] | None = None,
    verify_data: bool = True,
) -> Calibration:
    """Load a calibration file and refuse it unless it fits this cell now.

    Args:
        path: the ``.json`` calibration file.
        expected_serial: the connected camera's serial.
        expected_robot: the cell's robot model (``"med7"``, ``"med14"``).
        max_age: validity of each transform (from its date).
        now: current time (timezone-aware); the current UTC time when None.
        expected_cell: the cell's name, checked when given.
        resolution: ``(width, height)`` [px] the camera streams at, checked when given.
        verify_data: check that each transform's fit data exists beside the file with its recorded sha256, and
            holds the file's transform (:func:`check_fit_data`).

    Raises:
        CalibrationMissing: the file (or, with ``verify_data``, a fit data file) does not exist.
        CalibrationMalformed: unreadable, not the schema, inconsistent, or fit data with another sha256.
        CalibrationMismatch: other camera serial, robot, cell or resolution.
        ResidualTooLarge: a residual above its bound.
        CalibrationStale: older than ``max_age`` (or dated in the future).
    """
    p = Path(path)
    if not p.is_file():
        raise CalibrationMissing(p)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise CalibrationMalformed(p, [f"cannot be read: {e}"]) from e
    cal = parse_calibration(raw, source=p, base_dir=p.parent)
    if verify_data:
        for t in cal.transforms():
            if not t.data_path.is_file():
                raise CalibrationMissing(t.data_path, what=f"fit data of {t.name.value}")
            digest = file_sha256(t.data_path)
            if digest != t.data_sha256:
                raise CalibrationMalformed(
                    p,
                    [
                        f"{t.name.value}: fit data {str(t.data_path)!r} has sha256 {digest}, "
                        f"the file records {t.data_sha256}"
                    ],
                )
        check_fit_data(cal, p)
    cal.check(
        expected_serial=expected_serial,
        expected_robot=expected_robot,
        now=now if now is not None else datetime.now(timezone.utc),
        max_age=max_age,
        expected_cell=expected_cell,
        resolution=resolution,
    )
    return cal
