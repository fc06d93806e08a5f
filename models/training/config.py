"""What a training run is: data sizes and seeds, network training budgets — the full stack and the smoke one.

:class:`DataParams` fixes every datum (scene seeds, counts, camera noise); its :meth:`DataParams.key` (a hash
of the parameters, the camera pose, intrinsics and perception settings) names the cache folders under the
work dir, so a re-run with the same parameters reuses what was generated. :class:`TrainingConfig` adds the
optimisation budgets. ``TrainingConfig.full()`` fits the whole stack (data included) in < 1 h on this 2-core
machine; reductions vs the paper are documented on each field. ``TrainingConfig.smoke()`` trains a tiny
stack in < 2 min for CI (not for use).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from models.errors import ModelError
from models.manifest import OOD_MARGIN_MAX
from models.training.cloud_dataset import CloudSource

__all__ = [
    "AE_SEED_BASE",
    "CAMERA_PATHS",
    "DEMO_TRAIN_SEED_BASE",
    "DEMO_TEST_SEED_BASE",
    "EVAL_SEED_BASE",
    "DataParams",
    "AutoencoderConfig",
    "RewardConfig",
    "PolicyConfig",
    "BCConfig",
    "TrainingConfig",
    "SAMPLE_EFFICIENCY_PAIRS",
    "TRAINING_RECORD",
]

AE_SEED_BASE = 1_000_000
"""Scene seeds of the autoencoder set: AE_SEED_BASE + i (disjoint from every other set below)."""
DEMO_TRAIN_SEED_BASE = 2_000_000
"""Scene seeds of the K demonstration (reward training) scenes."""
DEMO_TEST_SEED_BASE = 2_100_000
"""Scene seeds of the held-out demonstration scenes (reward test pairs)."""
EVAL_SEED_BASE = 3_000_000
"""Scene seeds of the held-out planning-evaluation scenes (no training set uses them)."""

TRAINING_RECORD = "training.json"
"""The stack's data-free provenance beside the manifest: config, data params, perception settings, figures."""

SAMPLE_EFFICIENCY_PAIRS: tuple[int, ...] = (13050, 6525, 3262, 1631, 815, 407)
"""The paper's Table II pair counts."""


def _positive(name: str, v: object) -> None:
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise ModelError(f"{name} must be an int >= 1, got {v!r}")


