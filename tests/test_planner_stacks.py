"""The hand-built planner test stacks (:mod:`tests.planner_stacks`) do what the planner tests rely on."""

from __future__ import annotations

import numpy as np
import torch

from models.defaults import PAPER_ACTION_BOX
from models.export import StackNetworks
from models.networks import PolicyGraph
from tests.planner_stacks import (
    HI,
    LO,
    logit_of_position,
    plane_grid,
    set_affine_policy,
    set_constant_policy,
    set_plane_decoder,
)


def test_constant_policy_mean_everywhere() -> None:
    nets = StackNetworks.random(3)
    b = np.array([0.4, -0.8, -1.2])
    set_constant_policy(nets, b, 0.05)
    g = PolicyGraph(nets.policy).eval()
    eef = torch.as_tensor(np.random.default_rng(0).uniform(-0.5, 0.5, (50, 3)), dtype=torch.float32)
    with torch.no_grad():
        mean, log_std = g(torch.rand(1, 256), eef)
    np.testing.assert_allclose(mean.numpy(), np.tile(b, (50, 1)), atol=1e-6)
    np.testing.assert_allclose(log_std.numpy(), np.log(0.05), atol=1e-6)


def test_affine_policy_is_exactly_affine() -> None:
    nets = StackNetworks.random(4)
    rng = np.random.default_rng(1)
    M, d = rng.normal(0, 30, (3, 3)), rng.normal(0, 2, 3)
    set_affine_policy(nets, M, d, 0.01)
    g = PolicyGraph(nets.policy).eval()
    eef = rng.uniform(LO - 0.05, HI + 0.05, (64, 3))
    with torch.no_grad():
        mean, _ = g(torch.rand(1, 256), torch.as_tensor(eef, dtype=torch.float32))
    np.testing.assert_allclose(mean.numpy(), eef @ M.T + d, atol=2e-4)


def test_plane_decoder_ignores_latent() -> None:
    nets = StackNetworks.random(5)
    grid = plane_grid()
    set_plane_decoder(nets, grid)
    with torch.no_grad():
        out = nets.decoder(torch.rand(3, 256) * 5)
    for b in range(3):
        np.testing.assert_allclose(out[b].numpy(), grid, atol=1e-6)


def test_logit_inverts_squash() -> None:
    p = np.random.default_rng(2).uniform(LO, HI, (100, 3))
    np.testing.assert_allclose(PAPER_ACTION_BOX.squash(logit_of_position(p)), p, atol=1e-12)
