"""Autoencoder losses: Chamfer as the OOD metric defines it, the exact assignment EMD against brute force,
and the Sinkhorn EMD against the exact assignment on small clouds."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from models.errors import ModelInputError
from models.ood import chamfer_distance
from models.training.losses import assignment_emd, chamfer_loss, exact_emd, sinkhorn_emd


def _clouds(rng: np.random.Generator, b: int, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    centre = np.array([0.0, -0.45, 0.05])
    a = centre + 0.1 * rng.standard_normal((b, n, 3))
    c = centre + 0.1 * rng.standard_normal((b, n, 3))
    return torch.tensor(a, dtype=torch.float64), torch.tensor(c, dtype=torch.float64)


def test_chamfer_equals_the_ood_metric() -> None:
    a, b = _clouds(np.random.default_rng(0), 3, 40)
    per = chamfer_loss(a, b, reduce=False).numpy()
    for i in range(3):
        assert per[i] == pytest.approx(chamfer_distance(a[i].numpy(), b[i].numpy()), rel=1e-9)
    assert float(chamfer_loss(a, a)) == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.integers(min_value=2, max_value=6), st.integers(min_value=0, max_value=2**31 - 1))
def test_exact_emd_is_the_best_permutation(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    a, b = rng.random((n, 3)), rng.random((n, 3))
    brute = min(np.mean(((a - b[list(p)]) ** 2).sum(1)) for p in itertools.permutations(range(n)))
    assert exact_emd(a, b) == pytest.approx(brute, rel=1e-9, abs=1e-12)


def test_assignment_emd_matches_exact_and_has_gradients() -> None:
    a, b = _clouds(np.random.default_rng(1), 4, 32)
    b.requires_grad_(True)
    got = assignment_emd(a, b)
    want = np.mean([exact_emd(a[i].numpy(), b[i].detach().numpy()) for i in range(4)])
    assert got.item() == pytest.approx(want, rel=1e-9)
    got.backward()
    assert b.grad is not None and float(b.grad.abs().sum()) > 0
    # only the subset enters
    sub = assignment_emd(a, b.detach(), subset=1)
    assert float(sub) == pytest.approx(exact_emd(a[0].numpy(), b[0].detach().numpy()), rel=1e-9)


def test_emd_is_zero_for_a_permuted_copy_and_chamfer_cannot_see_permutations() -> None:
    a, _ = _clouds(np.random.default_rng(2), 2, 50)
    perm = a[:, torch.randperm(50)]
    assert float(assignment_emd(a, perm)) == pytest.approx(0.0, abs=1e-12)
    assert float(sinkhorn_emd(a, perm, blur=0.002, iterations=200)) < 1e-3 * float(
        assignment_emd(a, a + 0.05)
    )


def test_sinkhorn_approximates_the_exact_emd_on_small_clouds() -> None:
    a, b = _clouds(np.random.default_rng(3), 3, 48)
    exact = np.array([exact_emd(a[i].numpy(), b[i].numpy()) for i in range(3)])
    approx = sinkhorn_emd(a, b, blur=0.002, iterations=300, reduce=False).numpy()
    np.testing.assert_allclose(approx, exact, rtol=0.05)
    # entropic blur only ever adds cost relative to the matching it smooths (tends to exact from above)
    loose = sinkhorn_emd(a, b, blur=0.05, iterations=300, reduce=False).numpy()
    assert np.all(loose >= approx - 1e-9)


def test_emd_refuses_unequal_sizes() -> None:
    a, b = _clouds(np.random.default_rng(4), 1, 8)
    with pytest.raises(ModelInputError, match="equal-size"):
        assignment_emd(a, b[:, :5])
    with pytest.raises(ModelInputError, match="equal-size"):
        sinkhorn_emd(a, b[:, :5])
