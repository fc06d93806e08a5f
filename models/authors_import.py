"""Import of checkpoints laid out like the authors' into our networks, and export to a stack. Needs torch.

The authors save plain ``state_dict``s with ``torch.save`` (GitHub ``Kuntz-Lab/RewardLearning_ISMR2024``,
folder ``dvrk_env/shape_servo_control/src/teleoperation/cuttingTask/``):

- autoencoder — ``pointcloud_representation_learning/training_AE.py`` saves ``AutoEncoder.state_dict()``
  (class in ``architecture.py``): flat keys ``conv1``…``conv5``, ``fc1``…``fc3``, ``bn1``…``bn3``, each
  ``.weight``/``.bias`` (no ``encoder.`` prefix; ``bn3`` serves both encoder and decoder).
- reward — ``reward_learning/fully_connected/train.py`` saves ``RewardNetPointCloudEEF.state_dict()``
  (``reward.py``): ``obj_fc1``, ``obj_fc2``, ``eef_fc1``, ``eef_fc2``, ``fc1``, ``fc2``, ``fc3``.
- policy — ``RL_policy/ppo.py`` ``PPO.save`` saves ``ActorCritic.state_dict()`` (``module.py``):
  ``actor.{0,2,4,6}``, ``critic.{0,2,4,6}`` (Linear layers between SELUs) and ``log_std``. Their open-loop
  script (``RL_policy/example_code.py``) feeds ``torch.cat((current_xyz, obj_emb))``: the observation is
  ``[eef, latent]``, and samples with scale_tril = diag(std²): import with ``std_squared``.

Our modules use the same attribute names, so the mapping is: autoencoder keys gain ``encoder.``/``decoder.``
prefixes (``bn3`` copied into both), reward and policy keys are identical. Key sets and tensor shapes are
checked exactly; a checkpoint with missing, unexpected or mis-shaped tensors is refused
(:class:`CheckpointError`) listing them.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Mapping
from pathlib import Path

import torch

from models.defaults import AUTHORS_OBSERVATION, UNCALIBRATED_OOD_THRESHOLD, paper_stack_spec
from models.errors import CheckpointError
from models.export import StackNetworks, export_stack
from models.manifest import Manifest, NoiseConvention, ObservationSpec, StackSpec
from models.networks import ActorCritic, PointCloudAutoEncoder, RewardNet

__all__ = [
    "AE_KEYS",
    "REWARD_KEYS",
    "load_state_dict",
    "autoencoder_from_authors",
    "autoencoder_to_authors",
    "reward_from_authors",
    "reward_to_authors",
    "policy_from_authors",
    "policy_to_authors",
    "import_authors_stack",
]

_WB = (".weight", ".bias")
AE_KEYS: tuple[str, ...] = tuple(
    f"{m}{s}"
    for m in ("conv1", "conv2", "conv3", "conv4", "conv5", "fc1", "fc2", "fc3", "bn1", "bn2", "bn3")
    for s in _WB
)
REWARD_KEYS: tuple[str, ...] = tuple(
    f"{m}{s}" for m in ("obj_fc1", "obj_fc2", "eef_fc1", "eef_fc2", "fc1", "fc2", "fc3") for s in _WB
)
_ENCODER_PARTS = ("conv1", "conv2", "conv3", "conv4", "conv5", "bn1", "bn2", "bn3")
_DECODER_PARTS = ("fc1", "fc2", "fc3")

StateDict = dict[str, torch.Tensor]


def load_state_dict(path: str | Path) -> StateDict:
    """Read a ``torch.save``d state_dict (tensors only, ``weights_only``) from ``path`` onto the CPU.

    Accepts a plain state_dict, or one wrapped as ``{"state_dict": …}`` / ``{"model_state_dict": …}``.
    """
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"no checkpoint file at {p}")
    try:
        obj = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises pickle/RuntimeError variants
        raise CheckpointError(f"{p}: not a readable torch checkpoint: {type(e).__name__}: {e}") from e
    if isinstance(obj, Mapping):
        for wrapper in ("state_dict", "model_state_dict"):
            if wrapper in obj and isinstance(obj[wrapper], Mapping):
                obj = obj[wrapper]
                break
    if not isinstance(obj, Mapping) or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise CheckpointError(f"{p}: expected a state_dict (name → tensor), got {type(obj).__name__}")
    return {str(k): v for k, v in obj.items()}


def _check_keys(sd: Mapping[str, torch.Tensor], expected: tuple[str, ...], what: str) -> None:
    missing = sorted(set(expected) - set(sd))
    unexpected = sorted(set(sd) - set(expected))
    if missing or unexpected:
        raise CheckpointError(
            f"{what} checkpoint does not have the authors' layout: missing keys {missing}, unexpected keys "
            f"{unexpected}; expected exactly {list(expected)}"
        )


def _load_into(module: torch.nn.Module, sd: Mapping[str, torch.Tensor], what: str) -> None:
    own = module.state_dict()
    bad = [
        f"{k}: checkpoint {tuple(v.shape)} vs expected {tuple(own[k].shape)}"
        for k, v in sd.items()
        if k in own and tuple(v.shape) != tuple(own[k].shape)
    ]
    if bad:
        raise CheckpointError(f"{what} checkpoint tensor shapes do not match: {bad}")
    nonfloat = [k for k, v in sd.items() if not v.is_floating_point()]
    if nonfloat:
        raise CheckpointError(f"{what} checkpoint tensors must be floating point: {nonfloat}")
    result = module.load_state_dict({k: v.float() for k, v in sd.items()}, strict=True)
    if result.missing_keys or result.unexpected_keys:  # pragma: no cover - strict=True raises first
        raise CheckpointError(f"{what}: missing {result.missing_keys}, unexpected {result.unexpected_keys}")


def autoencoder_from_authors(sd: Mapping[str, torch.Tensor]) -> PointCloudAutoEncoder:
    """Our :class:`PointCloudAutoEncoder` from the authors' ``AutoEncoder`` state_dict (sizes inferred)."""
    _check_keys(sd, AE_KEYS, "autoencoder")
    latent = int(sd["conv5.weight"].shape[0])
    out = int(sd["fc3.weight"].shape[0])
    if out % 3:
        raise CheckpointError(f"autoencoder fc3 has {out} outputs, not a multiple of 3 (3·N points)")
    ae = PointCloudAutoEncoder(n_points=out // 3, latent=latent)
    mapped: StateDict = {}
    for k, v in sd.items():
        part = k.split(".")[0]
        if part in _ENCODER_PARTS:
            mapped[f"encoder.{k}"] = v
        if part in _DECODER_PARTS or part == "bn3":
            mapped[f"decoder.{k}"] = v
    _load_into(ae, mapped, "autoencoder")
    return ae


def autoencoder_to_authors(ae: PointCloudAutoEncoder) -> StateDict:
    """The authors' flat ``AutoEncoder`` state_dict of our autoencoder (the shared ``bn3`` once)."""
    sd = ae.state_dict()
    out: StateDict = {}
    for k, v in sd.items():
        prefix, rest = k.split(".", 1)
        if prefix == "encoder" or (prefix == "decoder" and rest.split(".")[0] in _DECODER_PARTS):
            out[rest] = v.detach().clone()
    _check_keys(out, AE_KEYS, "autoencoder")
    return out


def reward_from_authors(sd: Mapping[str, torch.Tensor]) -> RewardNet:
    """Our :class:`RewardNet` from the authors' ``RewardNetPointCloudEEF`` state_dict."""
    _check_keys(sd, REWARD_KEYS, "reward")
    net = RewardNet(latent=int(sd["obj_fc1.weight"].shape[1]))
    _load_into(net, sd, "reward")
    return net


def reward_to_authors(net: RewardNet) -> StateDict:
    """The authors' ``RewardNetPointCloudEEF`` state_dict of our reward net (identical key names)."""
    return {k: v.detach().clone() for k, v in net.state_dict().items()}


_SEQ = re.compile(r"^(actor|critic)\.(\d+)\.(weight|bias)$")


def _hidden(sd: Mapping[str, torch.Tensor], head: str) -> tuple[int, tuple[int, ...]]:
    idx = sorted({int(m.group(2)) for k in sd if (m := _SEQ.match(k)) and m.group(1) == head})
    if not idx or idx != list(range(0, 2 * len(idx), 2)):
        raise CheckpointError(
            f"policy checkpoint: {head} layers must be {head}.0, {head}.2, … (Linear between activations), "
            f"found indices {idx}"
        )
    widths = [int(sd[f"{head}.{i}.weight"].shape[0]) for i in idx]
    return int(sd[f"{head}.0.weight"].shape[1]), tuple(widths[:-1])


def policy_from_authors(
    sd: Mapping[str, torch.Tensor], observation: ObservationSpec = AUTHORS_OBSERVATION
) -> ActorCritic:
    """Our :class:`ActorCritic` from the authors' ``ActorCritic`` state_dict (hidden sizes inferred).

    ``observation``: the layout their policy was trained with — ``[eef, latent]`` per their open-loop script.
    """
    if "log_std" not in sd:
        raise CheckpointError(f"policy checkpoint has no 'log_std'; keys: {sorted(sd)}")
    extra = sorted(k for k in sd if k != "log_std" and not _SEQ.match(k))
    if extra:
        raise CheckpointError(
            f"policy checkpoint has unexpected keys {extra}; expected actor.*, critic.*, log_std"
        )
    obs, actor_hidden = _hidden(sd, "actor")
    obs_c, critic_hidden = _hidden(sd, "critic")
    if obs != obs_c or obs != observation.size:
        raise CheckpointError(
            f"policy input sizes: actor {obs}, critic {obs_c}, observation.size {observation.size}"
        )
    if tuple(sd["log_std"].shape) != (3,):
        raise CheckpointError(f"policy log_std must have shape (3,), got {tuple(sd['log_std'].shape)}")
    policy = ActorCritic(
        latent=obs - 3, actor_hidden=actor_hidden, critic_hidden=critic_hidden, layout=observation.layout
    )
    _load_into(policy, sd, "policy")
    return policy


def policy_to_authors(policy: ActorCritic) -> StateDict:
    """The authors' ``ActorCritic`` state_dict of our policy (identical key names)."""
    return {k: v.detach().clone() for k, v in policy.state_dict().items()}


def import_authors_stack(
    encoder_ckpt: str | Path,
    reward_ckpt: str | Path,
    policy_ckpt: str | Path,
    out_dir: str | Path,
    noise: NoiseConvention = NoiseConvention.STD_SQUARED,
    observation: ObservationSpec = AUTHORS_OBSERVATION,
    spec: StackSpec | None = None,
    ood_threshold: float = UNCALIBRATED_OOD_THRESHOLD,
    overwrite: bool = False,
) -> Manifest:
    """Load the three authors'-layout checkpoints, export them as a verified stack in ``out_dir``.

    ``spec``: the non-file manifest fields; default the paper's (:func:`models.defaults.paper_stack_spec`)
    with ``noise``, ``observation`` and ``ood_threshold`` (uncalibrated) and provenance naming the checkpoints
    with their sha256. When ``spec`` is given, its noise/observation are used as they are.
    """
    paths = {"encoder": Path(encoder_ckpt), "reward": Path(reward_ckpt), "policy": Path(policy_ckpt)}
    ae = autoencoder_from_authors(load_state_dict(paths["encoder"]))
    if spec is None:
        described = ", ".join(
            f"{k}={p.name} sha256:{hashlib.sha256(p.read_bytes()).hexdigest()[:16]}" for k, p in paths.items()
        )
        spec = paper_stack_spec(
            data=f"authors' checkpoints: {described}",
            tool="models.authors_import",
            noise=noise,
            observation=observation,
            ood_threshold=ood_threshold,
        )
    policy = policy_from_authors(load_state_dict(paths["policy"]), spec.observation)
    reward = reward_from_authors(load_state_dict(paths["reward"]))
    nets = StackNetworks(encoder=ae.encoder, decoder=ae.decoder, reward=reward, policy=policy)
    return export_stack(nets, spec, out_dir, overwrite=overwrite)
