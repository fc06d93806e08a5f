"""T-REX: the loss on a constructed pair is the two-way softmax cross-entropy, its gradient raises the
preferred return, and a short training on constructed preferences learns to rank held-out pairs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from models.networks import RewardNet
from models.training.reward_training import pair_accuracy, train_reward, trajectory_returns, trex_loss


def test_trex_loss_on_a_constructed_pair() -> None:
    ji, jj = torch.tensor([2.0]), torch.tensor([-1.0])
    # label 1: j preferred -> -log softmax_j = log(1 + exp(J_i - J_j))
    assert float(trex_loss(ji, jj, torch.tensor([1]))) == pytest.approx(math.log1p(math.exp(3.0)))
    assert float(trex_loss(ji, jj, torch.tensor([0]))) == pytest.approx(math.log1p(math.exp(-3.0)))
    assert float(trex_loss(ji, ji, torch.tensor([0]))) == pytest.approx(math.log(2.0))


def test_gradient_step_raises_the_preferred_return() -> None:
    torch.manual_seed(0)
    net = RewardNet(branch_dropout=0.0)
    lat = torch.rand(1, 256)
    good, bad = torch.rand(1, 31, 3), torch.rand(1, 31, 3)
    opt = torch.optim.SGD(net.parameters(), lr=1e-2)
    before = (trajectory_returns(net, good, lat) - trajectory_returns(net, bad, lat)).item()
    loss = trex_loss(trajectory_returns(net, bad, lat), trajectory_returns(net, good, lat), torch.tensor([1]))
    opt.zero_grad()
    loss.backward()
    opt.step()
    after = (trajectory_returns(net, good, lat) - trajectory_returns(net, bad, lat)).item()
    assert after > before


def test_split_returns_equal_the_layer_for_layer_forward() -> None:
    torch.manual_seed(1)
    net = RewardNet().eval()
    eef, lat = torch.rand(4, 31, 3), torch.rand(4, 256)
    ref = net.trajectory_return(eef, lat)
    torch.testing.assert_close(trajectory_returns(net, eef, lat), ref, rtol=1e-5, atol=1e-5)


def test_short_training_ranks_held_out_pairs(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Preference: nearer to a scene-specific goal (encoded in the latent's first 2 entries) is better."""
    rng = np.random.default_rng(0)

    def scenes(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        goal = rng.uniform(-1, 1, (k, 3))
        lat = np.zeros((k, 256), np.float32)
        lat[:, :3] = goal
        traj = goal[:, None, None, :] + rng.uniform(0.05, 1.0, (k, 10, 1, 1)) * rng.standard_normal(
            (k, 10, 31, 3)
        )
        ret = -np.linalg.norm(traj - goal[:, None, None, :], axis=-1).sum(-1)
        s, i = rng.integers(0, k, 2000), rng.integers(0, 10, 2000)
        j = (i + rng.integers(1, 10, 2000)) % 10
        pairs = np.stack([s, i, j, (ret[s, j] > ret[s, i]).astype(np.int64)], 1)
        return traj.astype(np.float32), lat, pairs

    tr, te = scenes(20), scenes(8)
    res = train_reward(
        *tr,
        te,
        epochs=15,
        batch=200,
        lr=3e-3,
        weight_decay=1e-5,
        seed=0,
        checkpoint=tmp_path / "r.pt",
        show_progress=False,
    )
    assert res.test_accuracy > 0.8
    assert pair_accuracy(res.net, *te) == pytest.approx(res.test_accuracy)
    # resumable: a second call finds the finished checkpoint and does no further epochs
    again = train_reward(
        *tr,
        te,
        epochs=15,
        batch=200,
        lr=3e-3,
        weight_decay=1e-5,
        seed=0,
        checkpoint=tmp_path / "r.pt",
        show_progress=False,
    )
    assert len(again.history) == len(res.history)
    assert again.test_accuracy == pytest.approx(res.test_accuracy)


def test_latent_noise_is_applied_in_training_only() -> None:
    """Noise far above the latent's scene signal hides the goal: held-out ranking drops; eval stays clean."""
    rng = np.random.default_rng(1)
    goal = rng.uniform(-1, 1, (30, 3))
    lat = np.zeros((30, 256), np.float32)
    lat[:, :3] = goal
    traj = goal[:, None, None, :] + 0.3 * rng.standard_normal((30, 10, 31, 3))
    traj[:, :, :, :] += rng.uniform(0.0, 1.5, (30, 10, 1, 1)) * rng.standard_normal((30, 10, 1, 3))
    ret = -np.linalg.norm(traj - goal[:, None, None, :], axis=-1).sum(-1)
    s, i = rng.integers(0, 30, 3000), rng.integers(0, 10, 3000)
    j = (i + rng.integers(1, 10, 3000)) % 10
    pairs = np.stack([s, i, j, (ret[s, j] > ret[s, i]).astype(np.int64)], 1)
    tr, te = (traj[:22].astype(np.float32), lat[:22], pairs[s < 22]), None
    held = (traj.astype(np.float32), lat, pairs[s >= 22] - np.array([0, 0, 0, 0]))
    accs = {}
    for noise in (0.0, 30.0):
        res = train_reward(
            *tr, te, epochs=12, batch=200, lr=3e-3, weight_decay=1e-5, seed=0, checkpoint=None,
            show_progress=False, latent_noise=noise,
        )
        accs[noise] = pair_accuracy(res.net, *held)
        # evaluation is deterministic (no noise, no dropout)
        assert pair_accuracy(res.net, *held) == pytest.approx(accs[noise])
    assert accs[0.0] > 0.8
    assert accs[30.0] < accs[0.0] - 0.05
