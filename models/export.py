"""torch → ONNX export of the four networks, with a parity check, and writing a complete stack folder.

Needs the ``train`` extra (torch). Graphs are exported with the TorchScript exporter (``dynamo=False``: the
dynamo exporter needs ``onnxscript``, which is not a dependency), opset 17, batch axes symbolic (``B`` for
clouds/latents, ``N`` for end-effector positions), float32, I/O exactly :func:`models.manifest.contract_io`.

Every exported graph is run in onnxruntime on seeded inputs drawn from the task volume (latents from the
stack's own when the caller passes them, ``StackNetworks.parity_latents``) and compared with the torch
module (:func:`check_parity`); the stack is refused if any output differs by more than ``tol · max(1, |torch
value|)`` (default tol 1e-5: absolute for |y| ≤ 1, relative above). The largest
differences are recorded in the manifest's ``provenance.metrics`` (``parity_max_abs.<role>``). Finally the
written folder is verified with :func:`models.verify.verify_stack` exactly as the runtime will.
"""

from __future__ import annotations

import io
import shutil
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from models.errors import ExportParityError, ModelError
from models.manifest import (
    FileSpec,
    Manifest,
    ObservationPart,
    StackFiles,
    StackRole,
    StackSpec,
    contract_io,
    write_manifest,
)
from models.networks import (
    ActorCritic,
    LatentStandardisation,
    PointCloudAutoEncoder,
    PointCloudDecoder,
    PointCloudEncoder,
    PolicyGraph,
    RewardGraph,
    RewardNet,
)
from models.session import SessionSettings, create_session
from models.verify import sha256_hex, verify_stack

__all__ = [
    "OPSET",
    "PARITY_TOL",
    "StackNetworks",
    "export_graph",
    "graph_module",
    "parity_inputs",
    "check_parity",
    "export_stack",
]

OPSET = 17
PARITY_TOL = 1e-5


@dataclass(frozen=True)
class StackNetworks:
    """The four torch networks of a stack (eval mode is set on export).

    ``parity_latents``: optional real latents of the stack's own encoder, shape (M, latent) float32, drawn
    from for the parity check's latent inputs (:func:`parity_inputs`). Nets trained on standardised latents
    (:mod:`models.training.latent_norm`) scale nearly constant latent dimensions by up to 1e6, so on
    arbitrary latents their outputs are huge and a float32 graph cannot match torch to 1e-5 relative; the
    stack's own latents are what the runtime feeds them.
    """

    encoder: PointCloudEncoder
    decoder: PointCloudDecoder
    reward: RewardNet
    policy: ActorCritic
    parity_latents: np.ndarray | None = field(default=None, compare=False, repr=False)
    latent_norm: LatentStandardisation | None = field(default=None, compare=False, repr=False)
    """The reward and policy were trained on standardised latents: their graphs standardise the raw latent
    with this first."""

    def __post_init__(self) -> None:
        kinds = {
            "encoder": PointCloudEncoder,
            "decoder": PointCloudDecoder,
            "reward": RewardNet,
            "policy": ActorCritic,
        }
        for name, cls in kinds.items():
            if not isinstance(getattr(self, name), cls):
                raise ModelError(f"{name} must be a {cls.__name__}, got {type(getattr(self, name)).__name__}")
        lat = {self.encoder.latent, self.decoder.latent, self.reward.latent, self.policy.latent}
        if len(lat) != 1:
            raise ModelError(
                f"all networks must share one latent size, got encoder {self.encoder.latent}, "
                f"decoder {self.decoder.latent}, reward {self.reward.latent}, policy {self.policy.latent}"
            )
        ln = self.latent_norm
        if ln is not None and (not isinstance(ln, LatentStandardisation) or ln.mean.shape != (self.encoder.latent,)):
            raise ModelError(
                f"latent_norm must be a LatentStandardisation of {self.encoder.latent} dimensions, got "
                f"{getattr(getattr(ln, 'mean', None), 'shape', type(ln).__name__)}"
            )
        pl = self.parity_latents
        if pl is not None and (
            not isinstance(pl, np.ndarray)
            or pl.ndim != 2
            or pl.shape[0] < 1
            or pl.shape[1] != self.encoder.latent
            or not np.all(np.isfinite(pl))
        ):
            raise ModelError(
                f"parity_latents must be a finite array (M >= 1, {self.encoder.latent}), got "
                f"{getattr(pl, 'shape', type(pl).__name__)}"
            )

    @classmethod
    def random(
        cls,
        seed: int,
        points: int = 256,
        latent: int = 256,
        layout: tuple[ObservationPart, ObservationPart] = (ObservationPart.LATENT, ObservationPart.EEF),
    ) -> StackNetworks:
        """Freshly initialised networks (seeded): for smoke stacks, tests and benchmarks, not for use."""
        gen_state = torch.random.get_rng_state()
        try:
            torch.manual_seed(seed)
            ae = PointCloudAutoEncoder(n_points=points, latent=latent)
            reward = RewardNet(latent=latent)
            policy = ActorCritic(latent=latent, layout=layout)
        finally:
            torch.random.set_rng_state(gen_state)
        return cls(encoder=ae.encoder, decoder=ae.decoder, reward=reward, policy=policy)


