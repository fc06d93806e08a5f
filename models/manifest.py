"""The stack manifest (``manifest.json``): what an ONNX model stack is, validated with pydantic.

A stack is a folder holding ``encoder.onnx``, ``decoder.onnx``, ``reward.onnx``, ``policy.onnx`` and this
manifest (DESIGN "The model contract"). The manifest carries each file's sha256 and graph inputs/outputs,
the sizes (points, latent), the observation layout, the action box and start point (task frame, m), the
planning horizon and rollout count, the noise convention, the return normalisation, the out-of-distribution
gate, the perception settings the clouds were processed with in training, and provenance.

Validation is strict: unknown fields are refused, no type coercion (``"256"`` is not an int, ``true`` is not a
number), no NaN/inf, ``format_version`` must be one this code reads, and the graph I/O declared for each file
must be the runtime contract (:func:`contract_io`) for the manifest's ``points`` and ``latent``, and every field
is stated, at any depth (nothing is filled with a default; the one exception is a setting of an outlier method
other than the stated one, which is not used: :attr:`OutlierSpec.SETTINGS`). Any violation raises
:class:`~models.errors.ManifestError` naming the dotted field(s).

Imports numpy and pydantic only (never torch): the runtime reads manifests.
"""

from __future__ import annotations

import json
import math
import re
import types
from collections.abc import Mapping
from datetime import datetime
from enum import Enum
from pathlib import Path
from typing import Annotated, Any, ClassVar, Union, get_args, get_origin

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from models.errors import ManifestError, StackNotFoundError

__all__ = [
    "FORMAT_VERSION",
    "SUPPORTED_FORMAT_VERSIONS",
    "MANIFEST_NAME",
    "OOD_MARGIN_MAX",
    "StackRole",
    "TensorDType",
    "NoiseConvention",
    "OodMetric",
    "ObservationPart",
    "OutlierMethod",
    "TensorSpec",
    "FileSpec",
    "StackFiles",
    "ObservationSpec",
    "Box3",
    "NoiseSpec",
    "ReturnNormalisation",
    "OodCalibration",
    "OodSpec",
    "OutlierSpec",
    "PerceptionSpec",
    "Provenance",
    "StackSpec",
    "Manifest",
    "contract_io",
    "manifest_from_dict",
    "manifest_from_json",
    "load_manifest",
    "write_manifest",
]

FORMAT_VERSION = 1
SUPPORTED_FORMAT_VERSIONS: tuple[int, ...] = (1,)
MANIFEST_NAME = "manifest.json"

OOD_MARGIN_MAX = 3.0
"""[-] A calibrated OOD gate's ``threshold`` is at most this times its calibration's 99th percentile (training
sets it to ``ood_margin`` × p99, ``ood_margin`` in [1, 3]): a threshold far above what in-distribution clouds
score is a gate turned off — one edited number let a trial cut 117 mm from the target."""

_IDENT = r"^[A-Za-z_][A-Za-z0-9_]*$"

