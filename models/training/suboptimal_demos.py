"""Suboptimal demonstrations, the ground-truth reward ranking them, the ranked pairs (paper §IV, FACTS §1).

The suboptimal planner (the paper: "sample how many attachment points to reach; at each step sample which
attachment point to head for, or a random workspace point; execute with IK"). The mock tissue has ONE
attachment point b, so what is sampled per trajectory is how often and how strongly it heads for b:

- ``p_attach`` ~ U(0, 1): the probability that a (re)drawn target is b rather than a uniform point of the
  workspace box;
- ``hold`` ~ U{1, …, 6}: the target is redrawn every ``hold`` steps;
- ``aim_noise`` ~ U(0, ``aim_noise_max`` = 2 cm): the point it takes for b is b + N(0, aim_noise²) in x, y
  (an imprecise aim). Without it nearly every pair is decided by "near the attachment rectangle or not",
  and T-REX learned a scene-independent bump at the rectangle's centre (held-out pair accuracy 0.95 but
  its peak 14.8 mm from b, the same as a constant guess): the imprecise aim makes pairs that only the
  scene's actual b can rank;
- ``max_step`` ~ U(``step_range``) [m]: per step the tip moves towards its target by at most this much (the
  IK execution of a Cartesian step; the executor's tool-speed limit makes big jumps unrealistic);
- each step adds Gaussian jitter ``jitter`` [m] per axis; positions are clipped into the box shrunk by
  ``BOX_MARGIN`` (strictly inside: the sigmoid squashing never reaches the faces, and BC needs finite logits).

Every trajectory has the fixed start s = (0, −0.3, 0.05) (outside the box: y > −0.35, as in the paper) and
the fixed length ``horizon`` (30 steps → 31 positions). The expert (BC perfect) is the same planner with
``p_attach = 1`` and the largest step.

Ground truth: R(eef, b) = 1 / (‖eef − b‖² + ε), ε = 1e-5 (cutting task), the return is the sum over the
31 positions. Pairs (i, j) are drawn with replacement, both from the same scene, label 1 when j's return is
higher (T-REX's preference).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from models.errors import ModelError

__all__ = [
    "GT_EPSILON",
    "BOX_MARGIN",
    "SuboptimalPlanner",
    "DemoSet",
    "gt_reward",
    "gt_return",
    "make_demos",
    "sample_pairs",
]

GT_EPSILON = 1e-5
"""ε of the cutting task's ground-truth reward [m²]."""
BOX_MARGIN = 1e-4
"""Demonstrated positions stay this far inside the box faces [m]."""

F64 = npt.NDArray[np.float64]


def gt_reward(eef: npt.ArrayLike, attachment: npt.ArrayLike, eps: float = GT_EPSILON) -> F64:
    """Ground-truth reward 1/(‖eef − b‖² + ε) of positions eef (..., 3) [m] for b (..., 3) [m] → (...)."""
    e = np.asarray(eef, dtype=np.float64)
    b = np.asarray(attachment, dtype=np.float64)
    d2 = ((e - b) ** 2).sum(-1)
    out: F64 = 1.0 / (d2 + eps)
    return out


def gt_return(traj: npt.ArrayLike, attachment: npt.ArrayLike, eps: float = GT_EPSILON) -> F64:
    """Ground-truth return Σ_t R of trajectories (..., T+1, 3) [m] with b (..., 3) [m] → (...)."""
    b = np.asarray(attachment, dtype=np.float64)
    out: F64 = gt_reward(traj, b[..., None, :], eps).sum(-1)
    return out


