"""Latent standardisation folded into the first layers: the folded nets on raw latents equal the trained nets
on standardised latents (reward and policy, both observation layouts)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from models.manifest import ObservationPart
from models.networks import ActorCritic, RewardGraph, RewardNet
from models.training.latent_norm import LatentNorm, fold_policy, fold_reward


def _latents(n: int = 400) -> np.ndarray:
    rng = np.random.default_rng(0)
    scale = 10.0 ** rng.uniform(-6, -2.5, 256)  # the encoder's tiny, unequal spreads
    z = np.abs(rng.standard_normal((n, 256))) * scale
    z[:, :40] = 0.0  # dead dimensions
    return z.astype(np.float32)


def test_fold_reward_matches_the_standardised_net() -> None:
    z = _latents()
    norm = LatentNorm.fit(z)
    torch.manual_seed(0)
    net = RewardNet().eval()
    folded = fold_reward(net, norm).eval()
    eef = torch.rand(50, 3)
    for i in range(3):
        raw = torch.as_tensor(z[i : i + 1])
        ref = RewardGraph(net)(torch.as_tensor(norm.apply(z[i : i + 1])), eef)
        got = RewardGraph(folded)(raw, eef)
        torch.testing.assert_close(got, ref, rtol=1e-4, atol=1e-4)
    assert not torch.equal(folded.obj_fc1.weight, net.obj_fc1.weight)  # the copy changed, not the original


@pytest.mark.parametrize(
    "layout",
    [(ObservationPart.LATENT, ObservationPart.EEF), (ObservationPart.EEF, ObservationPart.LATENT)],
)
def test_fold_policy_matches_the_standardised_policy(layout: tuple[ObservationPart, ObservationPart]) -> None:
    z = _latents()
    norm = LatentNorm.fit(z)
    torch.manual_seed(1)
    pol = ActorCritic(layout=layout).eval()
    folded = fold_policy(pol, norm).eval()
    eef = torch.rand(8, 3)
    raw = torch.as_tensor(z[:8])
    std = torch.as_tensor(norm.apply(z[:8]))
    with torch.no_grad():
        torch.testing.assert_close(
            folded.action_mean(folded.observation(raw, eef)),
            pol.action_mean(pol.observation(std, eef)),
            rtol=1e-4,
            atol=1e-4,
        )
        torch.testing.assert_close(
            folded.value(folded.observation(raw, eef)),
            pol.value(pol.observation(std, eef)),
            rtol=1e-4,
            atol=1e-4,
        )


def test_norm_standardises_and_keeps_dead_dimensions_finite() -> None:
    z = _latents()
    s = LatentNorm.fit(z).apply(z)
    assert np.all(np.isfinite(s))
    sd = z.std(0)
    spread = sd > 1e-4  # well above the 1e-6 floor: unit std
    np.testing.assert_allclose(s[:, spread].std(0), 1.0, rtol=2e-2)
    np.testing.assert_array_equal(s[:, sd == 0], 0.0)
