"""Loading a verified ONNX model stack and running its four networks (runtime path: onnxruntime only).

:func:`load_stack` refuses a stack that does not match its manifest (:mod:`models.verify`): every file's
sha256, then the graph's input/output names, shapes and dtypes, checked on a session built from the very bytes
that were hashed. Only then is a :class:`ModelStack` returned.

The :class:`ModelStack` methods take and return numpy arrays (float32 in, float32 out), check shapes and
finiteness on both sides (a NaN never reaches the planner: :class:`~models.errors.ModelOutputError`), and
follow the contract of :func:`models.manifest.contract_io`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np
import numpy.typing as npt
import onnxruntime as ort

from models.errors import ModelInputError, ModelOutputError, StackNotFoundError
from models.manifest import Manifest, StackRole, load_manifest
from models.ood import chamfer_distance
from models.session import SessionSettings
from models.verify import open_verified_session

__all__ = ["DEFAULT_STACK_DIR", "MANIFEST_HASH_KEY", "PolicyOutput", "ModelStack", "load_stack"]

MANIFEST_HASH_KEY = "manifest"
"""The key of the manifest's own sha256 in :attr:`ModelStack.hashes` (beside the four roles)."""

DEFAULT_STACK_DIR = Path(__file__).resolve().parent / "stacks" / "default"
"""Where the shipped default stack lives (``models/stacks/default``)."""

F32 = npt.NDArray[np.float32]


@dataclass(frozen=True)
class PolicyOutput:
    """Policy output for N end-effector positions: raw (pre-squash) action means (N, 3) and log-std (3,)."""

    mean: F32
    log_std: F32

    def __post_init__(self) -> None:
        if self.mean.ndim != 2 or self.mean.shape[1] != 3:
            raise ModelOutputError(f"policy mean must have shape (N, 3), got {self.mean.shape}")
        if self.log_std.shape != (3,):
            raise ModelOutputError(f"policy log_std must have shape (3,), got {self.log_std.shape}")


