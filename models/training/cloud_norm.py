"""Input scaling of the point-cloud encoder, folded into its first convolution at export.

The encoder sees task-frame clouds in metres, ≈ 0.45 m from the origin and spread over ≈ ±0.1 m. Its first
layer (Conv1d 3→64, kernel 1) is followed by a GroupNorm over all channels and points of a cloud, so with
raw metres the shared offset dominates the normalised features and the fine shape that says where the
attachment is (height changes of 0.5–2 mm over the flap for a 2.5 mm shift of the attachment) is a tiny
part of them. Measured on the mock cell (9,500 training clouds, 100 held-out eval clouds through the full
virtual D405 path): the paper's encoder trained SUPERVISED to regress the attachment sits at the mean guess
(14 mm median error) for 15 epochs and reaches 90 % within 5 mm only at epoch 30; with the cloud mapped
from the crop box onto [−1, 1]³ first, 82 % after one epoch and 92 % after four. For the autoencoder
(Chamfer + λ·EMD, the paper's loss, unchanged), a ridge probe of the attachment from the latent: 70 % within
5 mm after 7 epochs on raw metres (a plateau: more epochs did not move it); scaled, 82 % after one epoch
and 86–89 % from the second on.

So the autoencoder trains with :class:`NormalisedInputAutoEncoder` (the paper's encoder behind a fixed
``(x − c)/h``, c and h the crop box's centre and half-size) and :func:`folded_encoder` folds the map into
``conv1`` — the exported encoder takes metres with the paper's architecture unchanged
(W' = W / h per input channel, b' = b − W (c / h)).
"""

from __future__ import annotations

import copy

import torch

from models.networks import PointCloudAutoEncoder, PointCloudEncoder
from models.training.box_norm import BoxNorm
from models.training.latent_norm import fold_affine_input

__all__ = ["NormalisedInputEncoder", "NormalisedInputAutoEncoder", "folded_encoder"]


class NormalisedInputEncoder(PointCloudEncoder):
    """The paper's encoder applied to ``(x − centre) / half`` (fixed, not trained; not in the state dict)."""

    def __init__(self, latent: int, norm: BoxNorm) -> None:
        super().__init__(latent)
        self.norm = norm
        # channels-first (3, 1) so they broadcast over (B, 3, N); non-persistent: the state dict stays the
        # paper's encoder's
        self.register_buffer("in_centre", torch.as_tensor(norm.centre, dtype=torch.float32)[:, None], False)
        self.register_buffer("in_half", torch.as_tensor(norm.half, dtype=torch.float32)[:, None], False)

    def forward_channels_first(self, x: torch.Tensor) -> torch.Tensor:
        """x shape (B, 3, N) [m] → latent (B, latent)."""
        centre = self.get_buffer("in_centre")
        half = self.get_buffer("in_half")
        return super().forward_channels_first((x - centre) / half)


class NormalisedInputAutoEncoder(PointCloudAutoEncoder):
    """:class:`PointCloudAutoEncoder` whose encoder is a :class:`NormalisedInputEncoder` (``bn3`` still shared
    with the decoder as the authors do); the decoder outputs metres. Same state-dict keys as the paper's."""

    def __init__(self, n_points: int, latent: int, norm: BoxNorm) -> None:
        super().__init__(n_points, latent)
        self.encoder = NormalisedInputEncoder(latent, norm)
        self.decoder.bn3 = self.encoder.bn3


def folded_encoder(encoder: PointCloudEncoder) -> PointCloudEncoder:
    """A plain :class:`PointCloudEncoder` equal to ``encoder`` on clouds in metres: a
    :class:`NormalisedInputEncoder`'s map folded into ``conv1`` (in float64); a plain encoder is copied."""
    src = copy.deepcopy(encoder)
    if isinstance(src, NormalisedInputEncoder):
        fold_affine_input(src.conv1, slice(0, 3), src.norm.centre, src.norm.half)
    out = PointCloudEncoder(encoder.latent)
    out.load_state_dict(src.state_dict())
    return out