@dataclass(frozen=True)
class DataParams:
    """Every datum of a run (the scenes are nominal mock-cell tissue with a random attachment point).

    Attributes:
        ae_clouds: autoencoder clouds (paper: 10,000), scene seeds ``AE_SEED_BASE + i``; 5 % held out (AE
            validation and OOD-threshold calibration).
        demo_scenes: K demonstration scenes (paper: 60; here 5,000 — a measured departure: with K = 60 the
            learned reward's peak generalises to held-out scenes only as far as 60 scenes can pin down the
            latent → attachment map (reward proxy, 100 eval scenes: peak 4.9 mm median, 51 % within 5 mm,
            though 2.5 mm / 93 % on the 60 training scenes; a ridge probe fitted on 60 latents: 4.7 mm,
            59 %); K = 600: 3.7 mm / 73 % (proxy, AE scenes), full pipeline 4.6 mm / 57 %, planning 0.61;
            K = 2,000: 4.2 mm / 65 %, planning 0.66 (a ridge probe on 9,500 latents: 3.9 mm, 70 %). C and
            M unchanged, so ≈ 7 pairs per scene instead of 233; rendering 2,000 clouds costs ≈ 4 min.
            K = 5,000 with M = 56,000 and no branch dropout (:class:`RewardConfig`): planning 0.83 (session 4).
        demo_test_scenes: held-out demonstration scenes for the reward test pairs.
        trajectories: C suboptimal trajectories per scene (paper: 30).
        horizon: steps per trajectory (30; 31 positions with the fixed start).
        train_pairs: M ranked pairs sampled with replacement within a scene (paper: 14,000; here 56,000,
            ≈ 11 per scene of the K = 5,000 — with the paper's 14,000 there are < 3 per scene).
        test_pairs: held-out pairs (from the held-out scenes).
        noise_std: virtual D405 depth noise σ at 0.3 m [m].
        seed: seed of the demonstrations and pair sampling.
        camera: the camera path the training clouds (AE and demos) are rendered through, a
            :class:`~models.training.cloud_dataset.CloudSource` value: ``"virtual_d405"`` (default since
            session 6: ``rs.software_device`` + the driver's filters, what the runtime perceives) or
            ``"renderer"`` (the depth render alone, as before). Measured on 40 scenes, the two paths'
            clouds differ by 1.3 mm mean nearest-neighbour distance and −0.57 mm in mean height; a stack
            trained on renderer clouds placed its reward peak within 5 mm of the attachment on 97 % of
            (renderer) training scenes but 79 % of (virtual D405) held-out scenes, 1 mm further off in y.
            Records without the key (before session 6) mean ``"renderer"``.
    """

    ae_clouds: int = 10_000
    demo_scenes: int = 5000
    demo_test_scenes: int = 20
    trajectories: int = 30
    horizon: int = 30
    train_pairs: int = 56_000
    test_pairs: int = 2_000
    noise_std: float = 0.0005
    seed: int = 0
    aim_noise_max: float = 0.02
    """Largest aiming error of the suboptimal demonstrator [m] (:class:`SuboptimalPlanner`). Without it
    (0, session 1) every demo heading for b reaches b exactly and the pairs are decided by dwell time, which a
    scene-independent bump over the attachment rectangle ranks well (held-out accuracy 0.95–0.96) — the
    reward proxy's peak stayed 14–15 mm from b, even on the training scenes and with K = 2,000. With 2 cm
    (and box-scaled positions, :mod:`models.training.eef_norm`) the pairs rank dwell points by their
    distance to b: K = 60, peak 4.9 mm median (accuracy 0.87); K = 600, 3.7 mm (0.89)."""

    camera: str = "virtual_d405"

    def __post_init__(self) -> None:
        for name in ("ae_clouds", "demo_scenes", "demo_test_scenes", "horizon", "train_pairs", "test_pairs"):
            _positive(name, getattr(self, name))
        if (
            isinstance(self.trajectories, bool)
            or not isinstance(self.trajectories, int)
            or self.trajectories < 2
        ):
            raise ModelError(f"trajectories must be an int >= 2 (pairs need two), got {self.trajectories!r}")
        if not 0.0 <= self.noise_std <= 0.02:
            raise ModelError(f"noise_std must lie in [0, 0.02] m, got {self.noise_std}")
        if self.camera not in CAMERA_PATHS:
            raise ModelError(f"camera must be one of {', '.join(CAMERA_PATHS)}, got {self.camera!r}")

    @property
    def source(self) -> CloudSource:
        """:attr:`camera` as the :class:`~models.training.cloud_dataset.CloudSource` it names."""
        return CloudSource(self.camera)

    def to_dict(self) -> dict[str, object]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> DataParams:
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ModelError(f"data params: unknown keys {unknown}; valid: {sorted(known)}")
        if "camera" not in d:  # a record from before the camera path was recorded: the renderer
            d = {**d, "camera": "renderer"}
        return cls(**d)  # type: ignore[arg-type]

    def key(self, *extra: object) -> str:
        """12-hex-digit hash of these parameters and ``extra`` (camera pose, perception settings, …)."""
        text = json.dumps([self.to_dict(), *[_jsonable(e) for e in extra]], sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    def describe(self) -> str:
        """One line for the manifest's provenance ``data`` field."""
        return (
            f"mock cell (sim_mock nominal tissue, random attachment; virtual D405 noise "
            f"{self.noise_std} m at 0.3 m, nominal T_task_camera, camera path {self.camera}; "
            f"runtime.perception): "
            f"AE {self.ae_clouds} clouds (seeds "
            f"{AE_SEED_BASE}+i); demos K={self.demo_scenes} scenes (seeds {DEMO_TRAIN_SEED_BASE}+k) x "
            f"C={self.trajectories} suboptimal trajectories of {self.horizon} steps (aim noise <= "
            f"{self.aim_noise_max} m), M={self.train_pairs} "
            f"pairs; held-out {self.demo_test_scenes} scenes (seeds {DEMO_TEST_SEED_BASE}+k), "
            f"{self.test_pairs} pairs; demo seed {self.seed}"
        )


CAMERA_PATHS = tuple(source.value for source in CloudSource)
"""The values of :attr:`DataParams.camera`: :class:`~models.training.cloud_dataset.CloudSource`'s."""


def _jsonable(x: object) -> object:
    if isinstance(x, np.ndarray):
        return np.round(x.astype(np.float64), 12).tolist()
    return x


@dataclass(frozen=True)
class AutoencoderConfig:
    """Autoencoder training. Paper: Adam 1e-3 halved every 100 epochs, 201 epochs, batch 300.

    Reduction: ``epochs`` (and the halving period with it) — one epoch of 9,500 clouds costs ≈ 20–40 s here.
    EMD: exact assignment (Hungarian) on the first ``emd_subset`` clouds of each batch.
    """

    epochs: int = 7
    batch: int = 300
    lr: float = 1e-3
    halve_every: int = 8
    emd_subset: int = 16
    one_fifth: float = 0.2
    scale_input: bool = True
    """Train the encoder on clouds mapped from the perception crop box onto [−1, 1]³, folded into its first
    convolution at export (:mod:`models.training.cloud_norm`). Measured, 100 held-out eval scenes: a ridge
    probe of the attachment from the latent 70 % → 86–89 % within 5 mm; the full pipeline's learned-reward
    planning success 0.69 → 0.75 and BC perfect 0.38 → 0.62 (reward held-out accuracy 0.89 → 0.90).
    False: the paper's encoder on metres."""


@dataclass(frozen=True)
class RewardConfig:
    """T-REX. Paper: Adam 1.5e-3, weight decay 1e-5, 401 epochs, batch 5000 (≈ 1,100 optimiser steps on
    14,000 pairs). Here batch 500 × 72 epochs = 2,016 steps (a tenth of the paper's pairs per step; K = 600:
    1,008 steps peak 4.6 mm / 57 % within 5 mm, planning 0.61; 2,016 steps 4.1 mm / 61 %, planning 0.60).
    Session 1 shipped 168 steps × 1000 (peak 14.8 mm from b, no latent use). Tried:
    Gaussian noise 0.5 on the standardised latent (K = 60): peak 5.6 mm / 43 % within 5 mm vs 4.9 mm / 51 %
    without — not used. Session 4 (K = 5,000, M = 56,000, no branch dropout): 36 epochs × 112 batches =
    4,032 steps, planning 0.83 (vs 0.74 for the session-3 stack: K = 2,000, M = 14,000, dropout 0.3)."""

    epochs: int = 36
    batch: int = 500
    lr: float = 1.5e-3
    weight_decay: float = 1e-5
    sample_efficiency_steps: int = 300
    """Optimiser steps of each sample-efficiency reward net (whatever its number of pairs)."""
    latent_noise: float = 0.0
    """Std of Gaussian noise on the standardised latent of each training pair (fresh per step; 0 = off)."""
    branch_dropout: float = 0.0
    """Dropout inside the object and end-effector branches while training (the authors': 0.3; a measured
    departure). With the scaled-input encoder (planning success, 100 eval scenes, one seed each, run-to-run
    spread ≈ ±0.05), K = 2,000, M = 14,000: 0.3 → 0.75, 0.1 → 0.73, 0.0 → 0.78 (train accuracy 0.997: it
    memorises); M = 56,000 for the same steps with 0.3 → 0.74; K = 5,000 with 0.3 → 0.75. Together —
    K = 5,000, M = 56,000, 0.0, 4,032 steps — 0.83 with train accuracy 0.96 (no longer memorising): the
    authors' dropout had been holding the reward back once the data covered enough scenes."""
    average_from: float | None = None
    """Stochastic weight averaging (ours; off by default, as the authors): with a fraction in [0, 1) the
    trained reward is the running mean of the parameters sampled every 20 steps from that fraction of the
    epochs on. Measured in session 5 on the session-4 data: in side runs (3 seeds, peak within 5 mm on the
    100 eval scenes) the average scored 0.87 / 0.83 / 0.85 vs 0.85 / 0.78 / 0.87 for the last iterate; the
    full stack retrained with 0.5 planned 0.86 on the eval scenes (session-4 stack 0.83) but 84/100 on the
    sim-cell benchmark's scenes (session-4 stack 87/100) — no gain over the 200 scenes together, so the
    default stays the last iterate (the session-6 stack, on other clouds, is the last iterate too). An
    ensemble of three last-iterate seeds reached 0.87–0.89 (peak) at three
    times the reward's training cost — not used either."""

    def __post_init__(self) -> None:
        if self.average_from is not None and not (
            isinstance(self.average_from, float) and 0.0 <= self.average_from < 1.0
        ):
            raise ModelError(f"reward average_from must be None or a float in [0, 1), got {self.average_from!r}")


@dataclass(frozen=True)
class PolicyConfig:
    """PPO on a per-step reward. Paper: 450 parallel robots (Isaac Gym). Here the env is eef_{t+1} =
    squash(a_t) (position control: the executor tracks it), ``envs`` parallel envs each with a training
    scene's latent, 30-step episodes from the fixed start.

    Measured on the 100 eval scenes (torch rollouts, policy mean; K = 600 aim-noise reward; box-scaled
    positions): 120 iterations at a constant lr collapsed twice (training distance 5.6 → 31 mm at
    iteration 100) and ended at 6.9 mm median, 32 % within 5 mm; 200 iterations with the lr decaying
    linearly to 5 %: 3.9 mm, 67 % (the GT-reward oracle: 3.4 mm, 74 %; before the box scaling 6 mm)."""

    iterations: int = 200
    envs: int = 256
    epochs: int = 4
    minibatches: int = 4
    lr: float = 1e-3
    gamma: float = 0.0
    """Discount. 0: in this env the reward of step t depends on a_t alone (eef_{t+1} = squash(a_t) is
    absolute), later rewards depend on a_t only through the policy's state dependence, so the return-to-go
    adds variance, not signal. Measured (GT reward, 60 iterations × 256 envs): γ 0 → last-step distance
    2.5 mm, γ 0.99 (512 envs) → 18 mm."""
    lam: float = 0.95
    clip: float = 0.2
    value_coef: float = 1.0
    entropy_coef: float = 0.0
    max_grad_norm: float = 1.0
    initial_std: float = 1.0
    log_std_lr: float = 1e-2
    """Adam lr of the learned log-std (its own parameter group): with a few thousand optimiser steps the
    shared lr could move log-std by only ≈ 1, too little for rollouts tight enough for a 5 mm success."""
    lr_final_fraction: float = 0.05
    """Both learning rates decay linearly from their value at the first iteration to this fraction of it
    at the last (1 = constant)."""


@dataclass(frozen=True)
class BCConfig:
    """Behavioural cloning baselines (deterministic actor regression, then a fitted log-std)."""

    epochs: int = 10
    batch: int = 1024
    lr: float = 1e-3


@dataclass(frozen=True)
class TrainingConfig:
    """A whole run: data, the four trainings, the OOD calibration."""

    data: DataParams = field(default_factory=DataParams)
    autoencoder: AutoencoderConfig = field(default_factory=AutoencoderConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    bc: BCConfig = field(default_factory=BCConfig)
    seed: int = 0
    workers: int = 2
    ood_margin: float = 1.5
    """OOD threshold = ``ood_margin`` × the 99th percentile of held-out in-distribution Chamfer errors, in
    [1, :data:`models.manifest.OOD_MARGIN_MAX`] (a manifest with a larger one is refused)."""
    sample_efficiency: bool = False
    """Train the sample-efficiency reward nets inside the run (off by default to keep the full run under an
    hour on the shared machine: ``cautery models eval --sample-efficiency`` computes and records them)."""
    baselines: bool = True
    is_smoke: bool = False

    def __post_init__(self) -> None:
        _positive("workers", self.workers)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ModelError(f"seed must be an int >= 0, got {self.seed!r}")
        if not 1.0 <= self.ood_margin <= OOD_MARGIN_MAX:
            raise ModelError(
                f"ood_margin must be in [1, {OOD_MARGIN_MAX:g}] (models.manifest.OOD_MARGIN_MAX), got {self.ood_margin}"
            )

    @classmethod
    def full(cls, seed: int = 0) -> TrainingConfig:
        return cls(seed=seed)

    @classmethod
    def smoke(cls, seed: int = 0) -> TrainingConfig:
        """A tiny stack for CI (< 2 min): few clouds, few epochs; not a usable model."""
        return cls(
            data=DataParams(
                ae_clouds=60,
                demo_scenes=6,
                demo_test_scenes=3,
                trajectories=8,
                train_pairs=300,
                test_pairs=100,
            ),
            autoencoder=AutoencoderConfig(epochs=2, batch=30, halve_every=1, emd_subset=4),
            reward=RewardConfig(epochs=3, batch=100, sample_efficiency_steps=2),
            policy=PolicyConfig(iterations=3, envs=32, epochs=2, minibatches=2),
            bc=BCConfig(epochs=2, batch=256),
            seed=seed,
            sample_efficiency=False,
            baselines=False,
            is_smoke=True,
        )

    def with_seed(self, seed: int) -> TrainingConfig:
        return replace(self, seed=seed)

    def to_dict(self) -> dict[str, object]:
        return asdict(self)