def _f32(name: str, x: npt.ArrayLike, shape: tuple[int | None, ...]) -> F32:
    try:
        a = np.ascontiguousarray(x, dtype=np.float32)
    except (TypeError, ValueError) as e:  # a string, a ragged nested list, ...
        shown = tuple("N" if w is None else w for w in shape)
        raise ModelInputError(f"{name} must be numbers of shape {shown}, got {type(x).__name__}: {e}") from e
    ok = a.ndim == len(shape) and all(w is None or w == g for w, g in zip(shape, a.shape, strict=False))
    if not ok or a.size == 0:
        shown = tuple("N" if w is None else w for w in shape)
        raise ModelInputError(f"{name} must have shape {shown} (non-empty), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ModelInputError(f"{name} holds {int(np.sum(~np.isfinite(a)))} NaN/inf value(s)")
    return a


def _checked(file: str, name: str, x: object, shape: tuple[int, ...]) -> F32:
    a = np.asarray(x)
    if a.shape != shape or a.dtype != np.float32:
        raise ModelOutputError(
            f"{file}: output {name} has shape {a.shape} {a.dtype}, expected {shape} float32"
        )
    if not np.all(np.isfinite(a)):
        raise ModelOutputError(f"{file}: output {name} holds {int(np.sum(~np.isfinite(a)))} NaN/inf value(s)")
    return a


class ModelStack:
    """The four verified onnxruntime sessions of a stack and its manifest. Build with :func:`load_stack`."""

    def __init__(
        self,
        directory: Path,
        manifest: Manifest,
        sessions: dict[StackRole, ort.InferenceSession],
        settings: SessionSettings,
        model_bytes: dict[StackRole, bytes] | None = None,
    ) -> None:
        missing = [r.value for r in StackRole if r not in sessions]
        if missing:
            raise ModelInputError(f"sessions missing for {missing}")
        self.directory = directory
        self.manifest = manifest
        self.settings = settings
        self._sessions = dict(sessions)
        self._bytes = dict(model_bytes or {})
        self._manifest_sha256 = hashlib.sha256(manifest.to_json().encode("utf-8")).hexdigest()

    @property
    def sessions(self) -> Mapping[StackRole, ort.InferenceSession]:
        """The verified onnxruntime session of each role (read-only view; the sessions are shared)."""
        return MappingProxyType(self._sessions)

    def model_bytes(self, role: StackRole) -> bytes:
        """The very bytes of ``role``'s file that were hashed against the manifest and loaded.

        Raises:
            ModelInputError: the stack was built without them (not by :func:`load_stack`).
        """
        data = self._bytes.get(StackRole(role))
        if data is None:
            raise ModelInputError(
                f"the stack holds no verified bytes for {StackRole(role).value}; load it with load_stack"
            )
        return data

    @property
    def hashes(self) -> dict[str, str]:
        """The stack's identity for logs and replay: ``{role: sha256}`` of the four loaded files (as verified)
        and ``"manifest"``: the sha256 of the manifest's canonical JSON — so that two stacks with the same
        graphs but another noise convention, OOD threshold, normalisation or perception are not "the same"."""
        return {**self.manifest.hashes(), MANIFEST_HASH_KEY: self._manifest_sha256}

    def _file(self, role: StackRole) -> str:
        return self.manifest.files.get(role).file

    def encode(self, points: npt.ArrayLike) -> F32:
        """Latents (B, latent) of clouds (B, points, 3) [m, task frame]."""
        p = _f32("points", points, (None, self.manifest.points, 3))
        (z,) = self._sessions[StackRole.ENCODER].run(["latent"], {"points": p})
        return _checked(self._file(StackRole.ENCODER), "latent", z, (p.shape[0], self.manifest.latent))

    def decode(self, latent: npt.ArrayLike) -> F32:
        """Reconstructed clouds (B, points, 3) [m] of latents (B, latent)."""
        z = _f32("latent", latent, (None, self.manifest.latent))
        (p,) = self._sessions[StackRole.DECODER].run(["points"], {"latent": z})
        return _checked(self._file(StackRole.DECODER), "points", p, (z.shape[0], self.manifest.points, 3))

    def reconstruction_error(self, points: npt.ArrayLike) -> float:
        """OOD metric of a cloud (points, 3) [m]: Chamfer distance [m²] to its encode→decode result."""
        p = _f32("points", points, (self.manifest.points, 3))
        recon = self.decode(self.encode(p[None]))[0]
        return chamfer_distance(p, recon)

    def reward(self, latent: npt.ArrayLike, eef: npt.ArrayLike) -> F32:
        """Per-step learned reward (N,) of end-effector positions (N, 3) [m] in the scene of ``latent``.

        ``latent``: shape (latent,) or (1, latent). A trajectory's return is the sum over its positions (the
        start and every step); normalise with ``manifest.return_normalisation``.
        """
        z = _f32(
            "latent",
            np.reshape(latent, (1, -1)) if np.ndim(latent) == 1 else latent,
            (1, self.manifest.latent),
        )
        e = _f32("eef", eef, (None, 3))
        (r,) = self._sessions[StackRole.REWARD].run(["reward"], {"latent": z, "eef": e})
        return _checked(self._file(StackRole.REWARD), "reward", r, (e.shape[0],))

    def policy(self, latent: npt.ArrayLike, eef: npt.ArrayLike) -> PolicyOutput:
        """Raw action means (N, 3) and log-std (3,) at end-effector positions (N, 3) [m].

        Sample ``raw = mean + manifest.noise.effective_std(log_std) · ε`` and squash with
        ``manifest.action_box.squash(raw)`` to get the absolute next position [m, task frame].
        """
        z = _f32(
            "latent",
            np.reshape(latent, (1, -1)) if np.ndim(latent) == 1 else latent,
            (1, self.manifest.latent),
        )
        e = _f32("eef", eef, (None, 3))
        mean, log_std = self._sessions[StackRole.POLICY].run(["mean", "log_std"], {"latent": z, "eef": e})
        f = self._file(StackRole.POLICY)
        return PolicyOutput(_checked(f, "mean", mean, (e.shape[0], 3)), _checked(f, "log_std", log_std, (3,)))

    def effective_std(self, log_std: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Sampling std (3,) for ``log_std`` (3,) under the manifest's noise convention."""
        return self.manifest.noise.effective_std(log_std)


def load_stack(
    directory: str | Path = DEFAULT_STACK_DIR,
    providers: tuple[str, ...] = ("CPUExecutionProvider",),
    intra_op_threads: int = 1,
    inter_op_threads: int = 1,
) -> ModelStack:
    """Verify and load the stack in ``directory``.

    Raises :class:`~models.errors.StackNotFoundError` (no folder / no manifest),
    :class:`~models.errors.ManifestError` (invalid manifest) or
    :class:`~models.errors.StackVerificationError` naming the file, field, expected and found value for the
    first mismatching file (hash, graph I/O).
    """
    d = Path(directory)
    if not d.is_dir():
        hint = (
            " (the shipped default stack does not exist yet; pass a stack folder)"
            if d == DEFAULT_STACK_DIR
            else ""
        )
        raise StackNotFoundError(f"no model stack folder at {d}{hint}")
    settings = SessionSettings(
        providers=tuple(providers), intra_op_threads=intra_op_threads, inter_op_threads=inter_op_threads
    )
    manifest = load_manifest(d)
    sessions: dict[StackRole, ort.InferenceSession] = {}
    data: dict[StackRole, bytes] = {}
    for role in StackRole:
        vf = open_verified_session(d, manifest.files.get(role), settings)
        if vf.issues or vf.session is None or vf.data is None:
            raise vf.issues[0].to_error(len(vf.issues) - 1)
        sessions[role] = vf.session
        data[role] = vf.data
    return ModelStack(d, manifest, sessions, settings, data)
