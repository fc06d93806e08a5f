"""Root exception of the ``models`` package and its subclasses.

Every error raised while reading a manifest, verifying or loading an ONNX stack, running it, exporting or
importing networks derives from :class:`ModelError`, so the runtime can fail closed on any of them with one
``except``. Messages name the file or field, the offending value and what is allowed.
"""

from __future__ import annotations

__all__ = [
    "ModelError",
    "ManifestError",
    "StackNotFoundError",
    "StackVerificationError",
    "ModelInputError",
    "ModelOutputError",
    "CheckpointError",
    "ExportParityError",
    "MissingDependencyError",
    "ModelWireError",
]


class ModelError(Exception):
    """Root of every error of the ``models`` package."""


class ManifestError(ModelError):
    """A ``manifest.json`` is unreadable, malformed, or holds a value outside its contract.

    ``fields`` lists the dotted paths of the offending fields (``"ood.threshold"``,
    ``"files.reward.sha256"``).
    """

    def __init__(self, message: str, fields: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        self.fields = fields


class StackNotFoundError(ModelError):
    """A stack folder, or a file the manifest names, does not exist."""


class StackVerificationError(ModelError):
    """A stack file does not match its manifest (hash, graph input/output names, shapes, dtypes).

    Carries the file name, the field (e.g. ``"sha256"``, ``"outputs[0].name"``), what the manifest expects and
    what was found, so the operator can tell exactly which file is wrong.
    """

    def __init__(self, file: str, field: str, expected: object, found: object, more: int = 0) -> None:
        extra = f" (and {more} more problem(s); run `cautery models verify` for all)" if more else ""
        super().__init__(f"{file}: {field}: expected {expected!s}, found {found!s}{extra}")
        self.file = file
        self.field = field
        self.expected = expected
        self.found = found


class ModelInputError(ModelError):
    """An array passed to a model has the wrong shape or dtype, or holds NaN/inf."""


class ModelOutputError(ModelError):
    """A model produced an output of the wrong shape or a non-finite value (fail closed: no plan)."""


class CheckpointError(ModelError):
    """A PyTorch checkpoint is unreadable or its state_dict keys/shapes are not the expected layout."""


class ExportParityError(ModelError):
    """An exported ONNX graph disagrees with the torch module beyond the tolerance."""


class MissingDependencyError(ModelError):
    """An optional dependency (torch, onnx: the ``train`` extra) is needed and not installed."""


class ModelWireError(ModelError):
    """ONNX model bytes that are not a well-formed protobuf message (truncated, a group, a bad varint)."""
