"""The paper's cutting-task numbers as a :class:`~models.manifest.StackSpec` (FACTS §1–2), torch-free.

Sources (GitHub ``Kuntz-Lab/RewardLearning_ISMR2024``, folder
``dvrk_env/shape_servo_control/src/teleoperation/cuttingTask/``):

- ``RL_policy/example_code.py``: start ``[0, -0.3, 0.05]``; ``sigmoid_clip`` box x [−0.1, 0.1],
  y [−0.45, −0.35], z [EEF_GROUND_Z_OFFSET = 0.03, 0.1]; 200 rollouts of 30 steps; return normalisation
  ``reward_mean = -61.79318511295319``, ``reward_std = 0.22390996351244896`` applied as
  ``(R − reward_mean·31)/reward_std``; observation ``torch.cat((current_xyz, obj_emb))`` = [eef, latent].
- ``RL_policy/module.py``: sampling ``MultivariateNormal(mean, scale_tril=diag(std·std))`` (std² quirk).
- ``pointcloud_representation_learning/architecture.py``: 256 points, 256-d embedding.

Perception defaults are the mock cell's (crop above the table, 256 points by farthest-point sampling).
"""

from __future__ import annotations

from models.manifest import (
    Box3,
    NoiseConvention,
    NoiseSpec,
    ObservationPart,
    ObservationSpec,
    OodSpec,
    PerceptionSpec,
    Provenance,
    ReturnNormalisation,
    StackSpec,
)
from models.provenance import code_version, utc_now_iso

__all__ = [
    "PAPER_ACTION_BOX",
    "PAPER_START",
    "PAPER_RETURN_NORMALISATION",
    "AUTHORS_OBSERVATION",
    "OWN_OBSERVATION",
    "UNCALIBRATED_OOD_THRESHOLD",
    "paper_stack_spec",
]

PAPER_ACTION_BOX = Box3(min=(-0.1, -0.45, 0.03), max=(0.1, -0.35, 0.1))
PAPER_START: tuple[float, float, float] = (0.0, -0.3, 0.05)
PAPER_RETURN_NORMALISATION = ReturnNormalisation(
    offset_per_step=-61.79318511295319, scale=0.22390996351244896
)
AUTHORS_OBSERVATION = ObservationSpec(layout=(ObservationPart.EEF, ObservationPart.LATENT), size=259)
OWN_OBSERVATION = ObservationSpec(layout=(ObservationPart.LATENT, ObservationPart.EEF), size=259)
UNCALIBRATED_OOD_THRESHOLD = 2.0e-4
"""[m²] a placeholder gate for stacks not calibrated on data (≈ 1 cm RMS nearest-neighbour error each way)."""


def paper_stack_spec(
    *,
    data: str,
    tool: str,
    noise: NoiseConvention = NoiseConvention.STD,
    observation: ObservationSpec = OWN_OBSERVATION,
    ood_threshold: float = UNCALIBRATED_OOD_THRESHOLD,
    return_normalisation: ReturnNormalisation = PAPER_RETURN_NORMALISATION,
    perception: PerceptionSpec | None = None,
    seed: int | None = None,
    metrics: dict[str, float] | None = None,
) -> StackSpec:
    """A :class:`StackSpec` with the paper's sizes, box, start, horizon and rollouts, and fresh provenance."""
    return StackSpec(
        points=256,
        latent=256,
        observation=observation,
        action_box=PAPER_ACTION_BOX,
        start=PAPER_START,
        horizon=30,
        rollouts=200,
        noise=NoiseSpec(convention=noise),
        return_normalisation=return_normalisation,
        ood=OodSpec(threshold=ood_threshold),
        perception=perception or PerceptionSpec(),
        provenance=Provenance(
            data=data,
            seed=seed,
            code_version=code_version(),
            created=utc_now_iso(),
            tool=tool,
            metrics=dict(metrics or {}),
        ),
    )
