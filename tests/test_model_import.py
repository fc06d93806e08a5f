"""Import round trip: our modules' weights saved in the authors' state_dict layout → ``cautery models import``
→ ONNX stack whose outputs equal an independent numpy re-statement of the authors' forward passes
(cuttingTask/pointcloud_representation_learning/architecture.py ``AutoEncoder``,
reward_learning/fully_connected/reward.py ``RewardNetPointCloudEEF``, RL_policy/module.py ``ActorCritic``,
observation ``cat((current_xyz, obj_emb))`` from RL_policy/example_code.py). Plus the noise convention."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from models.authors_import import (
    autoencoder_from_authors,
    autoencoder_to_authors,
    load_state_dict,
    policy_to_authors,
    reward_to_authors,
)
from models.errors import CheckpointError
from models.export import StackNetworks
from models.manifest import MANIFEST_NAME, NoiseConvention, ObservationPart, StackRole
from models.stack import load_stack
from runtime.cli.main import app

TOL = 1e-5

# The authors' state_dict keys, read off their module definitions (not derived from our code).
AUTHORS_AE_KEYS = {
    f"{m}.{p}"
    for m in ["conv1", "conv2", "conv3", "conv4", "conv5", "fc1", "fc2", "fc3", "bn1", "bn2", "bn3"]
    for p in ("weight", "bias")
}
AUTHORS_REWARD_KEYS = {
    f"{m}.{p}"
    for m in ["obj_fc1", "obj_fc2", "eef_fc1", "eef_fc2", "fc1", "fc2", "fc3"]
    for p in ("weight", "bias")
}
AUTHORS_POLICY_KEYS = {
    f"{h}.{i}.{p}" for h in ("actor", "critic") for i in (0, 2, 4, 6) for p in ("weight", "bias")
} | {"log_std"}


def _np(sd: dict[str, torch.Tensor]) -> dict[str, np.ndarray]:
    return {k: v.detach().double().numpy() for k, v in sd.items()}


def _gn(x: np.ndarray, w: np.ndarray, b: np.ndarray) -> np.ndarray:
    """GroupNorm(1, C): normalise over every axis but the batch, eps 1e-5, per-channel affine (axis 1)."""
    axes = tuple(range(1, x.ndim))
    mu = x.mean(axis=axes, keepdims=True)
    var = x.var(axis=axes, keepdims=True)
    shape = (1, -1) + (1,) * (x.ndim - 2)
    return (x - mu) / np.sqrt(var + 1e-5) * w.reshape(shape) + b.reshape(shape)


def _relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


def _lrelu(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0, x, 0.01 * x)


def _selu(x: np.ndarray) -> np.ndarray:
    alpha, scale = 1.6732632423543772848170429916717, 1.0507009873554804934193349852946
    return scale * np.where(x > 0, x, alpha * (np.exp(np.minimum(x, 0)) - 1))


def _lin(sd: dict[str, np.ndarray], name: str, x: np.ndarray) -> np.ndarray:
    return x @ sd[f"{name}.weight"].T + sd[f"{name}.bias"]


def authors_encode(sd: dict[str, np.ndarray], pts_b3n: np.ndarray) -> np.ndarray:
    x = pts_b3n
    for conv, bn in (
        ("conv1", "bn1"),
        ("conv2", "bn1"),
        ("conv3", "bn1"),
        ("conv4", "bn2"),
        ("conv5", "bn3"),
    ):
        x = np.einsum("oi,bin->bon", sd[f"{conv}.weight"][:, :, 0], x) + sd[f"{conv}.bias"][None, :, None]
        x = _relu(_gn(x, sd[f"{bn}.weight"], sd[f"{bn}.bias"]))
    return x.max(axis=2)


def authors_decode(sd: dict[str, np.ndarray], z: np.ndarray, n_points: int) -> np.ndarray:
    x = _relu(_gn(_lin(sd, "fc1", z), sd["bn3.weight"], sd["bn3.bias"]))
    x = _relu(_gn(_lin(sd, "fc2", x), sd["bn3.weight"], sd["bn3.bias"]))
    return _lin(sd, "fc3", x).reshape(z.shape[0], 3, n_points)  # (B, 3, N) as in their forward


def authors_reward(sd: dict[str, np.ndarray], eef: np.ndarray, emb: np.ndarray) -> np.ndarray:
    obj = _lrelu(_lin(sd, "obj_fc2", _lrelu(_lin(sd, "obj_fc1", emb))))
    e = _lrelu(_lin(sd, "eef_fc2", _lrelu(_lin(sd, "eef_fc1", eef))))
    x = np.concatenate([e, obj], axis=-1)
    x = _lrelu(_lin(sd, "fc2", _lrelu(_lin(sd, "fc1", x))))
    return _lin(sd, "fc3", x)[..., 0]


def authors_actor(sd: dict[str, np.ndarray], obs: np.ndarray) -> np.ndarray:
    x = obs
    for i in (0, 2, 4):
        x = _selu(_lin(sd, f"actor.{i}", x))
    return _lin(sd, "actor.6", x)


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Our randomly initialised (and perturbed) modules, saved in the authors' layout with torch.save."""
    nets = StackNetworks.random(11, layout=(ObservationPart.EEF, ObservationPart.LATENT))
    g = torch.Generator().manual_seed(5)
    with torch.no_grad():
        for m in (nets.encoder, nets.decoder, nets.reward, nets.policy):
            for p in m.parameters():
                p.add_(0.1 * torch.randn(p.shape, generator=g))
    from models.networks import PointCloudAutoEncoder

    ae = PointCloudAutoEncoder()
    ae.encoder, ae.decoder = nets.encoder, nets.decoder
    d = tmp_path_factory.mktemp("ckpt")
    sds = {
        "encoder": autoencoder_to_authors(ae),
        "reward": reward_to_authors(nets.reward),
        "policy": policy_to_authors(nets.policy),
    }
    paths = {}
    for k, sd in sds.items():
        paths[k] = d / f"{k}_epoch_200"
        torch.save(sd, paths[k])
    return paths


