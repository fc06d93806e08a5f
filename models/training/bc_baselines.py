"""Behavioural-cloning baselines of the paper's Fig. 6 (paper §V): BC pair, BC total, BC perfect.

- BC pair: the preferred trajectory of every training pair (with repetition, as the pairs sample them);
- BC total: the top 20 % of each scene's suboptimal trajectories by ground-truth return;
- BC perfect: expert trajectories (:meth:`SuboptimalPlanner.expert`), as many as the suboptimal ones.

Each is a supervised :class:`~models.networks.ActorCritic` actor (same architecture and observation as the
PPO policy): state (latent, eef_t) → the demonstrated next position eef_{t+1}, MSE on the squashed output in
box-normalised coordinates. Its log-std is then fitted: log of the per-axis RMS residual in raw
(pre-squash) space between the actor mean and logit(target), so the planner samples BC rollouts with the
demonstrations' own spread.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import torch

from models.networks import ActorCritic
from models.training.box_norm import BoxNorm
from models.training.config import BCConfig
from models.training.progress import progress

__all__ = ["BC_KINDS", "bc_pair_trajectories", "bc_total_trajectories", "train_bc"]

BC_KINDS = ("bc_pair", "bc_total", "bc_perfect")


def bc_pair_trajectories(pairs: npt.ArrayLike) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """(scene, trajectory) of the preferred trajectory of each pair (M, 4) → two arrays (M,)."""
    p = np.asarray(pairs, np.int64)
    chosen = np.where(p[:, 3] == 1, p[:, 2], p[:, 1])
    return p[:, 0], chosen


def bc_total_trajectories(
    returns: npt.ArrayLike, fraction: float = 0.2
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """(scene, trajectory) of the top ``fraction`` of each scene's trajectories by return (K, C)."""
    r = np.asarray(returns, np.float64)
    k, c = r.shape
    top = max(1, int(round(fraction * c)))
    order = np.argsort(-r, axis=1)[:, :top]
    return np.repeat(np.arange(k), top), order.reshape(-1)


def train_bc(
    trajectories: npt.ArrayLike,
    latents: npt.ArrayLike,
    box_min: npt.ArrayLike,
    box_max: npt.ArrayLike,
    cfg: BCConfig,
    seed: int,
    label: str,
    show_progress: bool = True,
    eef_norm: BoxNorm | None = None,
) -> ActorCritic:
    """Clone trajectories (n, T+1, 3) [m] whose scenes have latents (n, latent); returns the policy.

    ``eef_norm``: the policy observes scaled positions (as the PPO policy; fold it in at export).
    """
    tr = torch.as_tensor(np.asarray(trajectories, np.float32))
    lat = torch.as_tensor(np.asarray(latents, np.float32))
    n, t1, _ = tr.shape
    lo = torch.as_tensor(np.asarray(box_min, np.float32))
    hi = torch.as_tensor(np.asarray(box_max, np.float32))
    eef = tr[:, :-1].reshape(-1, 3)
    if eef_norm is not None:
        eef = eef_norm.apply_torch(eef)
    target = ((tr[:, 1:].reshape(-1, 3) - lo) / (hi - lo)).clamp(1e-4, 1 - 1e-4)
    traj_of = torch.arange(n).repeat_interleave(t1 - 1)
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    policy = ActorCritic(latent=lat.shape[1])
    opt = torch.optim.Adam(policy.actor.parameters(), lr=cfg.lr)
    m = eef.shape[0]
    b = min(cfg.batch, m)
    steps = (m + b - 1) // b
    with progress(label, cfg.epochs * steps, show_progress) as advance:
        for epoch in range(cfg.epochs):
            perm = torch.randperm(m, generator=gen)
            for s in range(steps):
                j = perm[s * b : (s + 1) * b]
                obs = policy.observation(lat[traj_of[j]], eef[j])
                pred = torch.sigmoid(policy.action_mean(obs))
                loss = (pred - target[j]).pow(2).mean()
                opt.zero_grad()
                loss.backward()  # type: ignore[no-untyped-call]
                opt.step()
                advance(1, epoch=epoch + 1, loss=loss.item())
    policy.eval()
    with torch.no_grad():
        res = []
        for s in range(0, m, 8192):
            obs = policy.observation(lat[traj_of[s : s + 8192]], eef[s : s + 8192])
            res.append(torch.logit(target[s : s + 8192]) - policy.action_mean(obs))
        rms = torch.cat(res).pow(2).mean(0).sqrt().clamp(1e-3, 10.0)
        policy.log_std.copy_(rms.log())
    return policy
