"""The planner: one task-frame cloud + a seed → a :class:`PlanResult` (the decision half of a trial).

Stages (each timed): encode the cloud ONCE → the out-of-distribution gate on that latent (decoder
reconstruction Chamfer vs the manifest's threshold) → N open-loop rollouts × T steps → reward calls over all
positions (in cache-sized chunks) → argmax of the normalised return → the paper's convergence rule on the
chosen rollout.

Outcomes are results, not exceptions: ``PLANNED`` (waypoints 0..k exist), ``NO_CONVERGENCE`` (the chosen
rollout never settles within T: no waypoints; the authors' script crashes here), ``OOD_REFUSED`` (the gate
refused the cloud: no waypoints, whatever the rollouts say). The gate's verdict is decided before any
rollout is offered: rollouts of a refused cloud are still sampled and kept for the log ("what the stack
would have done"), but only :attr:`PlanResult.waypoints` is ever to be executed, and it is None unless
``PLANNED``. Bad input (shape, NaN, seed) and failing models raise
:class:`~runtime.planner.errors.PlannerError`.
"""

from __future__ import annotations

import logging
import secrets
import time
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from enum import Enum
from types import MappingProxyType

import numpy as np
import numpy.typing as npt

from models.errors import ModelError
from models.stack import ModelStack
from runtime.planner.convergence import ConvergenceResult, find_convergence
from runtime.planner.errors import (
    InvalidPlannerInput,
    InvalidPlannerSettings,
    PlannerError,
    PlannerModelError,
)
from runtime.planner.gate import GateResult, evaluate_gate
from runtime.planner.ort_fast_path import OrtFastPath
from runtime.planner.rollouts import choose_rollout, draw_noise, sample_rollouts, score_rollouts
from runtime.planner.settings import SEED_MAX, GateMode, PlannerSettings, SeedPolicy

__all__ = ["PlanStatus", "PlanTimings", "PlanResult", "Planner"]

_log = logging.getLogger(__name__)

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]


class PlanStatus(str, Enum):
    """Outcome of a plan: only ``planned`` may be offered for execution."""

    PLANNED = "planned"
    NO_CONVERGENCE = "no_convergence"
    OOD_REFUSED = "ood_refused"


@dataclass(frozen=True)
class PlanTimings:
    """Wall time of each stage [s]; ``encode`` includes the input checks, ``reward`` the argmax and the
    convergence rule, ``total`` everything."""

    encode: float
    gate: float
    rollouts: float
    reward: float
    total: float


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class PlanResult:
    """Everything a plan decided and everything it looked at (for the operator, the log and replay).

    Attributes:
        status: see :class:`PlanStatus`.
        rollouts: all sampled positions, shape (N, T + 1, 3) float32 [m], task frame (row 0 = start).
        step_rewards: learned reward of each position, shape (N, T + 1) float32.
        returns: normalised learned returns, shape (N,) float64.
        chosen_index: argmax of ``returns`` (ties → lowest index).
        chosen_trajectory: ``rollouts[chosen_index]``, shape (T + 1, 3) float32 [m] — for display; execute
            only :attr:`waypoints`.
        convergence: the convergence rule on the chosen rollout (truncation index k, position k, delta
            curves).
        gate: the out-of-distribution gate's result.
        seed: the seed of the plan's noise (logged; replays the plan bit for bit).
        model_hashes: ``{role: sha256}`` of the stack that planned.
        timings: per-stage wall time [s].
        settings: the settings the plan was made with.
        waypoints: positions 0..k of the chosen rollout, shape (k + 1, 3) float64 [m], task frame — only when
            ``PLANNED``, else None.
    """

    status: PlanStatus
    rollouts: F32
    step_rewards: F32
    returns: F64
    chosen_index: int
    chosen_trajectory: F32
    convergence: ConvergenceResult
    gate: GateResult
    seed: int
    model_hashes: Mapping[str, str]
    timings: PlanTimings
    settings: PlannerSettings
    waypoints: F64 | None

    def __post_init__(self) -> None:
        planned = self.status is PlanStatus.PLANNED
        if planned != (self.waypoints is not None):
            raise PlannerError(f"waypoints exist iff status is planned; status {self.status.value}")
        if planned and (self.gate.refuses or not self.convergence.converged):
            raise PlannerError("a planned result needs an accepting (or disabled) gate and convergence")

    @property
    def n_rollouts(self) -> int:
        return int(self.rollouts.shape[0])

    @property
    def horizon(self) -> int:
        return int(self.rollouts.shape[1] - 1)

    @property
    def predicted_return(self) -> float:
        """The chosen rollout's normalised learned return."""
        return float(self.returns[self.chosen_index])

    @property
    def truncation_index(self) -> int | None:
        """k (waypoints 0..k) when planned, else None."""
        return self.convergence.index if self.status is PlanStatus.PLANNED else None

    @property
    def attachment(self) -> F64 | None:
        """The estimated attachment point (position k) [m], shape (3,), when planned; else None."""
        return None if self.waypoints is None else self.waypoints[-1].copy()