def graph_module(role: StackRole, nets: StackNetworks) -> nn.Module:
    """The module exported for ``role`` (encoder/decoder themselves, or the reward/policy graph wrapper)."""
    if role is StackRole.ENCODER:
        return nets.encoder
    if role is StackRole.DECODER:
        return nets.decoder
    if role is StackRole.REWARD:
        return RewardGraph(nets.reward, nets.latent_norm)
    return PolicyGraph(nets.policy, nets.latent_norm)


def parity_inputs(
    role: StackRole,
    spec: StackSpec,
    rng: np.random.Generator,
    batch: int = 3,
    n: int = 64,
    latents: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """Seeded float32 inputs for ``role``: clouds uniform in the perception crop box [m]; latents drawn from
    ``latents`` (M, latent) when given (the stack's own, :class:`StackNetworks`), else in the encoder's range
    (non-negative after ReLU/max-pool: |N(0,1)|); eef uniform in an enlarged action box [m].

    Shapes: points (batch, points, 3); latent (batch, latent) or (1, latent); eef (n, 3).
    """
    lo, hi = np.asarray(spec.perception.crop_min), np.asarray(spec.perception.crop_max)

    def latent(k: int) -> np.ndarray:
        if latents is None:
            return np.abs(rng.standard_normal((k, spec.latent))).astype(np.float32)
        return np.asarray(latents, np.float32)[rng.integers(0, len(latents), k)]

    if role is StackRole.ENCODER:
        return {"points": (lo + (hi - lo) * rng.random((batch, spec.points, 3))).astype(np.float32)}
    if role is StackRole.DECODER:
        return {"latent": latent(batch)}
    blo, bhi = np.asarray(spec.action_box.min), np.asarray(spec.action_box.max)
    pad = 0.5 * (bhi - blo)
    eef = (blo - pad) + (bhi - blo + 2 * pad) * rng.random((n, 3))
    return {"latent": latent(1), "eef": eef.astype(np.float32)}


def export_graph(role: StackRole, nets: StackNetworks, spec: StackSpec, opset: int = OPSET) -> bytes:
    """ONNX bytes of ``role``'s graph with the contract's names and symbolic axes."""
    if opset < 17:
        raise ModelError(f"opset must be >= 17, got {opset}")
    module = graph_module(role, nets).eval()
    ins, outs = contract_io(role, spec.points, spec.latent)
    example = parity_inputs(role, spec, np.random.default_rng(0), latents=nets.parity_latents)
    args = tuple(torch.from_numpy(example[t.name]) for t in ins)
    dynamic = {t.name: {i: d for i, d in enumerate(t.shape) if isinstance(d, str)} for t in (*ins, *outs)}
    dynamic = {k: v for k, v in dynamic.items() if v}
    buf = io.BytesIO()
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")
        torch.onnx.export(  # the TorchScript exporter writes to file objects too
            module,
            args,
            buf,  # type: ignore[arg-type]
            dynamo=False,
            opset_version=opset,
            input_names=[t.name for t in ins],
            output_names=[t.name for t in outs],
            dynamic_axes=dynamic,
            do_constant_folding=False,
        )
    return buf.getvalue()


def check_parity(
    role: StackRole,
    onnx_bytes: bytes,
    nets: StackNetworks,
    spec: StackSpec,
    seed: int = 1,
    tol: float = PARITY_TOL,
) -> float:
    """Largest |onnx − torch| over ``role``'s outputs on seeded inputs; :class:`ExportParityError` if any
    element exceeds ``tol · max(1, |torch|)``."""
    module = graph_module(role, nets).eval()
    feeds = parity_inputs(role, spec, np.random.default_rng(seed), latents=nets.parity_latents)
    _, outs = contract_io(role, spec.points, spec.latent)
    session = create_session(onnx_bytes, SessionSettings())
    got = session.run([t.name for t in outs], feeds)
    with torch.no_grad():
        ref = module(*(torch.from_numpy(v) for v in feeds.values()))
    refs = ref if isinstance(ref, tuple) else (ref,)
    worst = 0.0
    for t, g, r in zip(outs, got, refs, strict=False):
        r_np = r.detach().numpy()
        if g.shape != r_np.shape:
            raise ExportParityError(
                f"{role.value}: output {t.name} shape onnx {g.shape} vs torch {r_np.shape}"
            )
        diff = np.abs(g.astype(np.float64) - r_np.astype(np.float64))
        bound = tol * np.maximum(1.0, np.abs(r_np.astype(np.float64)))
        if not np.all(diff <= bound):
            i = int(np.argmax(diff - bound))
            raise ExportParityError(
                f"{role.value}: output {t.name} differs from torch by {diff.flat[i]:.3g} at flat index {i} "
                f"(allowed {bound.flat[i]:.3g}; tol {tol})"
            )
        worst = max(worst, float(diff.max(initial=0.0)))
    return worst


def export_stack(
    nets: StackNetworks,
    spec: StackSpec,
    out_dir: str | Path,
    overwrite: bool = False,
    tol: float = PARITY_TOL,
    opset: int = OPSET,
) -> Manifest:
    """Export ``nets`` to a verified stack folder ``out_dir`` described by ``spec``; returns the manifest.

    Refuses a non-empty ``out_dir`` unless ``overwrite``. Writes into a sibling temporary folder first and
    renames it into place after parity and verification pass, so a failed export leaves no half stack.
    """
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not overwrite:
        raise ModelError(f"{out} exists and is not empty; pass overwrite=True (CLI: --force) to replace it")
    if nets.encoder.latent != spec.latent or nets.decoder.n_points != spec.points:
        raise ModelError(
            f"networks (latent {nets.encoder.latent}, points {nets.decoder.n_points}) do not match "
            f"the spec (latent {spec.latent}, points {spec.points})"
        )
    if tuple(nets.policy.layout) != tuple(spec.observation.layout):
        raise ModelError(
            f"policy observation layout {[p.value for p in nets.policy.layout]} differs from "
            f"spec.observation.layout {[p.value for p in spec.observation.layout]}"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.tmp-export"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        files: dict[str, FileSpec] = {}
        metrics: dict[str, float] = dict(spec.provenance.metrics)
        for role in StackRole:
            data = export_graph(role, nets, spec, opset)
            metrics[f"parity_max_abs.{role.value}"] = check_parity(role, data, nets, spec, tol=tol)
            name = f"{role.value}.onnx"
            (tmp / name).write_bytes(data)
            ins, outs = contract_io(role, spec.points, spec.latent)
            files[role.value] = FileSpec(file=name, sha256=sha256_hex(data), inputs=ins, outputs=outs)
        prov = spec.provenance.model_copy(update={"metrics": metrics})
        final_spec = spec.model_copy(update={"provenance": prov})
        manifest = Manifest.build(final_spec, StackFiles(**files))
        write_manifest(manifest, tmp)
        verify_stack(tmp).raise_if_failed()
        if out.exists():
            shutil.rmtree(out) if out.is_dir() else out.unlink()
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return manifest
