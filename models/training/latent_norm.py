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

from models.networks import ActorCritic, RewardNet

__all__ = ["SIGMA_FLOOR", "LatentNorm", "fold_affine_input", "fold_reward", "fold_policy"]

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


def fold_affine_input(linear: torch.nn.Linear, cols: slice, offset: np.ndarray, scale: np.ndarray) -> None:
    """Fold an input normalisation ``(x − offset)/scale`` on the input columns ``cols`` of ``linear`` into its
    weight and bias (in place, in float64), so the layer takes raw ``x``. ``offset``/``scale``: one value per
    column."""
    mu = torch.as_tensor(offset, dtype=torch.float64)
    sd = torch.as_tensor(scale, dtype=torch.float64)
    with torch.no_grad():
        w = linear.weight.detach().to(torch.float64)
        w_in = w[:, cols] / sd
        b = linear.bias.detach().to(torch.float64) - w_in @ mu
        w[:, cols] = w_in
        linear.weight.copy_(w.to(linear.weight.dtype))
        linear.bias.copy_(b.to(linear.bias.dtype))


def _fold(linear: torch.nn.Linear, cols: slice, norm: LatentNorm) -> None:
    """Fold ``(z − μ)/σ`` on the input columns ``cols`` of ``linear`` into it (in place)."""
    fold_affine_input(linear, cols, norm.mean, norm.std)


def fold_reward(net: RewardNet, norm: LatentNorm) -> RewardNet:
    """A copy of ``net`` (trained on standardised latents) that takes raw latents."""
    out = copy.deepcopy(net)
    _fold(out.obj_fc1, slice(0, out.obj_fc1.in_features), norm)
    return out


def fold_policy(policy: ActorCritic, norm: LatentNorm) -> ActorCritic:
    """A copy of ``policy`` (trained on standardised latents) that takes raw latents (actor and critic)."""
    out = copy.deepcopy(policy)
    for seq in (out.actor, out.critic):
        first = seq[0]
        assert isinstance(first, torch.nn.Linear)
        _fold(first, out.latent_slice(), norm)
    return out
