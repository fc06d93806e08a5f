"""Verification of a stack folder against its manifest (runtime path: onnxruntime only, never torch).

For every file the manifest names: the file exists; the sha256 of its bytes equals the manifest's; no tensor
keeps its values in a file outside the model (ONNX "external data": the hash would not cover those weights,
and onnxruntime, given the bytes, reads them from the working directory); an onnxruntime session created from
*those same bytes* (never re-read) exposes exactly the manifest's inputs and outputs — names, order, shapes
(fixed dims equal, symbolic dims with the same name) and dtypes. The :func:`verify_stack` report additionally
runs each graph once on small seeded inputs and checks the output shapes and that the values are finite.

:func:`open_verified_session` is what :func:`models.stack.load_stack` uses: a session is only handed out when
its file passed every check.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from models.errors import ManifestError, ModelError, ModelWireError, StackNotFoundError, StackVerificationError
from models.manifest import MANIFEST_NAME, FileSpec, Manifest, StackRole, TensorSpec, load_manifest
from models.onnx_wire import external_tensors
from models.session import SessionSettings, create_session

__all__ = [
    "Issue",
    "FileReport",
    "VerificationReport",
    "sha256_hex",
    "check_graph_io",
    "VerifiedFile",
    "open_verified_session",
    "smoke_run",
    "verify_stack",
]

_MAX_FILE_BYTES = 512 * 1024 * 1024


@dataclass(frozen=True)
class Issue:
    """One mismatch: which file, which field, what the manifest expects, what was found."""

    file: str
    field: str
    expected: str
    found: str

    def to_error(self, more: int = 0) -> StackVerificationError:
        """The :class:`StackVerificationError` for this issue (``more``: how many further issues exist)."""
        return StackVerificationError(self.file, self.field, self.expected, self.found, more)

    def __str__(self) -> str:
        return f"{self.file}: {self.field}: expected {self.expected}, found {self.found}"


@dataclass(frozen=True)
class FileReport:
    """Result for one file of the stack; ``sha256`` is the hash found (None if the file was unreadable)."""

    role: StackRole
    file: str
    sha256: str | None
    issues: tuple[Issue, ...]

    @property
    def ok(self) -> bool:
        return not self.issues


@dataclass(frozen=True)
class VerificationReport:
    """Result of :func:`verify_stack`: manifest-level issues plus one :class:`FileReport` per role."""

    directory: Path
    manifest: Manifest | None
    files: tuple[FileReport, ...]
    manifest_issues: tuple[Issue, ...] = field(default=())

    @property
    def ok(self) -> bool:
        return not self.manifest_issues and all(f.ok for f in self.files)

    @property
    def issues(self) -> tuple[Issue, ...]:
        """Every issue, manifest first then files in role order."""
        return self.manifest_issues + tuple(i for f in self.files for i in f.issues)

    def raise_if_failed(self) -> None:
        """Raise the first issue as :class:`StackVerificationError` (counting the others) if not ok."""
        issues = self.issues
        if issues:
            raise issues[0].to_error(len(issues) - 1)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable summary (for ``--json`` and logs)."""
        return {
            "directory": str(self.directory),
            "ok": self.ok,
            "manifest_issues": [vars(i) for i in self.manifest_issues],
            "files": [
                {
                    "role": f.role.value,
                    "file": f.file,
                    "sha256": f.sha256,
                    "ok": f.ok,
                    "issues": [vars(i) for i in f.issues],
                }
                for f in self.files
            ],
        }


