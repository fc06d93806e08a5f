"""The paper's networks in torch, layer for layer as the authors' code (FACTS §2). Needs the ``train`` extra.

Sources (GitHub ``Kuntz-Lab/RewardLearning_ISMR2024``, folder
``dvrk_env/shape_servo_control/src/teleoperation/cuttingTask/``):

- ``pointcloud_representation_learning/architecture.py`` class ``AutoEncoder``: Conv1d(k=1)
  3→64→64→64→128→256, each followed by GroupNorm(1 group) and ReLU — note the authors apply the *same*
  ``bn1`` GroupNorm(1, 64) after conv1, conv2 and conv3, ``bn2`` (128) after conv4 and ``bn3`` (256) after
  conv5 — then max over the points. Decoder: fc1 → bn3 → ReLU, fc2 → bn3 → ReLU (the *same* ``bn3`` as
  the encoder's last layer),
  fc3 → 3·N, reshaped to (B, 3, N) channel-major.
- ``reward_learning/fully_connected/reward.py`` class ``RewardNetPointCloudEEF``: object branch obj_fc1
  256→128, obj_fc2 128→128; end-effector branch eef_fc1 3→128, eef_fc2 128→128; ``torch.cat((eef, obj))``
  then fc1 256→128, fc2 128→64, fc3 64→1; ``F.leaky_relu`` (slope 0.01) after every layer but fc3. Dropout
  p=0.3 inside the branches (training only; ``p=0`` for the joint layers).
- ``RL_policy/module.py`` class ``ActorCritic``: ``actor`` = Sequential(Linear(obs, 256), SELU,
  Linear(256, 128), SELU, Linear(128, 64), SELU, Linear(64, 3)); ``critic`` the same shape ending in 1;
  ``log_std`` parameter initialised to log(initial_std = 1.0); orthogonal init with gains √2 … and 0.01
  (actor) / 1.0 (critic).

Attribute names equal the authors' so that their state_dict keys map one to one
(:mod:`models.authors_import`).

The ``*Graph`` wrappers are what gets exported to ONNX: batched, float32, with the work the constant latent
makes redundant done once per call (the reward's object branch and its share of fc1; the policy's latent share
of the first layer), mathematically identical to the layer-for-layer forward.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from models.errors import ModelInputError
from models.manifest import NoiseConvention, ObservationPart

__all__ = [
    "PointCloudEncoder",
    "PointCloudDecoder",
    "PointCloudAutoEncoder",
    "RewardNet",
    "LatentStandardisation",
    "RewardGraph",
    "ActorCritic",
    "PolicyGraph",
]


class PointCloudEncoder(nn.Module):
    """PointNet-style encoder: clouds (B, N, 3) [m] → latents (B, latent) (authors' ``AutoEncoder``)."""

    def __init__(self, latent: int = 256) -> None:
        super().__init__()
        if latent < 1:
            raise ModelInputError(f"latent must be >= 1, got {latent}")
        self.latent = latent
        self.conv1 = nn.Conv1d(3, 64, kernel_size=1)
        self.conv2 = nn.Conv1d(64, 64, kernel_size=1)
        self.conv3 = nn.Conv1d(64, 64, kernel_size=1)
        self.conv4 = nn.Conv1d(64, 128, kernel_size=1)
        self.conv5 = nn.Conv1d(128, latent, kernel_size=1)
        self.bn1 = nn.GroupNorm(1, 64)
        self.bn2 = nn.GroupNorm(1, 128)
        self.bn3 = nn.GroupNorm(1, latent)

    def forward_channels_first(self, x: torch.Tensor) -> torch.Tensor:
        """The authors' layout: x shape (B, 3, N) → (B, latent)."""
        x = F.relu(self.bn1(self.conv1(x)))
        x = F.relu(self.bn1(self.conv2(x)))
        x = F.relu(self.bn1(self.conv3(x)))
        x = F.relu(self.bn2(self.conv4(x)))
        x = F.relu(self.bn3(self.conv5(x)))
        return torch.amax(x, dim=2)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """points shape (B, N, 3) [m] → latent (B, latent); transposed to the authors' (B, 3, N) inside."""
        return self.forward_channels_first(points.transpose(1, 2))


class PointCloudDecoder(nn.Module):
    """Fully connected decoder: latents (B, latent) → clouds (B, N, 3) [m]. Authors' ``AutoEncoder`` decoder.

    ``norm``: the GroupNorm applied after fc1 and fc2; pass the encoder's ``bn3`` to share it as the authors
    do (:class:`PointCloudAutoEncoder`), or None for an own GroupNorm(1, latent) (a standalone decoder).
    """

    def __init__(self, n_points: int = 256, latent: int = 256, norm: nn.GroupNorm | None = None) -> None:
        super().__init__()
        if n_points < 1 or latent < 1:
            raise ModelInputError(f"n_points and latent must be >= 1, got {n_points}, {latent}")
        if norm is not None and norm.num_channels != latent:
            raise ModelInputError(f"shared norm has {norm.num_channels} channels, latent is {latent}")
        self.n_points = n_points
        self.latent = latent
        self.fc1 = nn.Linear(latent, latent)
        self.fc2 = nn.Linear(latent, latent)
        self.fc3 = nn.Linear(latent, 3 * n_points)
        self.bn3 = norm if norm is not None else nn.GroupNorm(1, latent)

    def forward_channels_first(self, z: torch.Tensor) -> torch.Tensor:
        """The authors' layout: z (B, latent) → (B, 3, N)."""
        x = F.relu(self.bn3(self.fc1(z)))
        x = F.relu(self.bn3(self.fc2(x)))
        out: torch.Tensor = self.fc3(x)
        return out.reshape(z.shape[0], 3, self.n_points)

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        """latent (B, latent) → points (B, N, 3) [m] (the authors' (B, 3, N) transposed)."""
        return self.forward_channels_first(latent).transpose(1, 2)


class PointCloudAutoEncoder(nn.Module):
    """Encoder + decoder sharing the encoder's ``bn3`` exactly as the authors' ``AutoEncoder`` does."""

    def __init__(self, n_points: int = 256, latent: int = 256) -> None:
        super().__init__()
        self.n_points = n_points
        self.latent = latent
        self.encoder = PointCloudEncoder(latent)
        self.decoder = PointCloudDecoder(n_points, latent, norm=self.encoder.bn3)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """points (B, N, 3) → reconstruction (B, n_points, 3) [m]."""
        out: torch.Tensor = self.decoder(self.encoder(points))
        return out


class RewardNet(nn.Module):
    """Learned per-step reward of an end-effector position given the scene latent (authors' layer names)."""

    def __init__(self, latent: int = 256, branch_dropout: float = 0.3, joint_dropout: float = 0.0) -> None:
        super().__init__()
        for name, p in (("branch_dropout", branch_dropout), ("joint_dropout", joint_dropout)):
            if not 0.0 <= p < 1.0:
                raise ModelInputError(f"{name} must be within [0, 1), got {p}")
        self.latent = latent
        self.obj_fc1 = nn.Linear(latent, 128)
        self.obj_fc2 = nn.Linear(128, 128)
        self.eef_fc1 = nn.Linear(3, 128)
        self.eef_fc2 = nn.Linear(128, 128)
        self.fc1 = nn.Linear(256, 128)
        self.fc2 = nn.Linear(128, 64)
        self.fc3 = nn.Linear(64, 1)
        self.obj_dropout1 = nn.Dropout(branch_dropout)
        self.obj_dropout2 = nn.Dropout(branch_dropout)
        self.eef_dropout1 = nn.Dropout(branch_dropout)
        self.eef_dropout2 = nn.Dropout(branch_dropout)
        self.dropout1 = nn.Dropout(joint_dropout)
        self.dropout2 = nn.Dropout(joint_dropout)
        self.dropout3 = nn.Dropout(joint_dropout)

    def object_features(self, latent: torch.Tensor) -> torch.Tensor:
        """Object branch: latent (..., latent) → (..., 128)."""
        obj = self.obj_dropout1(F.leaky_relu(self.obj_fc1(latent)))
        out: torch.Tensor = self.obj_dropout2(F.leaky_relu(self.obj_fc2(obj)))
        return out

    def eef_features(self, eef: torch.Tensor) -> torch.Tensor:
        """End-effector branch: eef (..., 3) [m] → (..., 128)."""
        e = self.eef_dropout1(F.leaky_relu(self.eef_fc1(eef)))
        out: torch.Tensor = self.eef_dropout2(F.leaky_relu(self.eef_fc2(e)))
        return out

    def head(self, joint: torch.Tensor) -> torch.Tensor:
        """From the fc1 pre-activation (..., 128) to the reward (...)."""
        x = self.dropout2(F.leaky_relu(joint))
        x = self.dropout3(F.leaky_relu(self.fc2(x)))
        out: torch.Tensor = self.fc3(x)
        return out.squeeze(-1)

    def object_share(self, latent: torch.Tensor) -> torch.Tensor:
        """The object branch's share of the fc1 pre-activation, bias included: latent (S, latent) → (S, 128).

        fc1 sees ``cat(eef_features, object_features)`` (the authors' order), so its weight's columns 128:
        belong to the object branch; with a constant latent this is computed once and broadcast."""
        out: torch.Tensor = F.linear(self.object_features(latent), self.fc1.weight[:, 128:], self.fc1.bias)
        return out

    def reward_with_share(self, eef: torch.Tensor, share: torch.Tensor) -> torch.Tensor:
        """Reward (N,) of eef (N, 3) [m] given :meth:`object_share` rows broadcastable to (N, 128)
        (eval mode: fc1's joint dropout is the identity, so this equals :meth:`forward`)."""
        return self.head(F.linear(self.eef_features(eef), self.fc1.weight[:, :128]) + share)

    def forward(self, eef: torch.Tensor, latent: torch.Tensor) -> torch.Tensor:
        """Layer-for-layer: eef (..., 3) [m], latent (..., latent) (same leading dims) → reward (...)."""
        x = self.dropout1(torch.cat((self.eef_features(eef), self.object_features(latent)), dim=-1))
        return self.head(self.fc1(x))

    def trajectory_return(self, eef: torch.Tensor, latent: torch.Tensor) -> torch.Tensor:
        """T-REX return: eef (B, T, 3), latent (B, latent) or (B, T, latent) → Σ_t r (B,)."""
        if latent.dim() == 2:
            latent = latent[:, None, :].expand(-1, eef.shape[1], -1)
        return self.forward(eef, latent).sum(dim=1)


class LatentStandardisation(nn.Module):
    """``(z − mean) / std`` per latent dimension (constants, shape (latent,) each): the input map of reward and
    policy nets trained on standardised latents, kept as its own two graph ops instead of folded into the
    first layer. Folding it multiplies the first layer's weights by 1/std (mean/std up to ≈ 400 on the
    mock cell's latents), so in float32 the weight-times-latent products cancel against the folded bias and
    lose ≈ 400× the rounding (measured: the exported policies then differ from torch by up to 1e-4 where
    1e-5 is required); subtracting first keeps the precision."""

    def __init__(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        super().__init__()
        if mean.ndim != 1 or mean.shape != std.shape:
            raise ModelInputError(
                f"latent_norm: mean and std must share one shape (latent,), got {tuple(mean.shape)}, "
                f"{tuple(std.shape)}"
            )
        if not bool(torch.all(torch.isfinite(mean))) or not bool(torch.all(torch.isfinite(std) & (std > 0))):
            raise ModelInputError("latent_norm: mean must be finite and std finite and > 0 in every dimension")
        self.register_buffer("mean", mean.detach().to(torch.float32).clone())
        self.register_buffer("std", std.detach().to(torch.float32).clone())

    def forward(self, latent: torch.Tensor) -> torch.Tensor:
        """latent (..., latent) → standardised (..., latent)."""
        mean = self.get_buffer("mean")
        std = self.get_buffer("std")
        return (latent - mean) / std


class RewardGraph(nn.Module):
    """Export form of :class:`RewardNet`: latent (1, latent) + eef (N, 3) → reward (N,).

    The object branch and its share of fc1 (columns 128: of fc1's weight, since the authors concatenate
    ``(eef, obj)``) run once per call and are broadcast over the N positions.
    """

    def __init__(self, net: RewardNet, latent_norm: LatentStandardisation | None = None) -> None:
        super().__init__()
        self.net = net
        self.latent_norm = latent_norm

    def forward(self, latent: torch.Tensor, eef: torch.Tensor) -> torch.Tensor:
        n = self.net
        if self.latent_norm is not None:
            latent = self.latent_norm(latent)
        return n.reward_with_share(eef, n.object_share(latent))  # the object share (1, 128) broadcast


def _activation(name: str) -> nn.Module:
    options: dict[str, type[nn.Module]] = {
        "selu": nn.SELU,
        "elu": nn.ELU,
        "relu": nn.ReLU,
        "lrelu": nn.LeakyReLU,
        "tanh": nn.Tanh,
    }
    if name not in options:
        raise ModelInputError(f"unknown activation {name!r}; valid options: {sorted(options)}")
    return options[name]()


def _mlp(sizes: list[int], activation: str) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(_activation(activation))
    return nn.Sequential(*layers)


class ActorCritic(nn.Module):
    """The PPO policy: actor MLP (action mean), critic MLP (value), state-independent learned ``log_std``.

    ``layout`` is the order of the observation vector (see :class:`models.manifest.ObservationSpec`).
    """

    def __init__(
        self,
        latent: int = 256,
        actor_hidden: tuple[int, ...] = (256, 128, 64),
        critic_hidden: tuple[int, ...] = (256, 128, 64),
        initial_std: float = 1.0,
        activation: str = "selu",
        layout: tuple[ObservationPart, ObservationPart] = (ObservationPart.LATENT, ObservationPart.EEF),
    ) -> None:
        super().__init__()
        if not (initial_std > 0.0 and math.isfinite(initial_std)):
            raise ModelInputError(f"initial_std must be finite and > 0, got {initial_std}")
        if set(layout) != {ObservationPart.LATENT, ObservationPart.EEF}:
            raise ModelInputError(f"layout must hold latent and eef once each, got {layout}")
        if not actor_hidden or not critic_hidden:
            raise ModelInputError("actor_hidden and critic_hidden need at least one layer")
        self.latent = latent
        self.layout = tuple(layout)
        obs = latent + 3
        self.actor = _mlp([obs, *actor_hidden, 3], activation)
        self.critic = _mlp([obs, *critic_hidden, 1], activation)
        self.log_std = nn.Parameter(math.log(initial_std) * torch.ones(3))
        self._init(self.actor, [math.sqrt(2.0)] * len(actor_hidden) + [0.01])
        self._init(self.critic, [math.sqrt(2.0)] * len(critic_hidden) + [1.0])

    @staticmethod
    def _init(seq: nn.Sequential, gains: list[float]) -> None:
        linears = [m for m in seq if isinstance(m, nn.Linear)]
        for m, g in zip(linears, gains, strict=True):
            nn.init.orthogonal_(m.weight, gain=g)

    def eef_slice(self) -> slice:
        """Where eef sits in the observation vector."""
        return slice(0, 3) if self.layout[0] is ObservationPart.EEF else slice(self.latent, self.latent + 3)

    def latent_slice(self) -> slice:
        """Where the latent sits in the observation vector."""
        return slice(3, 3 + self.latent) if self.layout[0] is ObservationPart.EEF else slice(0, self.latent)

    def observation(self, latent: torch.Tensor, eef: torch.Tensor) -> torch.Tensor:
        """Observation(s) (..., latent + 3) in this policy's layout from latent (..., L) and eef (..., 3)."""
        parts = (eef, latent) if self.layout[0] is ObservationPart.EEF else (latent, eef)
        return torch.cat(parts, dim=-1)

    def action_mean(self, obs: torch.Tensor) -> torch.Tensor:
        """Raw (pre-squash) action mean (..., 3) of observations (..., latent + 3)."""
        out: torch.Tensor = self.actor(obs)
        return out

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """Critic value (...) of observations (..., latent + 3)."""
        out: torch.Tensor = self.critic(obs).squeeze(-1)
        return out

    def effective_std(self, convention: NoiseConvention) -> torch.Tensor:
        """Sampling std (3,): exp(log_std), or exp(log_std)² for the authors' ``std_squared`` quirk."""
        s = self.log_std.exp()
        return s * s if convention is NoiseConvention.STD_SQUARED else s

    def distribution(self, obs: torch.Tensor, convention: NoiseConvention) -> torch.distributions.Normal:
        """Diagonal Gaussian over raw actions (independent per axis), as the authors' MultivariateNormal."""
        return torch.distributions.Normal(self.action_mean(obs), self.effective_std(convention))


class PolicyGraph(nn.Module):
    """Export form of :class:`ActorCritic`'s actor: latent (1, L) + eef (N, 3) → mean (N, 3), log_std (3,).

    The latent's share of the first layer (its weight columns for the latent, plus the bias) is computed once
    per call and broadcast; the rest of the actor is unchanged.
    """

    def __init__(self, policy: ActorCritic, latent_norm: LatentStandardisation | None = None) -> None:
        super().__init__()
        self.policy = policy
        self.latent_norm = latent_norm

    def forward(self, latent: torch.Tensor, eef: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        p = self.policy
        if self.latent_norm is not None:
            latent = self.latent_norm(latent)
        first = p.actor[0]
        assert isinstance(first, nn.Linear)
        w = first.weight
        latent_share = F.linear(latent, w[:, p.latent_slice()], first.bias)  # (1, H)
        h = F.linear(eef, w[:, p.eef_slice()]) + latent_share  # (N, H)
        for layer in list(p.actor)[1:]:
            h = layer(h)
        return h, p.log_std * 1.0
