"""T-REX reward learning from ranked pairs of trajectories (paper §IV-B, FACTS §1).

A trajectory's predicted return is J(τ) = Σ_t r(latent, eef_t) over its 31 positions (the start included);
the loss of a pair (τ_i, τ_j) with label y (1 when τ_j is preferred) is the cross-entropy of
softmax(J(τ_i), J(τ_j)) against y — :func:`trex_loss`. Adam (lr 1.5e-3, weight decay 1e-5 as the authors),
dropout in the branches during training; seeded; the state is saved after every epoch (resumable).

Weight averaging (``average_from``, ours: stochastic weight averaging, Izmailov et al. 2018): from that fraction
of the epochs on, every :data:`AVERAGE_EVERY` optimiser steps the parameters are added into a running mean,
and the running mean is the trained net (off by default: measured, it did not raise planning success —
:class:`models.training.config.RewardConfig`).

The scene latent enters through the object branch once per trajectory (broadcast over its positions; the
branch's dropout mask is therefore shared by the positions of one trajectory), and its share of fc1 too.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from torch.optim.swa_utils import AveragedModel

from models.errors import ModelError
from models.networks import RewardNet
from models.training.checkpoint import load_checkpoint, save_checkpoint
from models.training.progress import log, progress

__all__ = [
    "AVERAGE_EVERY",
    "RewardResult",
    "trajectory_returns",
    "trex_loss",
    "pair_accuracy",
    "train_reward",
]

AVERAGE_EVERY = 20
"""Optimiser steps between two samples of the weight average (the step index within the epoch)."""


@dataclass(frozen=True, eq=False)
class RewardResult:
    """The trained reward net and its figures (accuracy on the training and held-out pairs)."""

    net: RewardNet
    train_accuracy: float
    test_accuracy: float
    history: list[dict[str, float]]


def trajectory_returns(net: RewardNet, eef: torch.Tensor, latent: torch.Tensor) -> torch.Tensor:
    """Predicted returns (B,) of trajectories eef (B, T, 3) [m] in scenes with latents (B, latent)."""
    e = net.eef_features(eef)  # (B, T, 128)
    o = net.object_features(latent)  # (B, 128)
    if net.dropout1.p == 0.0:  # fc1(cat(e, o)) = W_e e + (W_o o + b): the object share once per trajectory
        w = net.fc1.weight
        joint = F.linear(e, w[:, :128]) + F.linear(o, w[:, 128:], net.fc1.bias)[:, None, :]
        return net.head(joint).sum(dim=1)
    x = net.dropout1(torch.cat((e, o[:, None, :].expand(-1, eef.shape[1], -1)), dim=-1))
    return net.head(net.fc1(x)).sum(dim=1)


def trex_loss(returns_i: torch.Tensor, returns_j: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
    """Mean cross-entropy of softmax([J_i, J_j]) vs label (B,) ∈ {0: i preferred, 1: j preferred}."""
    logits = torch.stack((returns_i, returns_j), dim=1)
    return F.cross_entropy(logits, label)


def _batch(
    traj: torch.Tensor, latents: torch.Tensor, pairs: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    s, i, j, y = pairs[:, 0], pairs[:, 1], pairs[:, 2], pairs[:, 3]
    return traj[s, i], traj[s, j], latents[s], y


def pair_accuracy(
    net: RewardNet,
    trajectories: npt.ArrayLike,
    latents: npt.ArrayLike,
    pairs: npt.ArrayLike,
    batch: int = 4000,
) -> float:
    """Fraction of pairs (M, 4) whose preferred trajectory gets the higher predicted return (eval mode).

    trajectories (K, C, T+1, 3) [m], latents (K, latent) of the K scenes the pairs index.
    """
    net.eval()
    traj = torch.as_tensor(np.asarray(trajectories, np.float32))
    lat = torch.as_tensor(np.asarray(latents, np.float32))
    pr = torch.as_tensor(np.asarray(pairs, np.int64))
    correct = 0
    with torch.no_grad():
        for b in range(0, pr.shape[0], batch):
            ti, tj, lb, y = _batch(traj, lat, pr[b : b + batch])
            pred = (trajectory_returns(net, tj, lb) > trajectory_returns(net, ti, lb)).long()
            correct += int((pred == y).sum())
    return correct / max(1, pr.shape[0])


def _result(net: RewardNet, avg: AveragedModel | None) -> RewardNet:
    """The net a run returns: the weight average once it holds a sample, else the last iterate."""
    if avg is None or int(avg.n_averaged) == 0:
        return net
    module = avg.module
    if not isinstance(module, RewardNet):
        raise TypeError(f"the weight average holds a {type(module).__name__}, expected a RewardNet")
    return module


def train_reward(
    trajectories: npt.ArrayLike,
    latents: npt.ArrayLike,
    pairs: npt.ArrayLike,
    test: tuple[npt.ArrayLike, npt.ArrayLike, npt.ArrayLike] | None,
    epochs: int,
    batch: int,
    lr: float,
    weight_decay: float,
    seed: int,
    checkpoint: str | Path | None,
    label: str = "reward",
    min_steps: int = 0,
    show_progress: bool = True,
    latent_noise: float = 0.0,
    branch_dropout: float = 0.3,
    average_from: float | None = None,
) -> RewardResult:
    """Train a :class:`RewardNet` by T-REX on ``pairs`` (M, 4) of trajectories (K, C, T+1, 3) [m] and
    latents (K, L).

    ``test``: (trajectories, latents, pairs) of held-out scenes for the test accuracy. ``min_steps``: train
    at least this many optimiser steps (more epochs on small pair sets: the sample-efficiency runs).
    ``latent_noise``: std of Gaussian noise added to each training pair's (standardised) latent, a fresh
    draw per pair and step (regularises the reward's use of the latent; 0 = off; never at evaluation).
    ``branch_dropout``: dropout inside the two branches while training (the authors': 0.3).
    ``average_from``: in [0, 1): the returned net is the mean of the parameters sampled every
    :data:`AVERAGE_EVERY` steps from epoch ``int(average_from · epochs)`` on (None: the last iterate).
    """
    if average_from is not None and not 0.0 <= average_from < 1.0:
        raise ModelError(f"average_from must be None or within [0, 1), got {average_from!r}")
    traj = torch.as_tensor(np.asarray(trajectories, np.float32))
    lat = torch.as_tensor(np.asarray(latents, np.float32))
    pr = torch.as_tensor(np.asarray(pairs, np.int64))
    m = pr.shape[0]
    b = min(batch, m)
    steps_per_epoch = (m + b - 1) // b
    epochs = max(epochs, (min_steps + steps_per_epoch - 1) // steps_per_epoch)
    torch.manual_seed(seed)
    net = RewardNet(latent=lat.shape[1], branch_dropout=branch_dropout)
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
    gen = torch.Generator().manual_seed(seed)
    # the running mean of the parameters (torch's SWA helper); None: the last iterate is the result
    avg = AveragedModel(net) if average_from is not None else None
    avg_start = epochs if average_from is None else int(average_from * epochs)
    start, history = 0, []
    state = load_checkpoint(checkpoint) if checkpoint is not None else None
    if state is not None:
        net.load_state_dict(state["net"])
        opt.load_state_dict(state["optimizer"])
        gen.set_state(state["generator"])
        start, history = int(state["epoch"]), list(state["history"])
        if avg is not None and "average" in state:
            avg.load_state_dict(state["average"])
        log(f"{label}: resuming at epoch {start}/{epochs}")
    with progress(label, (epochs - start) * steps_per_epoch, show_progress) as advance:
        for epoch in range(start, epochs):
            net.train()
            perm = torch.randperm(m, generator=gen)
            total = 0.0
            for s in range(steps_per_epoch):
                ti, tj, lb, y = _batch(traj, lat, pr[perm[s * b : (s + 1) * b]])
                if latent_noise > 0.0:
                    lb = lb + latent_noise * torch.randn(lb.shape, generator=gen)
                loss = trex_loss(trajectory_returns(net, ti, lb), trajectory_returns(net, tj, lb), y)
                opt.zero_grad()
                loss.backward()  # type: ignore[no-untyped-call]
                opt.step()
                if avg is not None and epoch >= avg_start and s % AVERAGE_EVERY == 0:
                    avg.update_parameters(net)
                total += loss.item()
                advance(1, epoch=epoch + 1, loss=loss.item())
            rec = {"epoch": float(epoch + 1), "loss": total / steps_per_epoch}
            last = epoch + 1 == epochs
            if test is not None and (last or (epoch + 1) % 10 == 0):
                rec["test_accuracy"] = pair_accuracy(_result(net, avg), *test)
                log(
                    f"{label} epoch {epoch + 1}/{epochs}: loss {rec['loss']:.4f} "
                    f"test acc {rec['test_accuracy']:.4f}"
                )
            history.append(rec)
            if checkpoint is not None:
                save_checkpoint(
                    checkpoint,
                    {
                        "net": net.state_dict(),
                        "optimizer": opt.state_dict(),
                        "generator": gen.get_state(),
                        "epoch": epoch + 1,
                        "history": history,
                        **({"average": avg.state_dict()} if avg is not None else {}),
                    },
                )
    net = _result(net, avg)
    net.eval()
    train_acc = pair_accuracy(net, traj.numpy(), lat.numpy(), pr.numpy())
    test_acc = pair_accuracy(net, *test) if test is not None else float("nan")
    return RewardResult(net, train_acc, test_acc, history)
