"""Suboptimal demonstrations: fixed start and length, inside the box; the ground-truth reward ranks them;
pairs stay within a scene and their labels follow the returns; the demo set rebuilds bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from models.defaults import PAPER_ACTION_BOX, PAPER_START
from models.errors import ModelError
from models.training.config import DataParams
from models.training.demo_data import build_demos
from models.training.suboptimal_demos import (
    GT_EPSILON,
    SuboptimalPlanner,
    gt_return,
    gt_reward,
    make_demos,
    sample_pairs,
)

PLANNER = SuboptimalPlanner(box_min=PAPER_ACTION_BOX.min, box_max=PAPER_ACTION_BOX.max, start=PAPER_START)
LO, HI = np.asarray(PAPER_ACTION_BOX.min), np.asarray(PAPER_ACTION_BOX.max)


def _attachment(rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.uniform(-0.025, 0.025), rng.uniform(-0.4125, -0.3875), 0.030])


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1), st.one_of(st.none(), st.floats(0.0, 1.0)))
def test_trajectories_have_fixed_start_and_length_and_stay_in_the_box(
    seed: int, p_attach: float | None
) -> None:
    rng = np.random.default_rng(seed)
    traj = PLANNER.trajectory(_attachment(rng), rng, p_attach=p_attach)
    assert traj.shape == (31, 3)
    np.testing.assert_array_equal(traj[0], PAPER_START)
    assert np.all(traj[1:] > LO) and np.all(traj[1:] < HI)  # strictly inside: finite logits
    steps = np.linalg.norm(np.diff(traj[1:], axis=0), axis=1)
    # after the first step (the start lies outside the box, y > -0.35: step 1 is projected into it), each
    # step is at most the largest step plus the jitter (6 sigma): no teleporting
    assert np.all(steps <= PLANNER.step_range[1] + 6 * np.sqrt(3) * PLANNER.jitter)


def test_expert_reaches_and_stays_at_the_attachment() -> None:
    rng = np.random.default_rng(0)
    b = _attachment(rng)
    traj = PLANNER.expert(b, rng)
    assert np.linalg.norm(traj[-10:] - b, axis=1).max() < 0.005


def test_gt_reward_is_the_paper_formula_and_ranks_closer_trajectories_higher() -> None:
    b = np.array([0.01, -0.40, 0.03])
    assert gt_reward(b, b) == pytest.approx(1.0 / GT_EPSILON)
    assert gt_reward(b + [0.01, 0, 0], b) == pytest.approx(1.0 / (1e-4 + 1e-5))
    far = np.tile(b + [0.05, 0.0, 0.03], (31, 1))
    near = np.tile(b + [0.005, 0.0, 0.0], (31, 1))
    assert gt_return(near, b) > gt_return(far, b)
    assert gt_return(near, b) == pytest.approx(31 / (0.005**2 + GT_EPSILON))
    rng = np.random.default_rng(1)
    experts = np.stack([PLANNER.expert(b, rng) for _ in range(10)])
    randoms = np.stack([PLANNER.trajectory(b, rng, p_attach=0.0) for _ in range(10)])
    assert gt_return(experts, b).min() > gt_return(randoms, b).max()


def test_pairs_are_within_a_scene_and_labelled_by_return() -> None:
    rng = np.random.default_rng(2)
    b = np.stack([_attachment(rng) for _ in range(5)])
    demos = make_demos(PLANNER, b, 12, rng)
    np.testing.assert_allclose(demos.returns, gt_return(demos.trajectories, b[:, None, :]))
    pairs = sample_pairs(demos.returns, 3000, rng)
    s, i, j, y = pairs.T
    assert np.all(i != j) and np.all((s >= 0) & (s < 5))
    np.testing.assert_array_equal(y, (demos.returns[s, j] > demos.returns[s, i]).astype(np.int64))
    assert 0.4 < y.mean() < 0.6  # no side bias
    with pytest.raises(ModelError, match=">= 2"):
        sample_pairs(demos.returns[:, :1], 10, rng)


def test_demo_data_rebuilds_identically() -> None:
    p = DataParams(demo_scenes=3, demo_test_scenes=2, trajectories=4, train_pairs=50, test_pairs=20)
    rng = np.random.default_rng(3)
    tr, te = np.stack([_attachment(rng) for _ in range(3)]), np.stack([_attachment(rng) for _ in range(2)])
    a = build_demos(p, tr, te, PAPER_ACTION_BOX.min, PAPER_ACTION_BOX.max, PAPER_START)
    b = build_demos(p, tr, te, PAPER_ACTION_BOX.min, PAPER_ACTION_BOX.max, PAPER_START)
    np.testing.assert_array_equal(a.train.trajectories, b.train.trajectories)
    np.testing.assert_array_equal(a.test_pairs, b.test_pairs)
    assert a.expert.trajectories.shape == (3, 4, 31, 3)
