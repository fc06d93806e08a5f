"""ONNX-vs-torch parity of every network (random seeded weights) against the layer-for-layer torch forward."""

from __future__ import annotations

import numpy as np
import onnxruntime as ort
import pytest
import torch

from models.defaults import paper_stack_spec
from models.errors import ExportParityError, ModelError
from models.export import StackNetworks, check_parity, export_graph, graph_module, parity_inputs
from models.manifest import ObservationPart, StackRole
from models.networks import ActorCritic, LatentStandardisation, PointCloudAutoEncoder

TOL = 1e-5
SPEC = paper_stack_spec(data="parity test", tool="tests")
EEF_FIRST = (ObservationPart.EEF, ObservationPart.LATENT)


def _perturb(module: torch.nn.Module, seed: int) -> None:
    """Give every parameter (GroupNorm affine and log_std included) non-trivial seeded values."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(0.1 * torch.randn(p.shape, generator=g))


@pytest.fixture(scope="module", params=[(0, (ObservationPart.LATENT, ObservationPart.EEF)), (1, EEF_FIRST)])
def nets(request: pytest.FixtureRequest) -> StackNetworks:
    seed, layout = request.param
    n = StackNetworks.random(seed, layout=layout)
    for i, m in enumerate((n.encoder, n.decoder, n.reward, n.policy)):
        _perturb(m, 100 * seed + i)
        m.eval()
    return n


def _session(role: StackRole, nets: StackNetworks) -> ort.InferenceSession:
    return ort.InferenceSession(export_graph(role, nets, SPEC), providers=["CPUExecutionProvider"])


def _max_err(a: np.ndarray, b: torch.Tensor) -> float:
    assert a.shape == tuple(b.shape)
    return float(np.max(np.abs(a.astype(np.float64) - b.detach().double().numpy())))


@pytest.mark.parametrize("batch", [1, 4])
def test_encoder_parity(nets: StackNetworks, batch: int) -> None:
    s = _session(StackRole.ENCODER, nets)
    rng = np.random.default_rng(batch)
    pts = (np.array([-0.12, -0.57, 0.027]) + rng.random((batch, 256, 3)) * [0.24, 0.24, 0.1]).astype(
        np.float32
    )
    (z,) = s.run(None, {"points": pts})
    with torch.no_grad():  # the authors' layout: (B, 3, N)
        ref = nets.encoder.forward_channels_first(torch.from_numpy(pts).transpose(1, 2).contiguous())
    assert _max_err(z, ref) <= TOL
    assert float(ref.abs().max()) > 1e-3  # not a trivially zero output


@pytest.mark.parametrize("batch", [1, 5])
def test_decoder_parity(nets: StackNetworks, batch: int) -> None:
    s = _session(StackRole.DECODER, nets)
    z = np.abs(np.random.default_rng(batch).standard_normal((batch, 256))).astype(np.float32)
    (pts,) = s.run(None, {"latent": z})
    with torch.no_grad():
        ref = nets.decoder.forward_channels_first(torch.from_numpy(z))  # (B, 3, N) as the authors reshape
    assert pts.shape == (batch, 256, 3)
    assert _max_err(pts, ref.transpose(1, 2)) <= TOL


@pytest.mark.parametrize("n", [1, 31, 6200])
def test_reward_parity_with_latent_computed_once(nets: StackNetworks, n: int) -> None:
    s = _session(StackRole.REWARD, nets)
    rng = np.random.default_rng(n)
    z = np.abs(rng.standard_normal((1, 256))).astype(np.float32)
    eef = (np.array([-0.15, -0.5, 0.0]) + rng.random((n, 3)) * [0.3, 0.2, 0.15]).astype(np.float32)
    (r,) = s.run(None, {"latent": z, "eef": eef})
    with torch.no_grad():  # layer for layer: cat((eef, obj)) per position, latent repeated as the authors do
        ref = nets.reward(torch.from_numpy(eef), torch.from_numpy(z).expand(n, -1))
    assert r.shape == (n,)
    assert _max_err(r, ref) <= TOL


@pytest.mark.parametrize("n", [1, 200])
def test_policy_parity_with_latent_share_computed_once(nets: StackNetworks, n: int) -> None:
    s = _session(StackRole.POLICY, nets)
    rng = np.random.default_rng(n)
    z = np.abs(rng.standard_normal((1, 256))).astype(np.float32)
    eef = (np.array([-0.1, -0.45, 0.03]) + rng.random((n, 3)) * [0.2, 0.1, 0.07]).astype(np.float32)
    mean, log_std = s.run(None, {"latent": z, "eef": eef})
    p = nets.policy
    with torch.no_grad():
        obs = p.observation(torch.from_numpy(z).expand(n, -1), torch.from_numpy(eef))
        ref = p.action_mean(obs)
    assert _max_err(mean, ref) <= TOL
    assert _max_err(log_std, p.log_std) <= 1e-7
    # the layout matters: the observation really is in the declared order
    if p.layout[0] is ObservationPart.EEF:
        assert torch.equal(obs[:, :3], torch.from_numpy(eef))
    else:
        assert torch.equal(obs[:, 256:], torch.from_numpy(eef))


def test_check_parity_detects_a_graph_from_other_weights(nets: StackNetworks) -> None:
    data = export_graph(StackRole.REWARD, nets, SPEC)
    assert check_parity(StackRole.REWARD, data, nets, SPEC) <= TOL
    other = StackNetworks.random(99, layout=nets.policy.layout)
    with pytest.raises(ExportParityError, match="reward: output reward"):
        check_parity(StackRole.REWARD, data, other, SPEC)


def test_autoencoder_shares_bn3_like_the_authors() -> None:
    ae = PointCloudAutoEncoder()
    assert ae.decoder.bn3 is ae.encoder.bn3
    assert ae.encoder.bn1 is not ae.encoder.bn2
    policy = ActorCritic()
    assert torch.allclose(policy.log_std.exp(), torch.ones(3))  # initial std 1.0
    kinds = [type(m).__name__ for m in policy.actor]
    assert kinds == ["Linear", "SELU", "Linear", "SELU", "Linear", "SELU", "Linear"]
    assert [m.out_features for m in policy.actor if isinstance(m, torch.nn.Linear)] == [256, 128, 64, 3]


def _latents(n: int = 200) -> np.ndarray:
    """Latents like the mock cell's (mean ≈ 0.4, spread ≈ 0.004 per dimension: mean/std ≈ 100)."""
    rng = np.random.default_rng(0)
    mu = np.abs(rng.standard_normal(256)) * 0.4
    return (mu + 0.004 * rng.standard_normal((n, 256))).astype(np.float32)


