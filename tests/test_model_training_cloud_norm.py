"""The encoder's input scaling (crop box → [−1, 1]³) folded into conv1: the folded, plain encoder on clouds in
metres equals the trained encoder behind the scaling, exports to ONNX with the paper's state-dict keys, and
the autoencoder trains through it."""

from __future__ import annotations

import numpy as np
import onnxruntime as ort
import pytest
import torch

from models.defaults import paper_stack_spec
from models.errors import ModelError
from models.export import StackNetworks, export_graph
from models.manifest import StackRole
from models.networks import ActorCritic, PointCloudAutoEncoder, PointCloudDecoder, PointCloudEncoder, RewardNet
from models.training.autoencoder_training import encode_clouds, train_autoencoder
from models.training.cloud_norm import NormalisedInputAutoEncoder, NormalisedInputEncoder, folded_encoder
from models.training.config import AutoencoderConfig
from models.training.pipeline import crop_norm
from runtime.perception import PerceptionSettings

NORM = crop_norm()


def _clouds(n: int, seed: int = 0) -> torch.Tensor:
    """Clouds (n, 256, 3) [m] spread over the crop box, like the perception output."""
    crop = PerceptionSettings().crop
    lo, hi = torch.tensor(crop.min, dtype=torch.float32), torch.tensor(crop.max, dtype=torch.float32)
    return lo + (hi - lo) * torch.rand(n, 256, 3, generator=torch.Generator().manual_seed(seed))


def test_crop_norm_maps_the_crop_box_onto_the_unit_cube() -> None:
    crop = PerceptionSettings().crop
    np.testing.assert_allclose(NORM.apply(np.array([crop.min, crop.max])), [[-1] * 3, [1] * 3], atol=1e-6)


def test_folded_encoder_equals_the_scaled_encoder_on_metres() -> None:
    torch.manual_seed(0)
    enc = NormalisedInputEncoder(256, NORM).eval()
    x = _clouds(8)
    plain = PointCloudEncoder(256)
    plain.load_state_dict(enc.state_dict())
    ref = plain.eval()(NORM.apply_torch(x))  # the paper's encoder on the scaled cloud
    torch.testing.assert_close(enc(x), ref, rtol=1e-5, atol=1e-6)
    folded = folded_encoder(enc).eval()
    assert type(folded) is PointCloudEncoder
    torch.testing.assert_close(folded(x), ref, rtol=1e-4, atol=1e-5)
    # the fold really changed conv1 (an unscaled copy would not match)
    assert not torch.allclose(folded.conv1.weight, enc.conv1.weight)
    assert not torch.allclose(plain(x), ref, atol=1e-3)


def test_state_dict_keys_are_the_paper_encoders() -> None:
    assert set(NormalisedInputEncoder(256, NORM).state_dict()) == set(PointCloudEncoder(256).state_dict())
    ae = NormalisedInputAutoEncoder(256, 256, NORM)
    assert set(ae.state_dict()) == set(PointCloudAutoEncoder(256, 256).state_dict())
    assert ae.decoder.bn3 is ae.encoder.bn3


def test_folded_encoder_exports_to_onnx_and_matches_torch() -> None:
    torch.manual_seed(1)
    enc = NormalisedInputEncoder(256, NORM).eval()
    nets = StackNetworks(
        encoder=folded_encoder(enc), decoder=PointCloudDecoder(256, 256), reward=RewardNet(), policy=ActorCritic()
    )
    spec = paper_stack_spec(data="test", tool="test")
    sess = ort.InferenceSession(export_graph(StackRole.ENCODER, nets, spec))
    x = _clouds(3, seed=5)
    (out,) = sess.run(None, {sess.get_inputs()[0].name: x.numpy()})
    np.testing.assert_allclose(out, enc(x).detach().numpy(), rtol=1e-4, atol=1e-5)


def test_folding_a_plain_encoder_copies_it() -> None:
    enc = PointCloudEncoder(256).eval()
    x = _clouds(2)
    torch.testing.assert_close(folded_encoder(enc)(x), enc(x))


def test_fold_refuses_a_conv1_it_cannot_fold() -> None:
    enc = NormalisedInputEncoder(256, NORM)
    enc.conv1 = torch.nn.Conv1d(3, 64, kernel_size=1, bias=False)
    with pytest.raises(ModelError, match="kernel-1 Conv1d with a bias"):
        folded_encoder(enc)


def test_autoencoder_trains_through_the_scaling() -> None:
    x = _clouds(40, seed=2).numpy()
    cfg = AutoencoderConfig(epochs=2, batch=20, halve_every=1, emd_subset=2)
    r = train_autoencoder(x[:30], x[30:], cfg, 0, None, False, input_norm=NORM)
    assert isinstance(r.model.encoder, NormalisedInputEncoder)
    assert r.history[-1]["loss"] < r.history[0]["loss"] * 1.5 and np.all(np.isfinite(r.val_chamfer))
    z = encode_clouds(r.model, x[:4])
    zf = folded_encoder(r.model.encoder).eval()(torch.as_tensor(x[:4])).detach().numpy()
    np.testing.assert_allclose(zf, z, rtol=1e-4, atol=1e-5)
