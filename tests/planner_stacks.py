"""Hand-built model stacks for the planner tests (real torch networks, real ONNX export, real onnxruntime);
``tests/test_planner_stacks.py`` checks that the hand-set weights do what the planner tests rely on.

- :func:`set_constant_policy`: action mean = a constant raw vector b (zero last-layer weights + bias), so the
  squashed mean position is ``box.squash(b)`` from anywhere: the policy provably heads for a known point.
- :func:`set_affine_policy`: action mean = M·eef + d exactly. The actor is Linear → SELU → … → Linear; the
  first three layers carry eef + B (B = 1 m keeps every pre-activation positive, where SELU is the linear
  map x ↦ λx, λ = SELU's scale), so mean = (M/λ³)·λ³(eef + B) + (d − M·B).
- :func:`set_plane_decoder`: the decoder ignores the latent and always outputs a fixed cloud (zero fc3
  weights, the cloud in fc3's bias, laid out channel-major as the authors' (B, 3, N) reshape).
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import numpy.typing as npt
import torch

from models.defaults import PAPER_ACTION_BOX, paper_stack_spec
from models.export import StackNetworks, export_graph, export_stack
from models.manifest import NoiseConvention, NoiseSpec, StackRole, load_manifest, write_manifest
from models.stack import ModelStack, load_stack
from models.verify import sha256_hex

SELU_SCALE = 1.0507009873554804934193349852946
LO = np.asarray(PAPER_ACTION_BOX.min)
HI = np.asarray(PAPER_ACTION_BOX.max)


def logit_of_position(p: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Raw action whose squash is position ``p`` [m], shape (..., 3) (inverse of ``Box3.squash``)."""
    u = (np.asarray(p, dtype=np.float64) - LO) / (HI - LO)
    out: npt.NDArray[np.float64] = np.log(u) - np.log1p(-u)
    return out


def set_log_std(nets: StackNetworks, sigma: float) -> None:
    """Policy log-std := log(sigma) on every axis."""
    with torch.no_grad():
        nets.policy.log_std.fill_(math.log(sigma))


def set_constant_policy(nets: StackNetworks, raw_mean: npt.ArrayLike, sigma: float) -> None:
    """Action mean = ``raw_mean`` (3,) everywhere; log-std = log(sigma)."""
    last = nets.policy.actor[-1]
    assert isinstance(last, torch.nn.Linear)
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.as_tensor(np.asarray(raw_mean, dtype=np.float32)))
    set_log_std(nets, sigma)


def set_affine_policy(
    nets: StackNetworks, M: npt.ArrayLike, d: npt.ArrayLike, sigma: float, B: float = 1.0
) -> None:
    """Action mean = M·eef + d exactly, M shape (3, 3), d shape (3,); log-std = log(sigma)."""
    p = nets.policy
    linears = [m for m in p.actor if isinstance(m, torch.nn.Linear)]
    assert len(linears) == 4
    M_ = torch.as_tensor(np.asarray(M, dtype=np.float64))
    d_ = torch.as_tensor(np.asarray(d, dtype=np.float64))
    with torch.no_grad():
        first = linears[0]
        first.weight.zero_()
        first.bias.zero_()
        cols = range(p.eef_slice().start, p.eef_slice().stop)
        for i, c in enumerate(cols):
            first.weight[i, c] = 1.0
            first.bias[i] = B
        for lin in linears[1:3]:
            lin.weight.zero_()
            lin.bias.zero_()
            for i in range(3):
                lin.weight[i, i] = 1.0
        last = linears[3]
        last.weight.zero_()
        last.weight[:, :3] = (M_ / SELU_SCALE**3).float()
        last.bias.copy_((d_ - M_ @ torch.full((3,), B, dtype=torch.float64)).float())
    set_log_std(nets, sigma)


def set_plane_decoder(nets: StackNetworks, cloud: npt.ArrayLike) -> None:
    """The decoder outputs ``cloud`` (points, 3) [m] for every latent."""
    c = np.asarray(cloud, dtype=np.float32)
    dec = nets.decoder
    assert c.shape == (dec.n_points, 3)
    with torch.no_grad():
        dec.fc3.weight.zero_()
        dec.fc3.bias.copy_(torch.as_tensor(np.ascontiguousarray(c.T).reshape(-1)))


def plane_grid(z: float = 0.03, n: int = 16) -> npt.NDArray[np.float64]:
    """n × n grid on the plane z [m] over x ∈ [−0.1, 0.1], y ∈ [−0.5, −0.4], shape (n², 3)."""
    x, y = np.meshgrid(np.linspace(-0.1, 0.1, n), np.linspace(-0.5, -0.4, n))
    return np.column_stack([x.ravel(), y.ravel(), np.full(n * n, z)])


def export(nets: StackNetworks, out: Path, **spec: object) -> ModelStack:
    """Export ``nets`` (paper sizes, box, start) to ``out`` and load the verified stack."""
    spec_ = paper_stack_spec(data="planner test (hand-built)", tool="tests", **spec)  # type: ignore[arg-type]
    export_stack(nets, spec_, out)
    return load_stack(out)


def with_replaced_graph(src: Path, dst: Path, role: StackRole, nets: StackNetworks) -> ModelStack:
    """A copy of the stack in ``src`` whose ``role`` graph is re-exported from ``nets`` WITHOUT the parity
    check (so a graph producing NaN can be written), its sha256 updated in the manifest: a real, verified
    stack whose network misbehaves."""
    shutil.copytree(src, dst)
    m = load_manifest(dst)
    data = export_graph(role, nets, m.spec())
    spec = m.files.get(role)
    (dst / spec.file).write_bytes(data)
    files = m.files.model_copy(update={role.value: spec.model_copy(update={"sha256": sha256_hex(data)})})
    write_manifest(m.model_copy(update={"files": files}), dst)
    return load_stack(dst)


def with_noise(src: Path, dst: Path, convention: NoiseConvention) -> ModelStack:
    """A copy of the stack in ``src`` whose manifest says ``convention`` (same ONNX bytes and hashes)."""
    shutil.copytree(src, dst)
    m = load_manifest(dst)
    write_manifest(m.model_copy(update={"noise": NoiseSpec(convention=convention)}), dst)
    return load_stack(dst)