Vec3 = tuple[float, float, float]
Dim = Annotated[int, Field(ge=1)] | Annotated[str, Field(pattern=_IDENT)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    @classmethod
    def may_be_absent(cls, raw: Mapping[str, Any]) -> frozenset[str]:
        """The fields a manifest may leave out of this section as written (``raw``, parsed JSON): none, but
        where the section's own values make a field unused (:meth:`OutlierSpec.may_be_absent`)."""
        return frozenset()


class StackRole(str, Enum):
    """The four networks of a stack; the value is also the default file stem."""

    ENCODER = "encoder"
    DECODER = "decoder"
    REWARD = "reward"
    POLICY = "policy"


class TensorDType(str, Enum):
    """Element types a graph input/output may declare (the contract uses float32 only)."""

    FLOAT32 = "float32"
    FLOAT16 = "float16"
    FLOAT64 = "float64"
    INT64 = "int64"
    INT32 = "int32"


class NoiseConvention(str, Enum):
    """How the policy's ``log_std`` output becomes the sampling standard deviation.

    ``std``: effective std = exp(log_std). ``std_squared``: the authors' quirk —
    ``MultivariateNormal(mean, scale_tril=diag(exp(log_std)**2))`` (RL_policy/module.py, ``act_inference``),
    so the effective std is exp(log_std)² = exp(2·log_std). A stack imported from the authors' checkpoints
    must use ``std_squared`` to sample what their policy sampled.
    """

    STD = "std"
    STD_SQUARED = "std_squared"


class OodMetric(str, Enum):
    """Reconstruction metric of the out-of-distribution gate (see :func:`models.ood.chamfer_distance`)."""

    CHAMFER = "chamfer"


class ObservationPart(str, Enum):
    """A segment of the policy's observation vector."""

    LATENT = "latent"
    EEF = "eef"


class OutlierMethod(str, Enum):
    """Outlier removal applied by perception before sampling."""

    NONE = "none"
    GRID = "grid"
    STATISTICAL = "statistical"
    RADIUS = "radius"


_ORT_TYPES: dict[str, TensorDType] = {
    "tensor(float)": TensorDType.FLOAT32,
    "tensor(float16)": TensorDType.FLOAT16,
    "tensor(double)": TensorDType.FLOAT64,
    "tensor(int64)": TensorDType.INT64,
    "tensor(int32)": TensorDType.INT32,
}


def _finite3(v: Vec3, name: str) -> Vec3:
    if not all(math.isfinite(x) for x in v):
        raise ValueError(f"{name} must be finite, got {v}")
    return v


class TensorSpec(_Strict):
    """One graph input or output: name, shape (ints are fixed dims, strings symbolic ones), dtype."""

    name: str = Field(pattern=_IDENT)
    shape: tuple[Dim, ...]
    dtype: TensorDType = TensorDType.FLOAT32

    @staticmethod
    def dtype_from_ort(ort_type: str) -> TensorDType | str:
        """Map an onnxruntime type string (``"tensor(float)"``) to a :class:`TensorDType` (else unchanged)."""
        return _ORT_TYPES.get(ort_type, ort_type)


class FileSpec(_Strict):
    """One ONNX file of the stack: its name inside the folder, sha256 of its bytes, graph inputs/outputs."""

    file: str = Field(pattern=r"^[A-Za-z0-9_][A-Za-z0-9_.-]*\.onnx$", max_length=128)
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$")
    inputs: tuple[TensorSpec, ...] = Field(min_length=1)
    outputs: tuple[TensorSpec, ...] = Field(min_length=1)

    @model_validator(mode="after")
    def _unique(self) -> FileSpec:
        names = [t.name for t in (*self.inputs, *self.outputs)]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"inputs/outputs: tensor names must be unique within a file, repeated: {dup}")
        return self


class StackFiles(_Strict):
    """The four files of a stack."""

    encoder: FileSpec
    decoder: FileSpec
    reward: FileSpec
    policy: FileSpec

    def get(self, role: StackRole) -> FileSpec:
        """The file spec of ``role``."""
        spec: FileSpec = getattr(self, role.value)
        return spec

    @model_validator(mode="after")
    def _distinct(self) -> StackFiles:
        names = [self.get(r).file for r in StackRole]
        if len(set(names)) != len(names):
            roles = dict(zip([r.value for r in StackRole], names, strict=True))
            raise ValueError(f"files: each role needs its own file, got {roles}")
        return self


class ObservationSpec(_Strict):
    """The policy's observation vector: an order of ``latent`` and ``eef`` (size latent + 3).

    The ONNX policy takes latent and eef as separate inputs, so the order only fixes how the first layer's
    weight columns were trained. Our own training uses ``[latent, eef]`` (FACTS §1); the authors' open-loop
    script builds ``torch.cat((current_xyz, obj_emb))``, i.e. ``[eef, latent]``
    (cuttingTask/RL_policy/example_code.py), and a stack imported from their checkpoints records that.
    """

    layout: tuple[ObservationPart, ObservationPart] = (ObservationPart.LATENT, ObservationPart.EEF)
    size: int = Field(default=259, ge=4)

    @field_validator("layout")
    @classmethod
    def _perm(cls, v: tuple[ObservationPart, ObservationPart]) -> tuple[ObservationPart, ObservationPart]:
        if set(v) != {ObservationPart.LATENT, ObservationPart.EEF}:
            raise ValueError(f"layout must hold 'latent' and 'eef' once each, got {[p.value for p in v]}")
        return v


