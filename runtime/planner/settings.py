"""Planner settings: rollouts N, horizon T, seed policy, convergence thresholds, out-of-distribution gate.

N and T default to the stack's manifest (paper: 200 × 30, FACTS §1). The gate is on by default; turning it
off needs :attr:`GateMode.OFF` AND a non-empty ``gate_off_reason``, and the planner logs a warning naming the
reason when it is built and on every plan the gate would have refused.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from models.manifest import Manifest
from runtime.planner.convergence import ConvergenceSettings
from runtime.planner.errors import InvalidPlannerSettings

__all__ = [
    "MAX_ROLLOUTS",
    "MAX_HORIZON",
    "MAX_SCORED_POSITIONS",
    "SEED_MAX",
    "SeedPolicy",
    "GateMode",
    "PlannerSettings",
]

MAX_ROLLOUTS = 100_000
MAX_HORIZON = 1000
MAX_SCORED_POSITIONS = 5_000_000
"""Bound on N·(T+1), the positions of one plan (≈ 60 MB of float32 positions): a typo must not eat the RAM."""
SEED_MAX = 2**64 - 1
"""Seeds are unsigned 64-bit integers (they are logged as ``uint64``)."""


class SeedPolicy(str, Enum):
    """Where a plan's seed comes from.

    ``required``: ``Planner.plan`` must be given a seed (default: every plan is reproducible by construction).
    ``entropy``: a seed left out is drawn from the OS's entropy (``secrets``) and recorded in the result, so
    the plan is still reproducible from the log.
    """

    REQUIRED = "required"
    ENTROPY = "entropy"


class GateMode(str, Enum):
    """Whether the out-of-distribution gate's verdict is enforced (``enforce``) or only recorded (``off``)."""

    ENFORCE = "enforce"
    OFF = "off"


def _count(name: str, v: object, hi: int) -> None:
    if v is None:
        return
    if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= hi:
        raise InvalidPlannerSettings(name, v, f"None (from the manifest) or an int within [1, {hi}]")


@dataclass(frozen=True)
class PlannerSettings:
    """How plans are made.

    Attributes:
        rollouts: N open-loop rollouts per plan; None = the manifest's ``rollouts`` (paper 200).
        horizon: T steps per rollout (positions 0..T, the start included); None = the manifest's ``horizon``
            (paper 30).
        seed_policy: see :class:`SeedPolicy`.
        convergence: the paper's mean/std thresholds [m] (0.005, 0.001).
        gate: :attr:`GateMode.ENFORCE` (default) refuses a cloud the autoencoder reconstructs worse than the
            manifest's threshold; :attr:`GateMode.OFF` only records the score.
        gate_off_reason: why the gate is off (required with ``OFF``, refused with ``ENFORCE``); it is logged.
    """

    rollouts: int | None = None
    horizon: int | None = None
    seed_policy: SeedPolicy = SeedPolicy.REQUIRED
    convergence: ConvergenceSettings = field(default_factory=ConvergenceSettings)
    gate: GateMode = GateMode.ENFORCE
    gate_off_reason: str | None = None

    def __post_init__(self) -> None:
        _count("rollouts", self.rollouts, MAX_ROLLOUTS)
        _count("horizon", self.horizon, MAX_HORIZON)
        if not isinstance(self.seed_policy, SeedPolicy):
            raise InvalidPlannerSettings("seed_policy", self.seed_policy, f"one of {[p for p in SeedPolicy]}")
        if not isinstance(self.convergence, ConvergenceSettings):
            raise InvalidPlannerSettings("convergence", self.convergence, "a ConvergenceSettings")
        if not isinstance(self.gate, GateMode):
            raise InvalidPlannerSettings("gate", self.gate, f"one of {[g for g in GateMode]}")
        reason = self.gate_off_reason
        if reason is not None and not isinstance(reason, str):
            raise InvalidPlannerSettings("gate_off_reason", reason, "None or a non-empty string")
        if self.gate is GateMode.OFF and (reason is None or not reason.strip()):
            raise InvalidPlannerSettings(
                "gate_off_reason", reason, "a non-empty reason when gate is GateMode.OFF (it is logged)"
            )
        if self.gate is GateMode.ENFORCE and reason is not None:
            raise InvalidPlannerSettings(
                "gate_off_reason", reason, "None while gate is GateMode.ENFORCE (the gate is on)"
            )
        if self.rollouts is not None and self.horizon is not None:
            self._check_size(self.rollouts, self.horizon)

    @staticmethod
    def _check_size(n: int, t: int) -> None:
        if n * (t + 1) > MAX_SCORED_POSITIONS:
            raise InvalidPlannerSettings(
                "rollouts * (horizon + 1)", n * (t + 1), f"at most {MAX_SCORED_POSITIONS} positions per plan"
            )

    def resolve(self, manifest: Manifest) -> tuple[int, int]:
        """(N, T) for a stack: these settings where given, else the manifest's ``rollouts``/``horizon``."""
        n = self.rollouts if self.rollouts is not None else manifest.rollouts
        t = self.horizon if self.horizon is not None else manifest.horizon
        _count("rollouts (resolved)", n, MAX_ROLLOUTS)
        _count("horizon (resolved)", t, MAX_HORIZON)
        self._check_size(n, t)
        return n, t
