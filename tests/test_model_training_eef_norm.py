"""Box scaling of the end-effector input folded into the first layers: the folded nets on positions in metres
equal the trained nets on box-scaled positions (reward and policy, both observation layouts), composed with
the latent fold as the pipeline exports them."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from models.defaults import PAPER_ACTION_BOX
from models.errors import ModelError
from models.manifest import ObservationPart
from models.networks import ActorCritic, RewardGraph, RewardNet
from models.training.box_norm import BoxNorm
from models.training.eef_norm import fold_policy_eef, fold_reward_eef
from models.training.latent_norm import LatentNorm, fold_policy, fold_reward

NORM = BoxNorm.from_box(PAPER_ACTION_BOX.min, PAPER_ACTION_BOX.max)


def _eef(n: int) -> torch.Tensor:
    lo, hi = torch.tensor(PAPER_ACTION_BOX.min), torch.tensor(PAPER_ACTION_BOX.max)
    return lo + (hi - lo) * torch.rand(n, 3, generator=torch.Generator().manual_seed(3))


def test_box_maps_onto_the_unit_cube() -> None:
    corners = np.array([PAPER_ACTION_BOX.min, PAPER_ACTION_BOX.max])
    np.testing.assert_allclose(NORM.apply(corners), [[-1, -1, -1], [1, 1, 1]], atol=1e-6)
    e = _eef(5)
    torch.testing.assert_close(NORM.apply_torch(e), torch.as_tensor(NORM.apply(e.numpy())))


def test_rejects_a_degenerate_box() -> None:
    with pytest.raises(ModelError, match="half-sizes"):
        BoxNorm.from_box((0.0, 0.0, 0.0), (0.1, 0.0, 0.1))


def test_fold_reward_matches_the_scaled_net() -> None:
    torch.manual_seed(0)
    net = RewardNet().eval()
    folded = fold_reward_eef(net, NORM).eval()
    eef = _eef(50)
    z = torch.randn(1, 256)
    torch.testing.assert_close(
        RewardGraph(folded)(z, eef), RewardGraph(net)(z, NORM.apply_torch(eef)), rtol=1e-4, atol=1e-4
    )
    assert not torch.equal(folded.eef_fc1.weight, net.eef_fc1.weight)


def test_both_folds_compose() -> None:
    rng = np.random.default_rng(0)
    z = (np.abs(rng.standard_normal((300, 256))) * 10.0 ** rng.uniform(-6, -3, 256)).astype(np.float32)
    lnorm = LatentNorm.fit(z)
    torch.manual_seed(2)
    net = RewardNet().eval()
    folded = fold_reward(fold_reward_eef(net, NORM), lnorm).eval()
    eef = _eef(40)
    ref = RewardGraph(net)(torch.as_tensor(lnorm.apply(z[:1])), NORM.apply_torch(eef))
    torch.testing.assert_close(RewardGraph(folded)(torch.as_tensor(z[:1]), eef), ref, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize(
    "layout",
    [(ObservationPart.LATENT, ObservationPart.EEF), (ObservationPart.EEF, ObservationPart.LATENT)],
)
def test_fold_policy_matches_the_scaled_policy(layout: tuple[ObservationPart, ObservationPart]) -> None:
    torch.manual_seed(1)
    pol = ActorCritic(layout=layout).eval()
    rng = np.random.default_rng(1)
    z = (np.abs(rng.standard_normal((200, 256))) * 1e-3).astype(np.float32)
    lnorm = LatentNorm.fit(z)
    folded = fold_policy(fold_policy_eef(pol, NORM), lnorm).eval()
    eef = _eef(8)
    raw = torch.as_tensor(z[:8])
    std = torch.as_tensor(lnorm.apply(z[:8]))
    with torch.no_grad():
        torch.testing.assert_close(
            folded.action_mean(folded.observation(raw, eef)),
            pol.action_mean(pol.observation(std, NORM.apply_torch(eef))),
            rtol=1e-4,
            atol=1e-4,
        )
        torch.testing.assert_close(
            folded.value(folded.observation(raw, eef)),
            pol.value(pol.observation(std, NORM.apply_torch(eef))),
            rtol=1e-4,
            atol=1e-4,
        )