class Box3(_Strict):
    """An axis-aligned box [m]; ``min`` < ``max`` on every axis."""

    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _order(self) -> Box3:
        _finite3(self.min, "min")
        _finite3(self.max, "max")
        for i, axis in enumerate("xyz"):
            if not self.min[i] < self.max[i]:
                raise ValueError(f"min.{axis} {self.min[i]} must be < max.{axis} {self.max[i]} [m]")
        return self

    def contains(self, points: npt.ArrayLike, tol: float = 0.0) -> npt.NDArray[np.bool_]:
        """Whether each point lies in the box (inclusive, ± ``tol`` [m]); points shape (..., 3) → (...)."""
        p = np.asarray(points, dtype=np.float64)
        lo = np.asarray(self.min) - tol
        hi = np.asarray(self.max) + tol
        out: npt.NDArray[np.bool_] = np.all((p >= lo) & (p <= hi), axis=-1)
        return out

    def squash(self, raw: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """The paper's action squashing: ``min + (max − min)·sigmoid(raw)`` per axis.

        ``raw`` shape (..., 3) (pre-squash policy samples) → absolute positions (..., 3) [m], strictly inside
        the box for finite input (authors: ``sigmoid_clip`` in cuttingTask/RL_policy/example_code.py).
        """
        a = np.asarray(raw, dtype=np.float64)
        if a.shape[-1:] != (3,):
            raise ValueError(f"raw actions must have shape (..., 3), got {a.shape}")
        s = np.empty_like(a)
        pos = a >= 0
        s[pos] = 1.0 / (1.0 + np.exp(-a[pos]))
        e = np.exp(a[~pos])
        s[~pos] = e / (1.0 + e)
        lo = np.asarray(self.min)
        hi = np.asarray(self.max)
        out: npt.NDArray[np.float64] = lo + (hi - lo) * s
        return out


class NoiseSpec(_Strict):
    """The policy's sampling noise convention (see :class:`NoiseConvention`)."""

    convention: NoiseConvention = NoiseConvention.STD

    def effective_std(self, log_std: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Standard deviation of the samples [same unit as the raw action], shape of ``log_std`` (3,)."""
        ls = np.asarray(log_std, dtype=np.float64)
        factor = 2.0 if self.convention is NoiseConvention.STD_SQUARED else 1.0
        out: npt.NDArray[np.float64] = np.exp(factor * ls)
        return out


class ReturnNormalisation(_Strict):
    """Affine normalisation of a trajectory's learned return (monotone: the argmax is unchanged).

    ``normalised = (R − offset_per_step · n_steps) / scale`` with ``n_steps`` the number of scored positions
    (the start plus ``horizon`` steps: 31 in the paper). Authors: offset_per_step −61.79318511295319, scale
    0.22390996351244896 (cuttingTask/RL_policy/example_code.py, ``reward_mean``/``reward_std``).
    """

    offset_per_step: float = 0.0
    scale: float = Field(default=1.0, gt=0.0)

    def apply(self, returns: npt.ArrayLike, n_steps: int) -> npt.NDArray[np.float64]:
        """Normalised returns, shape of ``returns`` (N,); ``n_steps`` ≥ 1 scored positions per trajectory."""
        if n_steps < 1:
            raise ValueError(f"n_steps must be >= 1, got {n_steps}")
        r = np.asarray(returns, dtype=np.float64)
        out: npt.NDArray[np.float64] = (r - self.offset_per_step * n_steps) / self.scale
        return out


class OodCalibration(_Strict):
    """Statistics of the OOD metric [m²] over held-out in-distribution clouds (the threshold's basis)."""

    n_clouds: int = Field(ge=1)
    mean: float = Field(ge=0.0)
    std: float = Field(ge=0.0)
    p95: float = Field(ge=0.0)
    p99: float = Field(ge=0.0)
    max: float = Field(ge=0.0)

    @model_validator(mode="after")
    def _order(self) -> OodCalibration:
        if not self.p95 <= self.p99 <= self.max:
            raise ValueError(f"need p95 {self.p95} <= p99 {self.p99} <= max {self.max}")
        return self


class OodSpec(_Strict):
    """The out-of-distribution gate: refuse a cloud the autoencoder reconstructs worse than ``threshold``.

    The paper's real-robot failures came from poorly reconstructed OOD clouds (FACTS §1). ``threshold`` is in
    the metric's unit (chamfer: m², :func:`models.ood.chamfer_distance`). ``calibration`` is None for a stack
    whose threshold was not calibrated on data (random weights, imported checkpoints).
    """

    metric: OodMetric = OodMetric.CHAMFER
    threshold: float = Field(gt=0.0, le=1.0)
    calibration: OodCalibration | None = None

    @model_validator(mode="after")
    def _threshold_within_its_calibration(self) -> OodSpec:
        c = self.calibration
        if c is not None and not self.threshold <= OOD_MARGIN_MAX * c.p99:
            raise ValueError(
                f"threshold: {self.threshold:.6g} m² is more than {OOD_MARGIN_MAX:g} × the calibration's p99 "
                f"{c.p99:.6g} m² (= {OOD_MARGIN_MAX * c.p99:.6g} m²; max {c.max:.6g} m² over {c.n_clouds} "
                "in-distribution clouds): a gate that far above its data refuses nothing — the stack must be "
                "re-calibrated, not its threshold edited (turn the gate off on purpose with a stated reason)"
            )
        return self

    def is_out_of_distribution(self, value: float) -> bool:
        """True when the metric value [m²] exceeds the threshold, or is NaN (fail closed)."""
        return not (value <= self.threshold)


class OutlierSpec(_Strict):
    """Outlier removal (``grid``: cell_size, min_neighbours; ``statistical``: neighbours, std_ratio;
    ``radius``: radius, min_neighbours) — the runtime's ``runtime.perception`` filters of the same names.

    A manifest states ``method`` and every setting that method reads (:attr:`SETTINGS`); the other methods'
    settings are not used and may be left out (when stated, they are held to their bounds all the same).
    Lengths in m.
    """

    SETTINGS: ClassVar[Mapping[OutlierMethod, tuple[str, ...]]] = types.MappingProxyType(
        {
            OutlierMethod.NONE: (),
            OutlierMethod.GRID: ("cell_size", "min_neighbours"),
            OutlierMethod.STATISTICAL: ("neighbours", "std_ratio"),
            OutlierMethod.RADIUS: ("radius", "min_neighbours"),
        }
    )

    method: OutlierMethod = OutlierMethod.GRID
    cell_size: float = Field(default=0.004, gt=0.0, le=0.1, description="[m] grid filter cell")
    neighbours: int = Field(default=20, ge=1, le=1000)
    std_ratio: float = Field(default=2.0, gt=0.0, le=100.0)
    radius: float = Field(default=0.005, gt=0.0, le=0.5, description="[m]")
    min_neighbours: int = Field(default=6, ge=1, le=1000)

    @classmethod
    def may_be_absent(cls, raw: Mapping[str, Any]) -> frozenset[str]:
        """The settings the stated ``method`` does not read; every setting when ``method`` is missing or not a
        method (that alone is reported: which settings are needed depends on it)."""
        settings = frozenset(cls.model_fields) - {"method"}
        try:
            method = OutlierMethod(raw.get("method"))
        except ValueError:
            return settings
        return settings - frozenset(cls.SETTINGS[method])


class PerceptionSpec(_Strict):
    """How clouds were processed in training, so the runtime processes them the same way (task frame, m)."""

    crop_min: Vec3 = (-0.12, -0.57, 0.027)
    crop_max: Vec3 = (0.12, -0.33, 0.15)
    depth_min: float = Field(default=0.07, ge=0.0, le=2.0, description="[m]")
    depth_max: float = Field(default=0.5, gt=0.0, le=10.0, description="[m]")
    voxel_size: float | None = Field(
        default=0.002, gt=0.0, le=0.05, description="[m]; None = no pre-downsample"
    )
    outlier: OutlierSpec = OutlierSpec()
    sampling_grid: float | None = Field(
        default=None,
        gt=0.0,
        le=0.05,
        description="[m] edge of the centroid grid farthest-point sampling chooses among; None (JSON null) = "
        "sample the filtered points. Must be stated: a manifest without it (as in stacks made before it "
        "existed) is refused, since it cannot say which of the two its clouds were sampled with",
    )
    n_points: int = Field(default=256, ge=1, le=100_000)
    min_points: int = Field(default=512, ge=1, le=10_000_000)

    @model_validator(mode="after")
    def _check(self) -> PerceptionSpec:
        _finite3(self.crop_min, "crop_min")
        _finite3(self.crop_max, "crop_max")
        for i, axis in enumerate("xyz"):
            if not self.crop_min[i] < self.crop_max[i]:
                raise ValueError(
                    f"crop_min.{axis} {self.crop_min[i]} must be < crop_max.{axis} {self.crop_max[i]}"
                )
        if not self.depth_min < self.depth_max:
            raise ValueError(f"depth_min {self.depth_min} must be < depth_max {self.depth_max} [m]")
        if self.sampling_grid is not None and self.voxel_size is not None and self.sampling_grid < self.voxel_size:
            raise ValueError(f"sampling_grid {self.sampling_grid} must be >= voxel_size {self.voxel_size} [m]")
        if self.min_points < self.n_points:
            raise ValueError(f"min_points {self.min_points} must be >= n_points {self.n_points}")
        return self


class Provenance(_Strict):
    """Where a stack came from: data, seed, code version (``git describe``), creation time, metrics."""

    data: str = Field(min_length=1, max_length=2000)
    seed: int | None = Field(default=None, ge=0)
    code_version: str = Field(min_length=1, max_length=200)
    created: str = Field(description="ISO 8601 timestamp with time zone")
    tool: str = Field(default="models.export", min_length=1, max_length=200)
    metrics: dict[Annotated[str, Field(pattern=r"^[A-Za-z0-9_.]+$")], float] = Field(default_factory=dict)

    @field_validator("created")
    @classmethod
    def _iso(cls, v: str) -> str:
        try:
            t = datetime.fromisoformat(v)
        except ValueError as e:
            raise ValueError(f"created must be an ISO 8601 timestamp, got {v!r}") from e
        if t.tzinfo is None:
            raise ValueError(f"created must carry a time zone (e.g. '+00:00'), got {v!r}")
        return v


class StackSpec(_Strict):
    """Everything a manifest says except the files (what export/import are asked to produce)."""

    points: int = Field(default=256, ge=1, le=100_000)
    latent: int = Field(default=256, ge=1, le=100_000)
    observation: ObservationSpec = ObservationSpec()
    action_box: Box3
    start: Vec3
    horizon: int = Field(default=30, ge=1, le=1000)
    rollouts: int = Field(default=200, ge=1, le=100_000)
    noise: NoiseSpec = NoiseSpec()
    return_normalisation: ReturnNormalisation = ReturnNormalisation()
    ood: OodSpec
    perception: PerceptionSpec = PerceptionSpec()
    provenance: Provenance

    @model_validator(mode="after")
    def _sizes(self) -> StackSpec:
        if not all(math.isfinite(x) for x in self.start):
            raise ValueError(f"start: must be finite, got {self.start}")
        if self.observation.size != self.latent + 3:
            raise ValueError(
                f"observation.size: {self.observation.size} must be latent + 3 = {self.latent + 3}"
            )
        if self.perception.n_points != self.points:
            raise ValueError(
                f"perception.n_points: {self.perception.n_points} must equal points {self.points}"
            )
        return self


def contract_io(
    role: StackRole, points: int, latent: int
) -> tuple[tuple[TensorSpec, ...], tuple[TensorSpec, ...]]:
    """The graph inputs and outputs the runtime requires of ``role`` (all float32).

    - encoder: ``points`` (B, points, 3) → ``latent`` (B, latent)
    - decoder: ``latent`` (B, latent) → ``points`` (B, points, 3)
    - reward: ``latent`` (1, latent), ``eef`` (N, 3) → ``reward`` (N,) — per-step reward of each position;
      the latent's branch and its share of the first joint layer are computed once per call, broadcast.
    - policy: ``latent`` (1, latent), ``eef`` (N, 3) → ``mean`` (N, 3) raw (pre-squash), ``log_std`` (3,);
      the latent's share of the first layer is computed once per call.
    """
    f = TensorDType.FLOAT32
    if role is StackRole.ENCODER:
        return (TensorSpec(name="points", shape=("B", points, 3), dtype=f),), (
            TensorSpec(name="latent", shape=("B", latent), dtype=f),
        )
    if role is StackRole.DECODER:
        return (TensorSpec(name="latent", shape=("B", latent), dtype=f),), (
            TensorSpec(name="points", shape=("B", points, 3), dtype=f),
        )
    ins = (
        TensorSpec(name="latent", shape=(1, latent), dtype=f),
        TensorSpec(name="eef", shape=("N", 3), dtype=f),
    )
    if role is StackRole.REWARD:
        return ins, (TensorSpec(name="reward", shape=("N",), dtype=f),)
    return ins, (
        TensorSpec(name="mean", shape=("N", 3), dtype=f),
        TensorSpec(name="log_std", shape=(3,), dtype=f),
    )


class Manifest(StackSpec):
    """A full ``manifest.json``: format version, the four files, and the :class:`StackSpec` fields."""

    format_version: int
    files: StackFiles

    @field_validator("format_version")
    @classmethod
    def _version(cls, v: int) -> int:
        if v not in SUPPORTED_FORMAT_VERSIONS:
            raise ValueError(
                f"format_version {v} is not supported; this code reads {list(SUPPORTED_FORMAT_VERSIONS)}"
            )
        return v

    @model_validator(mode="after")
    def _contract(self) -> Manifest:
        for role in StackRole:
            spec = self.files.get(role)
            ins, outs = contract_io(role, self.points, self.latent)
            for kind, want, got in (("inputs", ins, spec.inputs), ("outputs", outs, spec.outputs)):
                if tuple(got) != want:
                    raise ValueError(
                        f"files.{role.value}.{kind}: must be the runtime contract {_show(want)}, "
                        f"got {_show(got)}"
                    )
        return self

    @classmethod
    def build(cls, spec: StackSpec, files: StackFiles) -> Manifest:
        """A manifest from a :class:`StackSpec` and the files' specs (validated)."""
        return manifest_from_dict(
            {
                **spec.model_dump(mode="json"),
                "format_version": FORMAT_VERSION,
                "files": files.model_dump(mode="json"),
            }
        )

    def spec(self) -> StackSpec:
        """The :class:`StackSpec` part (everything but version and files)."""
        data = self.model_dump(mode="json")
        del data["format_version"], data["files"]
        return StackSpec.model_validate_json(json.dumps(data))

    def to_json(self) -> str:
        """Canonical JSON text (``format_version`` first, 2-space indent, trailing newline)."""
        data = self.model_dump(mode="json")
        ordered = {"format_version": data.pop("format_version"), "files": data.pop("files"), **data}
        return json.dumps(ordered, indent=2) + "\n"

    def hashes(self) -> dict[str, str]:
        """``{role: sha256}`` of the four files (for logs and replay)."""
        return {r.value: self.files.get(r).sha256 for r in StackRole}


def _show(specs: tuple[TensorSpec, ...]) -> str:
    return "[" + ", ".join(f"{t.name} {list(t.shape)} {t.dtype.value}" for t in specs) + "]"


_FIELD_PREFIX = re.compile(r"^(?:Value error, )?([A-Za-z_][A-Za-z0-9_.]*): ")
_UNION_TAGS = ("int", "str", "function-after", "constrained-int", "constrained-str")


def _format(e: ValidationError, source: str) -> ManifestError:
    lines = [f"invalid manifest {source}:"]
    fields: list[str] = []
    for err in e.errors():
        loc = [str(p) for p in err["loc"] if not (isinstance(p, str) and p in _UNION_TAGS)]
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown field (refused)"
        named = _FIELD_PREFIX.match(msg)
        if named:  # a cross-field rule names its field itself: "perception.n_points: ..."
            inner = named.group(1)
            here = ".".join(loc)
            nested = not here or inner == here or inner.startswith(here + ".")
            loc = inner.split(".") if nested else [*loc, inner]
            msg = msg[named.end() :]
        dotted = ".".join(loc) or "<root>"
        fields.append(dotted)
        if named or not err["loc"]:
            lines.append(f"  {dotted}: {msg}")
            continue
        shown = repr(err.get("input"))
        if len(shown) > 80:
            shown = shown[:77] + "..."
        lines.append(f"  {dotted} = {shown}: {msg}")
    return ManifestError("\n".join(lines), tuple(fields))


def manifest_from_dict(data: Mapping[str, Any], source: str = "<dict>") -> Manifest:
    """Validate a mapping (as parsed from JSON) into a :class:`Manifest`; :class:`ManifestError` otherwise."""
    if not isinstance(data, Mapping):
        raise ManifestError(
            f"manifest {source}: expected a JSON object, got {type(data).__name__}", ("<root>",)
        )
    try:
        text = json.dumps(dict(data), allow_nan=True)
    except (TypeError, ValueError) as e:
        raise ManifestError(f"manifest {source}: not JSON-serialisable: {e}", ("<root>",)) from e
    return manifest_from_json(text, source)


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


def manifest_from_json(text: str | bytes, source: str = "<text>") -> Manifest:
    """Validate JSON text into a :class:`Manifest`; :class:`ManifestError` naming the fields otherwise."""
    try:
        raw = json.loads(text, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as e:
        raise ManifestError(
            f"manifest {source}: not valid JSON (line {e.lineno}, column {e.colno}): {e.msg}", ("<root>",)
        ) from e
    except _DuplicateKey as e:
        raise ManifestError(
            f"manifest {source}: the key {e.key!r} is written twice in one object (a JSON reader keeps the "
            "last and the validation would never see the first); each key may appear once",
            (e.key,),
        ) from e
    if not isinstance(raw, dict):
        raise ManifestError(
            f"manifest {source}: expected a JSON object, got {type(raw).__name__}", ("<root>",)
        )
    version = raw.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool) or version not in SUPPORTED_FORMAT_VERSIONS:
        raise ManifestError(
            f"manifest {source}: format_version {version!r} is not supported; this code reads "
            f"{list(SUPPORTED_FORMAT_VERSIONS)}",
            ("format_version",),
        )
    missing = _missing_fields(raw)
    if missing:
        outlier = ""
        if any(f.startswith("perception.outlier.") for f in missing):
            needs = "; ".join(f"{m.value}: {', '.join(f) or '-'}" for m, f in OutlierSpec.SETTINGS.items())
            outlier = f"; perception.outlier states its method and the settings that method reads ({needs})"
        raise ManifestError(
            f"manifest {source}: missing {missing}: a manifest states every field of the model contract — a "
            "default in its place could change how the stack samples (the noise convention: std or the authors' "
            "std²), ranks (the return normalisation) or sees (the perception) without a word" + outlier,
            tuple(missing),
        )
    try:
        return Manifest.model_validate_json(text)
    except ValidationError as e:
        raise _format(e, source) from e


def _missing_fields(raw: Mapping[str, Any]) -> list[str]:
    """The contract fields ``raw`` (a parsed manifest) leaves out, as dotted paths, at any depth: the top level,
    every section and every section in a list (``files.policy.outputs.1.dtype``) — all but those a section's
    own values make unused (:meth:`_Strict.may_be_absent`: the settings of the other outlier methods)."""
    return _missing_in(raw, Manifest, "")


def _missing_in(raw: Mapping[str, Any], model: type[BaseModel], prefix: str) -> list[str]:
    optional = model.may_be_absent(raw) if issubclass(model, _Strict) else frozenset()
    missing: list[str] = []
    for name, info in model.model_fields.items():
        if name in raw:
            missing += _missing_below(raw[name], info.annotation, prefix + name)
        elif name not in optional:
            missing.append(prefix + name)
    return missing


def _missing_below(value: Any, annotation: Any, path: str) -> list[str]:
    """The fields missing inside ``value``, a field of type ``annotation`` found at ``path``: a JSON object
    where the type is a section (or a section or None), a JSON array where it is a tuple (of sections). A value
    of the wrong kind has nothing below it: the validation that follows refuses it, named."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return _missing_in(value, annotation, path + ".") if isinstance(value, dict) else []
    origin = get_origin(annotation)
    args = get_args(annotation)
    if origin is Union or origin is types.UnionType:
        sections = [a for a in args if isinstance(a, type) and issubclass(a, BaseModel)]
        return _missing_below(value, sections[0], path) if len(sections) == 1 else []
    if origin is tuple and isinstance(value, list):
        items = [args[0]] * len(value) if len(args) == 2 and args[1] is Ellipsis else list(args)
        return [m for i, v in enumerate(value[: len(items)]) for m in _missing_below(v, items[i], f"{path}.{i}")]
    return []


def load_manifest(path: str | Path) -> Manifest:
    """Read and validate ``path`` (a ``manifest.json``, or a stack folder holding one)."""
    p = Path(path)
    if p.is_dir():
        p = p / MANIFEST_NAME
    if not p.is_file():
        raise StackNotFoundError(f"no manifest at {p}")
    return manifest_from_json(p.read_bytes(), str(p))


def write_manifest(manifest: Manifest, directory: str | Path) -> Path:
    """Write ``manifest.json`` into ``directory`` atomically (temp file + rename); returns its path."""
    d = Path(directory)
    target = d / MANIFEST_NAME
    tmp = d / (MANIFEST_NAME + ".tmp")
    tmp.write_text(manifest.to_json(), encoding="utf-8")
    tmp.replace(target)
    return target
