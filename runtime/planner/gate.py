"""The out-of-distribution gate: refuse a cloud the stack's autoencoder cannot reconstruct.

The paper's two real-robot failures stopped short because out-of-distribution clouds were poorly
reconstructed (FACTS §1). The score is the symmetric Chamfer distance [m²] between the input cloud and the
decoder's reconstruction of its latent (:func:`models.ood.chamfer_distance`, the unit of
``manifest.ood.threshold``); above the threshold, or NaN, the cloud is out of distribution (fail closed,
:meth:`models.manifest.OodSpec.is_out_of_distribution`).

The planner encodes the cloud once and hands the same latent to the gate and to the rollouts, so the gate
costs one decoder call and one 256 × 256 distance matrix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from models.errors import ModelError
from models.ood import chamfer_distance
from models.stack import ModelStack
from runtime.planner.errors import PlannerError, PlannerModelError
from runtime.planner.settings import GateMode

__all__ = ["GateResult", "evaluate_gate"]


@dataclass(frozen=True)
class GateResult:
    """The gate's verdict on one cloud.

    Attributes:
        score: Chamfer distance [m²] of the cloud to its reconstruction (NaN only if a model misbehaved).
        threshold: the manifest's ``ood.threshold`` [m²].
        accepted: ``score <= threshold`` (NaN → False): the cloud looks in distribution.
        mode: whether the verdict is enforced (:attr:`GateMode.ENFORCE`) or only recorded (``OFF``).
    """

    score: float
    threshold: float
    accepted: bool
    mode: GateMode = GateMode.ENFORCE

    def __post_init__(self) -> None:
        if not (math.isfinite(self.threshold) and self.threshold > 0.0):
            raise PlannerError(f"gate threshold must be finite and > 0 [m²], got {self.threshold!r}")
        if self.accepted and not self.score <= self.threshold:
            raise PlannerError(f"gate cannot accept score {self.score!r} above threshold {self.threshold!r}")
        if not isinstance(self.mode, GateMode):
            raise PlannerError(f"gate mode must be one of {[m for m in GateMode]}, got {self.mode!r}")

    @property
    def refuses(self) -> bool:
        """True when the plan must be refused: the gate is enforced and the cloud was not accepted."""
        return self.mode is GateMode.ENFORCE and not self.accepted

    @property
    def margin(self) -> float:
        """``score / threshold`` (> 1 is out of distribution)."""
        return self.score / self.threshold


def evaluate_gate(
    stack: ModelStack,
    cloud: npt.NDArray[np.float32],
    latent: npt.NDArray[np.float32],
    mode: GateMode = GateMode.ENFORCE,
) -> GateResult:
    """Score ``cloud`` against the decoder's reconstruction of ``latent``.

    Args:
        stack: the loaded model stack (decoder and ``manifest.ood``).
        cloud: the planner's input cloud, shape (points, 3) [m], task frame.
        latent: ``stack.encode(cloud[None])``, shape (1, latent).
        mode: enforce or only record the verdict.
    Raises:
        PlannerModelError: the decoder failed (the model error is chained).
    """
    try:
        recon = stack.decode(latent)[0]
    except ModelError as e:
        raise PlannerModelError("gate", f"decoder failed: {e}") from e
    score = chamfer_distance(cloud, recon)
    ood = stack.manifest.ood
    return GateResult(
        score=score, threshold=ood.threshold, accepted=not ood.is_out_of_distribution(score), mode=mode
    )
