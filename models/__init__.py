"""The ONNX model stack: contract and manifest, loading and verification, the paper's networks, training,
export, and import of the authors' checkpoints.

Importing ``models`` (and ``models.manifest``, ``models.stack``, ``models.verify``, ``models.ood``) never
imports torch: the runtime needs onnxruntime only. The torch parts — ``models.networks``, ``models.export``,
``models.authors_import`` (and later ``models.training``) — need the ``train`` extra and are imported
explicitly by the code that trains, exports or imports.
"""

from models.errors import (
    CheckpointError,
    ExportParityError,
    ManifestError,
    MissingDependencyError,
    ModelError,
    ModelInputError,
    ModelOutputError,
    ModelWireError,
    StackNotFoundError,
    StackVerificationError,
)
from models.manifest import (
    FORMAT_VERSION,
    Manifest,
    NoiseConvention,
    ObservationPart,
    StackRole,
    StackSpec,
    contract_io,
    load_manifest,
    manifest_from_dict,
)
from models.ood import chamfer_distance
from models.session import SessionSettings
from models.stack import DEFAULT_STACK_DIR, ModelStack, PolicyOutput, load_stack
from models.verify import VerificationReport, verify_stack

__all__ = [
    "CheckpointError",
    "ExportParityError",
    "ManifestError",
    "MissingDependencyError",
    "ModelError",
    "ModelInputError",
    "ModelOutputError",
    "ModelWireError",
    "StackNotFoundError",
    "StackVerificationError",
    "FORMAT_VERSION",
    "Manifest",
    "NoiseConvention",
    "ObservationPart",
    "StackRole",
    "StackSpec",
    "contract_io",
    "load_manifest",
    "manifest_from_dict",
    "chamfer_distance",
    "SessionSettings",
    "DEFAULT_STACK_DIR",
    "ModelStack",
    "PolicyOutput",
    "load_stack",
    "VerificationReport",
    "verify_stack",
]
