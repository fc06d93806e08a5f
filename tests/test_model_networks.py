"""The export and training forms of the reward net compute the authors' layer-for-layer reward."""

from __future__ import annotations

import numpy as np
import torch

from models.networks import RewardGraph, RewardNet
from models.training.policy_training import learned_step_reward


def _net(seed: int) -> RewardNet:
    torch.manual_seed(seed)
    return RewardNet(latent=256).eval()


def test_reward_graph_equals_the_layer_for_layer_net() -> None:
    net = _net(0)
    z = torch.rand(1, 256) * 3
    eef = torch.rand(57, 3) * 0.2 - 0.1
    with torch.no_grad():
        ref = net(eef, z.expand(57, -1))
        got = RewardGraph(net)(z, eef)
    torch.testing.assert_close(got, ref, rtol=1e-5, atol=1e-6)


def test_learned_step_reward_shares_the_object_branch_per_scene() -> None:
    net = _net(1)
    z = np.random.default_rng(2).uniform(0, 3, (4, 256)).astype(np.float32)
    reward = learned_step_reward(net, z)
    idx = torch.tensor([3, 0, 0, 2, 1])
    eef = torch.rand(5, 3) * 0.2 - 0.1
    with torch.no_grad():
        ref = net(eef, torch.as_tensor(z)[idx])
    torch.testing.assert_close(reward(idx, eef), ref, rtol=1e-5, atol=1e-6)
    assert not torch.allclose(reward(idx, eef), reward(torch.zeros(5, dtype=torch.long), eef))