def _import(checkpoints: dict[str, Path], out: Path, *extra: str) -> None:
    args = [
        "models",
        "import",
        "--encoder",
        str(checkpoints["encoder"]),
        "--reward",
        str(checkpoints["reward"]),
        "--policy",
        str(checkpoints["policy"]),
        "--out",
        str(out),
        *extra,
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output


def test_checkpoints_have_exactly_the_authors_keys(checkpoints: dict[str, Path]) -> None:
    assert set(load_state_dict(checkpoints["encoder"])) == AUTHORS_AE_KEYS
    assert set(load_state_dict(checkpoints["reward"])) == AUTHORS_REWARD_KEYS
    assert set(load_state_dict(checkpoints["policy"])) == AUTHORS_POLICY_KEYS


def test_import_round_trip_outputs_equal_the_authors_forward(
    checkpoints: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "imported"
    _import(checkpoints, out)
    stack = load_stack(out)
    m = stack.manifest
    assert m.noise.convention is NoiseConvention.STD_SQUARED
    assert [p.value for p in m.observation.layout] == ["eef", "latent"]
    assert m.provenance.tool == "models.authors_import" and "sha256:" in m.provenance.data
    ae, rw, pol = (_np(load_state_dict(checkpoints[k])) for k in ("encoder", "reward", "policy"))
    rng = np.random.default_rng(3)

    pts = (np.array([-0.1, -0.5, 0.03]) + rng.random((2, 256, 3)) * [0.2, 0.15, 0.05]).astype(np.float32)
    z = stack.encode(pts)
    z_ref = authors_encode(ae, pts.transpose(0, 2, 1).astype(np.float64))
    assert np.max(np.abs(z - z_ref)) <= TOL

    recon = stack.decode(z)
    recon_ref = authors_decode(ae, z.astype(np.float64), 256).transpose(0, 2, 1)  # their (B,3,N) → (B,N,3)
    assert np.max(np.abs(recon - recon_ref)) <= TOL

    eef = (np.array([-0.1, -0.45, 0.03]) + rng.random((31, 3)) * [0.2, 0.1, 0.07]).astype(np.float32)
    r = stack.reward(z[0], eef)
    r_ref = authors_reward(rw, eef.astype(np.float64), np.repeat(z[:1].astype(np.float64), 31, axis=0))
    assert np.max(np.abs(r - r_ref)) <= TOL * max(1.0, float(np.abs(r_ref).max()))

    out_pol = stack.policy(z[:1], eef)
    obs = np.concatenate([eef, np.repeat(z[:1], 31, axis=0)], axis=1).astype(np.float64)  # cat(xyz, emb)
    assert np.max(np.abs(out_pol.mean - authors_actor(pol, obs))) <= TOL
    assert np.max(np.abs(out_pol.log_std - pol["log_std"])) <= 1e-7


def test_noise_convention_is_read_from_the_manifest(checkpoints: dict[str, Path], tmp_path: Path) -> None:
    _import(checkpoints, tmp_path / "sq")
    _import(checkpoints, tmp_path / "std", "--noise", "std")
    sq, std = load_stack(tmp_path / "sq"), load_stack(tmp_path / "std")
    assert json.loads((tmp_path / "std" / MANIFEST_NAME).read_text())["noise"]["convention"] == "std"
    ls = sq.policy(np.zeros(256), np.zeros((1, 3))).log_std
    assert not np.allclose(ls, 0.0)
    # the authors sample MultivariateNormal(mean, scale_tril=diag(exp(log_std)²)): reproduce its std exactly
    s = torch.from_numpy(ls.astype(np.float64)).exp()
    mvn = torch.distributions.MultivariateNormal(
        torch.zeros(3, dtype=torch.float64), scale_tril=torch.diag(s * s)
    )
    np.testing.assert_allclose(sq.effective_std(ls), mvn.stddev.numpy(), rtol=1e-12)
    np.testing.assert_allclose(std.effective_std(ls), np.exp(ls.astype(np.float64)), rtol=1e-12)
    graphs = [r.value for r in StackRole]
    # same graphs; the convention is the manifest's, and the stack's identity says so
    assert {k: sq.hashes[k] for k in graphs} == {k: std.hashes[k] for k in graphs}
    assert sq.hashes["manifest"] != std.hashes["manifest"]


def test_import_refuses_wrong_layouts(checkpoints: dict[str, Path], tmp_path: Path) -> None:
    sd = load_state_dict(checkpoints["encoder"])
    renamed = {("encoder." + k if k.startswith("conv1") else k): v for k, v in sd.items()}
    with pytest.raises(CheckpointError, match=r"missing keys \['conv1.bias', 'conv1.weight'\]"):
        autoencoder_from_authors(renamed)
    bad_shape = dict(sd)
    bad_shape["conv2.weight"] = torch.zeros(64, 32, 1)
    with pytest.raises(CheckpointError, match="conv2.weight"):
        autoencoder_from_authors(bad_shape)
    swapped = tmp_path / "swapped"
    result = CliRunner().invoke(
        app,
        [
            "models",
            "import",
            "--encoder",
            str(checkpoints["reward"]),
            "--reward",
            str(checkpoints["encoder"]),
            "--policy",
            str(checkpoints["policy"]),
            "--out",
            str(swapped),
        ],
    )
    assert (
        result.exit_code == 1 and "autoencoder checkpoint does not have the authors' layout" in result.output
    )
    assert not swapped.exists()
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable torch checkpoint"):
        load_state_dict(garbage)


def test_import_without_torch_says_how_to_install(tmp_path: Path) -> None:
    code = (
        "import sys\n"
        "sys.modules['torch'] = None  # as if the train extra were not installed\n"
        "from typer.testing import CliRunner\n"
        "from runtime.cli.main import app\n"
        "r = CliRunner().invoke(app, ['models', 'import', '--encoder', 'a', '--reward', 'b', '--policy', 'c',"
        f" '--out', {str(tmp_path / 'x')!r}])\n"
        "print('EXIT', r.exit_code)\n"
        "print(r.output)\n"
    )
    repo = Path(__file__).resolve().parent.parent
    out = subprocess.run([sys.executable, "-c", code], cwd=repo, capture_output=True, text=True, timeout=60)
    assert "EXIT 1" in out.stdout, out.stdout + out.stderr
    assert "pip install '.[train]'" in out.stdout
