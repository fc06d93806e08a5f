"""End-effector input scaling for the reward and policy networks, folded into their first layers at export.

The networks see the tip position in metres, and the workspace box is small (0.2 × 0.1 × 0.07 m): at the
default initialisation the first layer's pre-activations vary by ≈ 0.1 over the whole box, so a reward
peaked within a few mm of the attachment needs first-layer weights hundreds of times larger than their
initial size, which Adam (lr 1.5e-3) does not reach in the ≈ 1,000 T-REX steps here. Measured with the
reward proxy (argmax of the learned reward over an 81 × 81 grid of the attachment plane, 100 held-out
scenes, K = 60, aim noise 2 cm, 1,000 steps × 500 pairs): without the scaling the peak stays ≈ 14–16 mm
from the attachment (as a constant guess); with it, 4.9 mm median, 51 % within 5 mm (training scenes 2.5 mm).

So the reward, policy and BC nets train on ``(eef − c) / h`` with c the action box's centre and h its
half-size per axis (the box maps to [−1, 1]³), and :func:`fold_reward_eef` / :func:`fold_policy_eef` fold
that affine map into the first layer that sees the end effector — the exported graphs take metres, with the
paper's architecture unchanged (W' = W / h per column, b' = b − W (c / h)).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch

from models.errors import ModelError
from models.networks import ActorCritic, RewardNet
from models.training.latent_norm import fold_affine_input

__all__ = ["BoxNorm", "fold_reward_eef", "fold_policy_eef"]


@dataclass(frozen=True, eq=False)
class BoxNorm:
    """The affine map of a box onto [−1, 1]³: per-axis centre and half-size, shape (3,) each [m].

    Used for the end-effector positions (the action box, here) and for the encoder's input clouds (the
    perception crop box, :mod:`models.training.cloud_norm`)."""

    centre: npt.NDArray[np.float64]
    half: npt.NDArray[np.float64]

    def __post_init__(self) -> None:
        if self.centre.shape != (3,) or self.half.shape != (3,) or not np.all(self.half > 0.0):
            raise ModelError(
                f"BoxNorm needs centre (3,) and half-sizes (3,) > 0 m, got {self.centre!r}, {self.half!r}"
            )

    @classmethod
    def from_box(cls, box_min: npt.ArrayLike, box_max: npt.ArrayLike) -> BoxNorm:
        """The map of the box [box_min, box_max] (3,) [m] onto [−1, 1]³."""
        lo, hi = np.asarray(box_min, np.float64), np.asarray(box_max, np.float64)
        return cls((lo + hi) / 2.0, (hi - lo) / 2.0)

    def apply(self, eef: npt.ArrayLike) -> npt.NDArray[np.float32]:
        """Scaled positions, shape of ``eef`` (..., 3) [m] → (..., 3) dimensionless."""
        out: npt.NDArray[np.float32] = ((np.asarray(eef, np.float64) - self.centre) / self.half).astype(
            np.float32
        )
        return out

    def apply_torch(self, eef: torch.Tensor) -> torch.Tensor:
        """Torch form of :meth:`apply`: eef (..., 3) [m] → (..., 3), the dtype of ``eef``."""
        c = torch.as_tensor(self.centre, dtype=eef.dtype)
        h = torch.as_tensor(self.half, dtype=eef.dtype)
        return (eef - c) / h

    def to_dict(self) -> dict[str, list[float]]:
        return {"centre": self.centre.tolist(), "half": self.half.tolist()}


def _fold(linear: torch.nn.Linear, cols: slice, norm: BoxNorm) -> None:
    """Fold ``(e − c)/h`` on the input columns ``cols`` (3 of them) of ``linear`` into it (in place)."""
    fold_affine_input(linear, cols, norm.centre, norm.half)


def fold_reward_eef(net: RewardNet, norm: BoxNorm) -> RewardNet:
    """A copy of ``net`` (trained on scaled positions) that takes positions in metres."""
    out = copy.deepcopy(net)
    _fold(out.eef_fc1, slice(0, 3), norm)
    return out


def fold_policy_eef(policy: ActorCritic, norm: BoxNorm) -> ActorCritic:
    """A copy of ``policy`` (trained on scaled positions) that takes positions in metres (actor, critic)."""
    out = copy.deepcopy(policy)
    for seq in (out.actor, out.critic):
        first = seq[0]
        assert isinstance(first, torch.nn.Linear)
        _fold(first, out.eef_slice(), norm)
    return out