def _standardised_nets(z: np.ndarray, fold: bool) -> StackNetworks:
    """Random nets treated as trained on standardised latents of ``z``: the standardisation either exported
    in front of the graphs (``latent_norm``) or folded into the first layers."""
    from models.training.latent_norm import LatentNorm, fold_policy, fold_reward

    base = StackNetworks.random(seed=4)
    ln = LatentNorm.fit(z)
    if fold:
        return StackNetworks(
            base.encoder, base.decoder, fold_reward(base.reward, ln), fold_policy(base.policy, ln), parity_latents=z
        )
    return StackNetworks(
        base.encoder,
        base.decoder,
        base.reward,
        base.policy,
        parity_latents=z,
        latent_norm=LatentStandardisation(torch.as_tensor(ln.mean), torch.as_tensor(ln.std)),
    )


def test_latent_standardisation_in_the_graph_keeps_float32_parity() -> None:
    spec = paper_stack_spec(data="t", tool="t")
    z = _latents()
    nets = _standardised_nets(z, fold=False)
    folded = _standardised_nets(z, fold=True)
    for role in (StackRole.REWARD, StackRole.POLICY):
        err = check_parity(role, export_graph(role, nets, spec), nets, spec)
        # the folded form computes the same function with ≈ mean/std × the float32 rounding
        feeds = parity_inputs(role, spec, np.random.default_rng(1), latents=z)
        s_graph = ort.InferenceSession(export_graph(role, nets, spec))
        s_fold = ort.InferenceSession(export_graph(role, folded, spec))
        a, b = s_graph.run(None, feeds)[0], s_fold.run(None, feeds)[0]
        ref = graph_module(role, nets).eval()(*(torch.from_numpy(v) for v in feeds.values()))
        ref0 = (ref[0] if isinstance(ref, tuple) else ref).detach().double().numpy()
        e_graph, e_fold = np.abs(a - ref0).max(), np.abs(b - ref0).max()
        assert err <= 1e-5 * max(1.0, float(np.abs(ref0).max())), (role, err)
        assert e_fold > 3 * e_graph, (role, e_fold, e_graph)


def test_latent_norm_is_validated() -> None:
    base = StackNetworks.random(seed=1)
    ok = torch.ones(256)
    for mean, std in ((ok, torch.zeros(256)), (ok[:5], ok[:4]), (torch.full((256,), float("nan")), ok)):
        with pytest.raises(ModelError, match="latent_norm"):
            LatentStandardisation(mean, std)
    with pytest.raises(ModelError, match="latent_norm"):  # a standardisation of the wrong size
        StackNetworks(
            base.encoder, base.decoder, base.reward, base.policy, latent_norm=LatentStandardisation(ok[:5], ok[:5])
        )


def test_parity_inputs_draw_latents_from_the_stacks_own() -> None:
    spec = paper_stack_spec(data="t", tool="t")
    lat = np.arange(5 * 256, dtype=np.float32).reshape(5, 256)
    for role in (StackRole.DECODER, StackRole.REWARD, StackRole.POLICY):
        feeds = parity_inputs(role, spec, np.random.default_rng(0), latents=lat)
        rows = feeds["latent"]
        assert all(any(np.array_equal(r, row) for row in lat) for r in rows)


def test_parity_latents_are_validated() -> None:
    base = StackNetworks.random(seed=1)
    for bad in (np.zeros((3, 5), np.float32), np.zeros((0, 256), np.float32), np.full((2, 256), np.nan)):
        with pytest.raises(ModelError, match="parity_latents"):
            StackNetworks(base.encoder, base.decoder, base.reward, base.policy, parity_latents=bad)
