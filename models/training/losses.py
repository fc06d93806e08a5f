"""Point-cloud reconstruction losses for the autoencoder: Chamfer distance and the Earth Mover's Distance.

Both are in m² (mean squared point distance), like :func:`models.ood.chamfer_distance`, so the one-fifth rule
(FACTS §1: λ such that λ·EMD ≈ CD / 5 at initialisation) compares like with like.

- :func:`chamfer_loss`: ``mean_a min_b ‖a − b‖² + mean_b min_a ‖a − b‖²`` per cloud, averaged over the batch
  (the authors' ``ChamferLoss`` divided by the number of points).
- :func:`sinkhorn_emd`: the EMD (optimal one-to-one matching of two equal-size clouds, mean matched squared
  distance) approximated by entropic optimal transport — Sinkhorn iterations in the log domain, batched in
  torch, differentiable (the gradient flows through the transport plan's cost, the plan itself is detached:
  the envelope theorem gives the gradient of the regularised OT cost w.r.t. the costs as the plan).
- :func:`assignment_emd`: the EXACT EMD of a subset of the batch — the optimal matching of each cloud pair by
  the Hungarian algorithm (``scipy.optimize.linear_sum_assignment``, ≈ 5 ms per 256-point pair here) on the
  detached costs, then the mean matched squared distance in torch (differentiable w.r.t. both clouds).
  This is what autoencoder training uses: Sinkhorn on 300 × 256 × 256 costs takes seconds per batch on
  this 2-core CPU, the assignment on 16 clouds of the batch ≈ 0.08 s.
- :func:`exact_emd`: the same exact EMD in numpy for one pair (tests, evaluation).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import torch
from scipy.optimize import linear_sum_assignment

from models.errors import ModelInputError

__all__ = ["pairwise_sq", "chamfer_loss", "sinkhorn_emd", "assignment_emd", "exact_emd"]


def _check(a: torch.Tensor, b: torch.Tensor) -> None:
    if a.dim() != 3 or b.dim() != 3 or a.shape[0] != b.shape[0] or a.shape[2] != 3 or b.shape[2] != 3:
        raise ModelInputError(f"clouds must have shapes (B, N, 3) and (B, M, 3), got {a.shape}, {b.shape}")


def pairwise_sq(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Squared distances [m²] between clouds a (B, N, 3) and b (B, M, 3) → (B, N, M).

    ‖a‖² + ‖b‖² − 2 a·b by a batched matrix product, centred on a's mean first (round-off: the clouds sit
    ~0.45 m from the origin, their spread is ~0.1 m), clipped at 0.
    """
    _check(a, b)
    c = a.mean(dim=1, keepdim=True).detach()
    x, y = a - c, b - c
    d = (x * x).sum(-1)[:, :, None] + (y * y).sum(-1)[:, None, :] - 2.0 * torch.bmm(x, y.transpose(1, 2))
    return d.clamp_min(0.0)


def chamfer_loss(a: torch.Tensor, b: torch.Tensor, reduce: bool = True) -> torch.Tensor:
    """Symmetric Chamfer distance [m²] of clouds a (B, N, 3), b (B, M, 3): scalar mean, or (B,) unreduced."""
    d = pairwise_sq(a, b)
    per = d.min(dim=2).values.mean(dim=1) + d.min(dim=1).values.mean(dim=1)
    return per.mean() if reduce else per


def sinkhorn_emd(
    a: torch.Tensor,
    b: torch.Tensor,
    blur: float = 0.02,
    iterations: int = 40,
    reduce: bool = True,
) -> torch.Tensor:
    """Entropic approximation of the EMD [m²] between equal-size clouds a, b (B, N, 3).

    Uniform weights 1/N on both sides; cost C = ‖a_i − b_j‖²; entropic regularisation ε = ``blur`` · mean(C)
    per cloud pair (scale-free); ``iterations`` log-domain Sinkhorn updates of the dual potentials. Returns
    Σ_ij P_ij C_ij (the transport cost of the plan P, = mean matched squared distance for a permutation),
    scalar mean over the batch or (B,) unreduced. As ε → 0 and iterations → ∞ it tends to the exact EMD
    (:func:`exact_emd`); with the defaults it is within a few percent on 256-point clouds (tested).
    """
    _check(a, b)
    if a.shape[1] != b.shape[1]:
        raise ModelInputError(f"EMD needs equal-size clouds, got {a.shape[1]} and {b.shape[1]} points")
    if not (blur > 0 and iterations >= 1):
        raise ModelInputError(f"need blur > 0 and iterations >= 1, got {blur}, {iterations}")
    c = pairwise_sq(a, b)  # (B, N, N)
    n = c.shape[1]
    with torch.no_grad():
        eps = (blur * c.mean(dim=(1, 2), keepdim=True)).clamp_min(1e-12)  # (B, 1, 1)
        k = -c / eps
        log_w = -float(np.log(n))
        f = torch.zeros(c.shape[0], n, 1, dtype=c.dtype)
        g = torch.zeros(c.shape[0], 1, n, dtype=c.dtype)
        for _ in range(iterations):
            f = log_w - torch.logsumexp(k + g, dim=2, keepdim=True)
            g = log_w - torch.logsumexp(k + f, dim=1, keepdim=True)
        plan = torch.exp(k + f + g)  # rows and columns sum to ≈ 1/N
    per = (plan * c).sum(dim=(1, 2))
    return per.mean() if reduce else per


def exact_emd(a: npt.ArrayLike, b: npt.ArrayLike) -> float:
    """Exact EMD [m²]: mean squared distance of the optimal matching of clouds (N, 3) and (N, 3)."""
    x = np.asarray(a, dtype=np.float64)
    y = np.asarray(b, dtype=np.float64)
    if x.ndim != 2 or x.shape != y.shape or x.shape[1] != 3:
        raise ModelInputError(f"exact_emd needs two (N, 3) clouds of the same size, got {x.shape}, {y.shape}")
    c = ((x[:, None, :] - y[None, :, :]) ** 2).sum(-1)
    rows, cols = linear_sum_assignment(c)
    return float(c[rows, cols].mean())


def assignment_emd(a: torch.Tensor, b: torch.Tensor, subset: int | None = None) -> torch.Tensor:
    """Exact EMD [m²] (mean matched squared distance of the optimal matching), averaged over the first
    ``subset`` cloud pairs of a, b (B, N, 3) (all when None); differentiable through the matched distances."""
    _check(a, b)
    if a.shape[1] != b.shape[1]:
        raise ModelInputError(f"EMD needs equal-size clouds, got {a.shape[1]} and {b.shape[1]} points")
    m = a.shape[0] if subset is None else max(1, min(int(subset), a.shape[0]))
    c = pairwise_sq(a[:m], b[:m])
    cost = c.detach().to(torch.float64).numpy()
    cols = np.empty((m, a.shape[1]), dtype=np.int64)
    for i in range(m):
        _, cols[i] = linear_sum_assignment(cost[i])
    idx = torch.from_numpy(cols)[:, :, None]
    return torch.gather(c, 2, idx).mean()
