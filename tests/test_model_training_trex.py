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


def test_weight_averaging_returns_the_average_not_the_last_iterate_and_resumes_it(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """``average_from``: the returned net is the running mean of the parameters sampled every AVERAGE_EVERY
    steps of the averaged epochs — not the last iterate — and it survives a resume."""
    from models.errors import ModelError
    from models.training.checkpoint import load_checkpoint
    from models.training.reward_training import AVERAGE_EVERY

    rng = np.random.default_rng(2)
    k = 12
    lat = rng.standard_normal((k, 256)).astype(np.float32)
    traj = rng.standard_normal((k, 6, 31, 3)).astype(np.float32)
    pairs = np.stack(
        [rng.integers(0, k, 600), rng.integers(0, 6, 600), rng.integers(0, 6, 600), rng.integers(0, 2, 600)], 1
    )
    kw = dict(epochs=4, batch=10, lr=3e-3, weight_decay=1e-5, seed=0, show_progress=False, branch_dropout=0.0)
    # 4 epochs of 60 steps; epochs 2 and 3 averaged, sampled every AVERAGE_EVERY steps
    last = train_reward(traj, lat, pairs, None, checkpoint=tmp_path / "last.pt", **kw)  # type: ignore[arg-type]
    avg = train_reward(traj, lat, pairs, None, checkpoint=tmp_path / "avg.pt", average_from=0.5, **kw)  # type: ignore[arg-type]
    state = load_checkpoint(tmp_path / "avg.pt")
    assert state is not None and int(state["average"]["n_averaged"]) == 2 * (60 // AVERAGE_EVERY)
    assert "average" not in (load_checkpoint(tmp_path / "last.pt") or {})  # off: no average kept
    same_last = [torch.equal(a, b) for a, b in zip(state["net"].values(), last.net.state_dict().values(), strict=True)]
    assert all(same_last)  # the optimiser path is the same; only what is returned differs
    pairs_of = zip(avg.net.state_dict().values(), last.net.state_dict().values(), strict=True)
    diffs = [float((a - b).abs().max()) for a, b in pairs_of]
    assert max(diffs) > 1e-4
    saved = {n.removeprefix("module."): v for n, v in state["average"].items() if n.startswith("module.")}
    for name, v in avg.net.state_dict().items():
        assert torch.equal(v, saved[name])
    again = train_reward(traj, lat, pairs, None, checkpoint=tmp_path / "avg.pt", average_from=0.5, **kw)  # type: ignore[arg-type]
    for a, b in zip(again.net.state_dict().values(), avg.net.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    with pytest.raises(ModelError, match="average_from"):
        train_reward(traj, lat, pairs, None, checkpoint=None, average_from=1.0, **kw)  # type: ignore[arg-type]
