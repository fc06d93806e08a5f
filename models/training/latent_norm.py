"""Latent standardisation for the reward and policy networks, folded into their first layers at export.

The encoder's latent (ReLU then max-pool) has tiny, very unequal spreads: over the mock cell's clouds the
per-dimension std has median ≈ 1e-6 and max ≈ 4e-3, and the attachment point lives in low-variance
directions. An MLP fed the raw latent cannot find them (measured: an MLP regressing the attachment from 3,200
raw latents, median error 9.5 mm, 13 % within 5 mm; from standardised latents 2.8 mm, 85 % — a ridge
regression 3.0 mm / 82 %). So the reward, policy and BC nets train on ``(z − μ) / σ`` (μ, σ over the
autoencoder training clouds' latents, σ += 1e-6). The exported graphs take the raw latent and standardise it
with two ops in front of the paper's layers (:class:`models.networks.LatentStandardisation`, via
``StackNetworks.latent_norm``). :func:`fold_reward` / :func:`fold_policy` fold the map into the first layer
instead (W' = W / σ per column, b' = b − W (μ / σ)): the same function, but with μ/σ up to ≈ 400 on the
scaled-input encoder's latents float32 loses ≈ 400× the rounding in it (the export parity check, 1e-5, then
failed by up to 1e-4), so the export no longer uses them; they stay for comparison and the tests.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch

from models.errors import ModelError
from models.networks import ActorCritic, RewardNet

__all__ = ["SIGMA_FLOOR", "LatentNorm", "fold_affine_input", "fold_policy_input", "fold_reward", "fold_policy"]

SIGMA_FLOOR = 1e-6
"""Added to every latent dimension's std (dead dimensions: std 0)."""


@dataclass(frozen=True, eq=False)
class LatentNorm:
    """Per-dimension mean and std (latent,) of the training latents."""

    mean: npt.NDArray[np.float32]
    std: npt.NDArray[np.float32]

    @classmethod
    def fit(cls, latents: npt.ArrayLike) -> LatentNorm:
        z = np.asarray(latents, np.float64)
        return cls(z.mean(0).astype(np.float32), (z.std(0) + SIGMA_FLOOR).astype(np.float32))

    def apply(self, latents: npt.ArrayLike) -> npt.NDArray[np.float32]:
        """Standardised latents, shape of ``latents`` (..., latent)."""
        out: npt.NDArray[np.float32] = ((np.asarray(latents, np.float32) - self.mean) / self.std).astype(
            np.float32
        )
        return out

    def to_dict(self) -> dict[str, list[float]]:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}


def fold_affine_input(
    layer: torch.nn.Linear | torch.nn.Conv1d, cols: slice, offset: np.ndarray, scale: np.ndarray
) -> None:
    """Fold an input normalisation ``(x − offset)/scale`` on the input channels ``cols`` of ``layer`` (a
    Linear, or a kernel-1 Conv1d) into its weight and bias (in place, in float64), so the layer takes raw
    ``x``. ``offset``/``scale``: one value per channel. W' = W / scale per column, b' = b − W' · offset."""
    if layer.bias is None or (isinstance(layer, torch.nn.Conv1d) and layer.kernel_size != (1,)):
        raise ModelError(f"fold_affine_input needs a Linear or kernel-1 Conv1d with a bias, got {layer}")
    mu = torch.as_tensor(offset, dtype=torch.float64)
    sd = torch.as_tensor(scale, dtype=torch.float64)
    with torch.no_grad():
        w = layer.weight.detach().to(torch.float64).reshape(layer.weight.shape[0], -1)  # (out, in)
        w_in = w[:, cols] / sd
        b = layer.bias.detach().to(torch.float64) - w_in @ mu
        w[:, cols] = w_in
        layer.weight.copy_(w.reshape(layer.weight.shape).to(layer.weight.dtype))
        layer.bias.copy_(b.to(layer.bias.dtype))


def fold_policy_input(policy: ActorCritic, cols: slice, offset: np.ndarray, scale: np.ndarray) -> ActorCritic:
    """A copy of ``policy`` with ``(x − offset)/scale`` on the observation columns ``cols`` folded into the
    first layer of its actor and its critic."""
    out = copy.deepcopy(policy)
    for seq in (out.actor, out.critic):
        first = seq[0]
        assert isinstance(first, torch.nn.Linear)
        fold_affine_input(first, cols, offset, scale)
    return out


def fold_reward(net: RewardNet, norm: LatentNorm) -> RewardNet:
    """A copy of ``net`` (trained on standardised latents) that takes raw latents."""
    out = copy.deepcopy(net)
    fold_affine_input(out.obj_fc1, slice(0, out.obj_fc1.in_features), norm.mean, norm.std)
    return out


def fold_policy(policy: ActorCritic, norm: LatentNorm) -> ActorCritic:
    """A copy of ``policy`` (trained on standardised latents) that takes raw latents (actor and critic)."""
    return fold_policy_input(policy, policy.latent_slice(), norm.mean, norm.std)