class Planner:
    """Plans on one verified :class:`~models.stack.ModelStack` with fixed :class:`PlannerSettings`.

    Raises:
        InvalidPlannerSettings: the settings do not fit the stack (e.g. N·(T+1) too large).
    """

    def __init__(self, stack: ModelStack, settings: PlannerSettings | None = None) -> None:
        if not isinstance(stack, ModelStack):
            raise InvalidPlannerSettings("stack", type(stack).__name__, "a models.ModelStack (load_stack)")
        self._settings = settings if settings is not None else PlannerSettings()
        if not isinstance(self._settings, PlannerSettings):
            raise InvalidPlannerSettings("settings", self._settings, "a PlannerSettings")
        self._stack = stack
        self._n, self._t = self._settings.resolve(stack.manifest)
        self._fast = OrtFastPath(stack, horizon=self._t)  # the policy unrolled over the plan's T steps
        if not self._fast.unrolled:
            _log.info("policy not unrolled (%s): the rollouts run one policy call per step", self._fast.unroll_skipped)
        # the stack's intra-op threads become concurrent rollout blocks (see OrtFastPath); idle threads of a
        # dropped planner exit when the executor is garbage collected
        self._executor = (
            ThreadPoolExecutor(max_workers=self._fast.workers, thread_name_prefix="planner")
            if self._fast.workers > 1
            else None
        )
        m = stack.manifest
        self._start = np.asarray(m.start, dtype=np.float64)
        self._hashes: Mapping[str, str] = MappingProxyType(dict(stack.hashes))
        if self._settings.gate is GateMode.OFF:
            _log.warning(
                "out-of-distribution gate is OFF (reason: %s); threshold %.3g m² is only recorded",
                self._settings.gate_off_reason,
                m.ood.threshold,
            )

    @property
    def settings(self) -> PlannerSettings:
        return self._settings

    @property
    def stack(self) -> ModelStack:
        return self._stack

    @property
    def rollouts(self) -> int:
        """N (resolved against the manifest)."""
        return self._n

    @property
    def horizon(self) -> int:
        """T (resolved against the manifest)."""
        return self._t

    def _cloud(self, cloud_task: npt.ArrayLike) -> F32:
        p = self._stack.manifest.points
        try:
            a = np.asarray(cloud_task)
        except Exception as e:  # e.g. ragged nested sequences
            raise InvalidPlannerInput("cloud_task", f"not an array ({e})", f"shape ({p}, 3) float") from e
        if a.dtype.kind not in "fiu":
            raise InvalidPlannerInput("cloud_task", f"dtype {a.dtype}", f"a real dtype, shape ({p}, 3)")
        if a.shape != (p, 3):
            raise InvalidPlannerInput("cloud_task", f"shape {a.shape}", f"shape ({p}, 3) [m], task frame")
        with np.errstate(over="ignore"):
            a32 = np.ascontiguousarray(a, dtype=np.float32)  # checked as the networks get it: 1e39 is inf here
        bad = ~np.isfinite(a32)
        if bad.any():
            rows = np.flatnonzero(bad.any(axis=1))
            raise InvalidPlannerInput(
                "cloud_task",
                f"{int(bad.sum())} NaN/inf value(s) (as float32) in {rows.size} point(s), first at row "
                f"{int(rows[0])}",
                "finite coordinates within float32 range [m]",
            )
        return a32

    def resolve_seed(self, seed: int | None) -> int:
        """The seed :meth:`plan` will use for ``seed`` (None under ``seed_policy`` 'entropy': a fresh one).

        Raises:
            InvalidPlannerInput: not an int within [0, 2**64 - 1], or None under seed_policy 'required'.
        """
        if seed is None:
            if self._settings.seed_policy is SeedPolicy.ENTROPY:
                return secrets.randbits(64)
            raise InvalidPlannerInput("seed", "None", "an int within [0, 2**64 - 1] (seed_policy is 'required')")
        if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
            raise InvalidPlannerInput("seed", f"{seed!r} ({type(seed).__name__})", "an int within [0, 2**64 - 1]")
        s = int(seed)
        if not 0 <= s <= SEED_MAX:
            raise InvalidPlannerInput("seed", str(s), "an int within [0, 2**64 - 1]")
        return s

    def plan(self, cloud_task: npt.ArrayLike, seed: int | None = None) -> PlanResult:
        """Plan on one cloud.

        Args:
            cloud_task: the perceived cloud, shape (points, 3) [m], task frame (``PerceivedCloud.points``).
            seed: the noise seed (see :class:`~runtime.planner.settings.SeedPolicy`).
        Returns:
            the :class:`PlanResult` (status PLANNED, NO_CONVERGENCE or OOD_REFUSED).
        Raises:
            InvalidPlannerInput: bad cloud (shape, dtype, NaN/inf) or seed.
            PlannerModelError: a network failed or returned a non-finite value.
        """
        t0 = time.perf_counter()
        cloud = self._cloud(cloud_task)
        s = self.resolve_seed(seed)
        m = self._stack.manifest
        try:
            latent = self._stack.encode(cloud[None])
        except ModelError as e:
            raise PlannerModelError("encode", f"encoder failed: {e}") from e
        t1 = time.perf_counter()
        gate = evaluate_gate(self._stack, cloud, latent, self._settings.gate)
        t2 = time.perf_counter()
        eps = draw_noise(s, self._n, self._t)
        steps = sample_rollouts(self._fast, latent, self._start, m.action_box, m.noise, eps, self._executor)
        positions = np.ascontiguousarray(steps.transpose(1, 0, 2))  # (N, T + 1, 3), rollout-major
        t3 = time.perf_counter()
        scores = score_rollouts(self._fast, latent, steps, m.return_normalisation, self._executor)
        chosen = choose_rollout(scores.returns)
        conv = find_convergence(positions[chosen], self._settings.convergence)
        t4 = time.perf_counter()
        if gate.refuses:
            status = PlanStatus.OOD_REFUSED
            _log.warning(
                "plan refused: cloud out of distribution (score %.3g m² > threshold %.3g m²)",
                gate.score,
                gate.threshold,
            )
        else:
            if not gate.accepted:
                _log.warning(
                    "gate OFF (%s): cloud scored %.3g m² > threshold %.3g m², planning anyway",
                    self._settings.gate_off_reason,
                    gate.score,
                    gate.threshold,
                )
            status = PlanStatus.PLANNED if conv.converged else PlanStatus.NO_CONVERGENCE
        waypoints = None
        if status is PlanStatus.PLANNED and conv.index is not None:
            waypoints = _readonly(positions[chosen, : conv.index + 1].astype(np.float64))
        t5 = time.perf_counter()
        return PlanResult(
            status=status,
            rollouts=_readonly(positions),
            step_rewards=_readonly(scores.step_rewards),
            returns=_readonly(scores.returns),
            chosen_index=chosen,
            chosen_trajectory=_readonly(positions[chosen].copy()),
            convergence=conv,
            gate=gate,
            seed=s,
            model_hashes=self._hashes,
            timings=PlanTimings(encode=t1 - t0, gate=t2 - t1, rollouts=t3 - t2, reward=t4 - t3, total=t5 - t0),
            settings=self._settings,
            waypoints=waypoints,
        )
