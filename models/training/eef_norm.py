"""End-effector input scaling for the reward and policy networks, folded into their first layers at export.

The networks see the tip position in metres, and the workspace box is small (0.2 × 0.1 × 0.07 m): at the
default initialisation the first layer's pre-activations vary by ≈ 0.1 over the whole box, so a reward
peaked within a few mm of the attachment needs first-layer weights hundreds of times larger than their
initial size, which Adam (lr 1.5e-3) does not reach in the ≈ 1,000 T-REX steps here. Measured with the
reward proxy (argmax of the learned reward over an 81 × 81 grid of the attachment plane, 100 held-out
scenes, K = 60, aim noise 2 cm, 1,000 steps × 500 pairs): without the scaling the peak stays ≈ 14–16 mm
from the attachment (as a constant guess); with it, 4.9 mm median, 51 % within 5 mm (training scenes 2.5 mm).

So the reward, policy and BC nets train on ``(eef − c) / h`` with c the action box's centre and h its
half-size per axis (the box maps to [−1, 1]³, :class:`~models.training.box_norm.BoxNorm`), and
:func:`fold_reward_eef` / :func:`fold_policy_eef` fold
that affine map into the first layer that sees the end effector — the exported graphs take metres, with the
paper's architecture unchanged (W' = W / h per column, b' = b − W (c / h)).
"""

from __future__ import annotations

import copy

from models.networks import ActorCritic, RewardNet
from models.training.box_norm import BoxNorm
from models.training.latent_norm import fold_affine_input, fold_policy_input

__all__ = ["fold_reward_eef", "fold_policy_eef"]


def fold_reward_eef(net: RewardNet, norm: BoxNorm) -> RewardNet:
    """A copy of ``net`` (trained on scaled positions) that takes positions in metres."""
    out = copy.deepcopy(net)
    fold_affine_input(out.eef_fc1, slice(0, 3), norm.centre, norm.half)
    return out


def fold_policy_eef(policy: ActorCritic, norm: BoxNorm) -> ActorCritic:
    """A copy of ``policy`` (trained on scaled positions) that takes positions in metres (actor, critic)."""
    return fold_policy_input(policy, policy.eef_slice(), norm.centre, norm.half)
