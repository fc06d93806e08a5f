"""The demonstration data of a run, rebuilt deterministically from :class:`DataParams` (training and eval).

Training scenes: ``DEMO_TRAIN_SEED_BASE + k`` (k < K); held-out scenes: ``DEMO_TEST_SEED_BASE + k``. Per
scene C suboptimal trajectories (:class:`SuboptimalPlanner`), ranked by the ground-truth return; M training
pairs within the training scenes, the test pairs within the held-out scenes; C expert trajectories per
training scene for BC perfect. All random draws come from ``numpy.random.default_rng([seed, stream])``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from models.training.config import DataParams
from models.training.suboptimal_demos import DemoSet, SuboptimalPlanner, make_demos, sample_pairs

__all__ = ["DemoData", "build_demos"]


@dataclass(frozen=True, eq=False)
class DemoData:
    """Training/held-out demos, their pairs (M, 4) rows (scene, i, j, label), and the expert demos."""

    planner: SuboptimalPlanner
    train: DemoSet
    test: DemoSet
    expert: DemoSet
    train_pairs: npt.NDArray[np.int64]
    test_pairs: npt.NDArray[np.int64]


def build_demos(
    params: DataParams,
    train_attachments: npt.ArrayLike,
    test_attachments: npt.ArrayLike,
    box_min: tuple[float, float, float],
    box_max: tuple[float, float, float],
    start: tuple[float, float, float],
) -> DemoData:
    """The run's demonstrations for scenes with attachments (K, 3) and (K_test, 3) [m]."""
    planner = SuboptimalPlanner(
        box_min=box_min,
        box_max=box_max,
        start=start,
        horizon=params.horizon,
        aim_noise_max=params.aim_noise_max,
    )

    def rng(stream: int) -> np.random.Generator:
        return np.random.default_rng([params.seed, stream])

    train = make_demos(planner, train_attachments, params.trajectories, rng(1))
    test = make_demos(planner, test_attachments, params.trajectories, rng(2))
    expert = make_demos(planner, train_attachments, params.trajectories, rng(3), expert=True)
    return DemoData(
        planner=planner,
        train=train,
        test=test,
        expert=expert,
        train_pairs=sample_pairs(train.returns, params.train_pairs, rng(4)),
        test_pairs=sample_pairs(test.returns, params.test_pairs, rng(5)),
    )