@dataclass(frozen=True)
class SuboptimalPlanner:
    """The suboptimal demonstrator (see the module docstring). Lengths in m, box (min, max) shape (3,)."""

    box_min: tuple[float, float, float]
    box_max: tuple[float, float, float]
    start: tuple[float, float, float]
    horizon: int = 30
    step_range: tuple[float, float] = (0.008, 0.04)
    max_hold: int = 6
    jitter: float = 0.0015
    aim_noise_max: float = 0.02

    def __post_init__(self) -> None:
        if self.horizon < 1:
            raise ModelError(f"horizon must be >= 1, got {self.horizon}")
        if not 0.0 < self.step_range[0] <= self.step_range[1]:
            raise ModelError(f"step_range must be 0 < lo <= hi [m], got {self.step_range}")
        if not 0.0 <= self.aim_noise_max <= 0.1:
            raise ModelError(f"aim_noise_max must lie in [0, 0.1] m, got {self.aim_noise_max}")
        if self.max_hold < 1 or self.jitter < 0.0:
            raise ModelError(f"need max_hold >= 1 and jitter >= 0 m, got {self.max_hold}, {self.jitter}")
        if not all(lo < hi for lo, hi in zip(self.box_min, self.box_max, strict=True)):
            raise ModelError(f"box_min {self.box_min} must be < box_max {self.box_max}")

    def _lo_hi(self) -> tuple[F64, F64]:
        return np.asarray(self.box_min) + BOX_MARGIN, np.asarray(self.box_max) - BOX_MARGIN

    def trajectory(
        self,
        attachment: npt.ArrayLike,
        rng: np.random.Generator,
        p_attach: float | None = None,
        max_step: float | None = None,
        hold: int | None = None,
        aim_noise: float | None = None,
    ) -> F64:
        """One trajectory (horizon + 1, 3) [m] towards b = ``attachment`` (3,); unset knobs are sampled."""
        lo, hi = self._lo_hi()
        sigma = rng.uniform(0.0, self.aim_noise_max) if aim_noise is None else float(aim_noise)
        aim = np.asarray(attachment, dtype=np.float64).copy()
        aim[:2] += sigma * rng.standard_normal(2)
        b = np.clip(aim, lo, hi)
        q = rng.uniform(0.0, 1.0) if p_attach is None else float(p_attach)
        step = rng.uniform(*self.step_range) if max_step is None else float(max_step)
        k = int(rng.integers(1, self.max_hold + 1)) if hold is None else int(hold)
        out = np.empty((self.horizon + 1, 3))
        out[0] = self.start
        p = out[0].copy()
        target = b
        for t in range(self.horizon):
            if t % k == 0:
                target = b if rng.random() < q else rng.uniform(lo, hi)
            d = target - p
            n = float(np.linalg.norm(d))
            if n > step:
                d *= step / n
            p = np.clip(p + d + self.jitter * rng.standard_normal(3), lo, hi)
            out[t + 1] = p
        return out

    def expert(self, attachment: npt.ArrayLike, rng: np.random.Generator) -> F64:
        """An expert trajectory (BC perfect): always heads for b at the largest step."""
        return self.trajectory(
            attachment, rng, p_attach=1.0, max_step=self.step_range[1], hold=1, aim_noise=0.0
        )


@dataclass(frozen=True, eq=False)
class DemoSet:
    """Demonstrations of K scenes.

    Attributes:
        trajectories: shape (K, C, T+1, 3) [m], task frame.
        returns: ground-truth returns, shape (K, C).
        attachments: b per scene, shape (K, 3) [m].
        scene_index: which cloud (row of the scene cloud set) each scene uses, shape (K,).
    """

    trajectories: F64
    returns: F64
    attachments: F64
    scene_index: npt.NDArray[np.int64]

    def __post_init__(self) -> None:
        k, c = self.trajectories.shape[:2]
        if self.returns.shape != (k, c) or self.attachments.shape != (k, 3) or self.scene_index.shape != (k,):
            raise ModelError(
                f"demo set shapes disagree: trajectories {self.trajectories.shape}, returns "
                f"{self.returns.shape}, attachments {self.attachments.shape}, "
                f"scene_index {self.scene_index.shape}"
            )


def make_demos(
    planner: SuboptimalPlanner,
    attachments: npt.ArrayLike,
    trajectories: int,
    rng: np.random.Generator,
    expert: bool = False,
) -> DemoSet:
    """``trajectories`` demonstrations per scene of attachments (K, 3) [m] (expert ones with ``expert``)."""
    b = np.asarray(attachments, dtype=np.float64)
    k = b.shape[0]
    traj = np.empty((k, trajectories, planner.horizon + 1, 3))
    for i in range(k):
        for j in range(trajectories):
            traj[i, j] = planner.expert(b[i], rng) if expert else planner.trajectory(b[i], rng)
    return DemoSet(traj, gt_return(traj, b[:, None, :]), b, np.arange(k, dtype=np.int64))


def sample_pairs(returns: npt.ArrayLike, n_pairs: int, rng: np.random.Generator) -> npt.NDArray[np.int64]:
    """``n_pairs`` ranked pairs with replacement within a scene: rows (scene, i, j, label), shape (M, 4).

    ``returns`` shape (K, C); i ≠ j drawn uniformly in the scene; label = 1 if return j > return i else 0.
    """
    r = np.asarray(returns, dtype=np.float64)
    k, c = r.shape
    if c < 2:
        raise ModelError(f"pairs need >= 2 trajectories per scene, got {c}")
    scene = rng.integers(0, k, n_pairs)
    i = rng.integers(0, c, n_pairs)
    j = (i + rng.integers(1, c, n_pairs)) % c  # uniform over the others
    label = (r[scene, j] > r[scene, i]).astype(np.int64)
    return np.stack([scene, i, j, label], axis=1).astype(np.int64)