def sha256_hex(data: bytes) -> str:
    """Lowercase hex sha256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def _dims(shape: Sequence[Any]) -> list[int | str | None]:
    return [d if isinstance(d, (int, str)) else None for d in shape]


def _check_tensors(file: str, kind: str, want: Sequence[TensorSpec], got: Sequence[Any]) -> list[Issue]:
    issues: list[Issue] = []
    want_names = [t.name for t in want]
    got_names = [g.name for g in got]
    if len(want) != len(got):
        issues.append(
            Issue(file, kind, f"{len(want)} tensor(s) {want_names}", f"{len(got)} tensor(s) {got_names}")
        )
        return issues
    for i, (w, g) in enumerate(zip(want, got, strict=True)):
        where = f"{kind}[{i}]"
        if w.name != g.name:
            issues.append(Issue(file, f"{where}.name", repr(w.name), repr(g.name)))
        found_dims = _dims(g.shape)
        if list(w.shape) != found_dims:
            issues.append(Issue(file, f"{where}.shape ({w.name})", str(list(w.shape)), str(found_dims)))
        dtype = TensorSpec.dtype_from_ort(g.type)
        if dtype != w.dtype:
            shown = dtype.value if hasattr(dtype, "value") else str(dtype)
            issues.append(Issue(file, f"{where}.dtype ({w.name})", w.dtype.value, shown))
    return issues


def check_graph_io(spec: FileSpec, session: ort.InferenceSession) -> list[Issue]:
    """Compare the session's inputs/outputs with the manifest's (names, order, shapes, dtypes)."""
    return _check_tensors(spec.file, "inputs", spec.inputs, session.get_inputs()) + _check_tensors(
        spec.file, "outputs", spec.outputs, session.get_outputs()
    )


@dataclass(frozen=True)
class VerifiedFile:
    """What :func:`open_verified_session` found for one file.

    Attributes:
        session: the onnxruntime session built from ``data``; None unless ``issues`` is empty.
        sha256: the hash of the bytes read, or None when the file could not be read.
        data: the very bytes hashed and loaded (None when the file could not be read) — a consumer that
            transforms the graph works on these, never on a second read of the file.
        issues: every mismatch found (empty when the file is as the manifest says).
    """

    session: ort.InferenceSession | None
    sha256: str | None
    data: bytes | None
    issues: tuple[Issue, ...]


def _external_data_issue(file: str, data: bytes) -> Issue | None:
    """The issue of a model whose weights are not all in its own bytes (or that is not a protobuf message)."""
    try:
        outside = external_tensors(data)
    except ModelWireError as e:
        return Issue(file, "graph", "an ONNX model (a well-formed protobuf message)", str(e))
    if not outside:
        return None
    first = outside[0]
    more = f" and {len(outside) - 1} more" if len(outside) > 1 else ""
    return Issue(
        file,
        "external_data",
        "every tensor stored inside the model file (re-export without external data: the manifest's sha256 "
        "covers the .onnx bytes only)",
        f"{first.where} {first.name!r} stored in {first.location!r}{more}",
    )


def open_verified_session(directory: Path, spec: FileSpec, settings: SessionSettings) -> VerifiedFile:
    """Read ``spec.file`` once, hash it, and only if the hash matches build a session from those bytes and
    check its I/O. The session is None unless no issue was found."""
    path = directory / spec.file
    if not path.is_file():
        return VerifiedFile(None, None, None, (Issue(spec.file, "file", f"a file at {path}", "no such file"),))
    size = path.stat().st_size
    if size > _MAX_FILE_BYTES:
        return VerifiedFile(
            None, None, None, (Issue(spec.file, "size", f"<= {_MAX_FILE_BYTES} bytes", f"{size} bytes"),)
        )
    data = path.read_bytes()
    digest = sha256_hex(data)
    if digest != spec.sha256:
        return VerifiedFile(None, digest, data, (Issue(spec.file, "sha256", spec.sha256, digest),))
    issue = _external_data_issue(spec.file, data)
    if issue is not None:
        return VerifiedFile(None, digest, data, (issue,))
    try:
        session = create_session(data, settings)
    except ModelError as e:
        return VerifiedFile(
            None, digest, data, (Issue(spec.file, "graph", "an ONNX model onnxruntime accepts", str(e)),)
        )
    issues = tuple(check_graph_io(spec, session))
    return VerifiedFile(None if issues else session, digest, data, issues)


def _smoke_inputs(role: StackRole, manifest: Manifest, rng: np.random.Generator) -> dict[str, np.ndarray]:
    b, n = 2, 5
    lo = np.asarray(manifest.perception.crop_min)
    hi = np.asarray(manifest.perception.crop_max)
    latent = rng.standard_normal((1, manifest.latent)).astype(np.float32)
    eef = manifest.action_box.squash(rng.standard_normal((n, 3))).astype(np.float32)
    if role is StackRole.ENCODER:
        return {"points": (lo + (hi - lo) * rng.random((b, manifest.points, 3))).astype(np.float32)}
    if role is StackRole.DECODER:
        return {"latent": rng.standard_normal((b, manifest.latent)).astype(np.float32)}
    return {"latent": latent, "eef": eef}


def smoke_run(role: StackRole, manifest: Manifest, session: ort.InferenceSession) -> list[Issue]:
    """Run ``session`` once on seeded contract-shaped inputs (B=2, N=5); check output shapes, finiteness."""
    spec = manifest.files.get(role)
    feeds = _smoke_inputs(role, manifest, np.random.default_rng(0))
    try:
        outs = session.run(None, feeds)
    except Exception as e:  # onnxruntime's own exception types
        return [
            Issue(spec.file, "run", "a successful run on contract-shaped inputs", f"{type(e).__name__}: {e}")
        ]
    sizes = {"B": 2, "N": 5}
    issues: list[Issue] = []
    for t, out in zip(spec.outputs, outs, strict=False):
        want = tuple(sizes[d] if isinstance(d, str) else d for d in t.shape)
        arr = np.asarray(out)
        if arr.shape != want:
            issues.append(Issue(spec.file, f"run.{t.name}.shape", str(want), str(arr.shape)))
        elif not np.all(np.isfinite(arr)):
            issues.append(
                Issue(
                    spec.file, f"run.{t.name}", "finite values", f"{int(np.sum(~np.isfinite(arr)))} NaN/inf"
                )
            )
    return issues


def verify_stack(
    directory: str | Path, settings: SessionSettings | None = None, run: bool = True
) -> VerificationReport:
    """Check every file of the stack in ``directory`` against its manifest; collect all issues.

    Raises :class:`StackNotFoundError` only if ``directory`` is not a folder; every other problem (manifest
    invalid, file missing, hash, graph I/O, smoke run) is reported in the returned report.
    """
    d = Path(directory)
    if not d.is_dir():
        raise StackNotFoundError(f"no model stack folder at {d}")
    settings = settings or SessionSettings()
    try:
        manifest = load_manifest(d)
    except StackNotFoundError as e:
        return VerificationReport(
            d, None, (), (Issue(MANIFEST_NAME, "file", f"{d / MANIFEST_NAME}", str(e)),)
        )
    except ManifestError as e:
        fields = ", ".join(e.fields) or "<root>"
        return VerificationReport(d, None, (), (Issue(MANIFEST_NAME, fields, "a valid manifest", str(e)),))
    reports: list[FileReport] = []
    for role in StackRole:
        spec = manifest.files.get(role)
        vf = open_verified_session(d, spec, settings)
        issues = list(vf.issues)
        if vf.session is not None and run:
            issues = smoke_run(role, manifest, vf.session)
        reports.append(FileReport(role, spec.file, vf.sha256, tuple(issues)))
    return VerificationReport(d, manifest, tuple(reports))
