"""The planner on a stack loaded with 2 intra-op threads: rollouts split into 2 concurrent blocks over
one-thread sessions (real onnxruntime, real threads): the same plan as one thread, bit-for-bit repeatable,
and a failing network in one block still fails the plan closed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from models.export import StackNetworks
from models.manifest import StackRole
from models.stack import ModelStack, load_stack
from runtime.planner import OrtFastPath, Planner, PlannerModelError, PlannerSettings
from runtime.planner.rollouts import row_blocks
from tests.planner_stacks import export, plane_grid, with_replaced_graph


@pytest.fixture(scope="module")
def stack_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export(StackNetworks.random(41), tmp_path_factory.mktemp("workers") / "stack").directory


def test_row_blocks_cover_in_order() -> None:
    assert row_blocks(200, 2) == [(0, 100), (100, 200)]
    assert row_blocks(7, 3) == [(0, 2), (2, 4), (4, 7)]
    assert row_blocks(3, 8) == [(0, 1), (1, 2), (2, 3)]
    assert row_blocks(5, 1) == [(0, 5)]


def test_two_threads_give_two_one_thread_workers(stack_dir: Path) -> None:
    stack = load_stack(stack_dir, intra_op_threads=2)
    fast = OrtFastPath(stack)
    assert fast.workers == 2
    for s in (fast._policy, fast._reward):
        assert s.get_session_options().intra_op_num_threads == 1
    assert fast._reward is not stack._sessions[StackRole.REWARD]  # rebuilt (and checked) with one thread
    assert OrtFastPath(load_stack(stack_dir)).workers == 1


def test_two_workers_plan_equals_one_thread_plan(stack_dir: Path) -> None:
    one = Planner(load_stack(stack_dir)).plan(plane_grid(), seed=9)
    two_planner = Planner(load_stack(stack_dir, intra_op_threads=2))
    two = two_planner.plan(plane_grid(), seed=9)
    again = two_planner.plan(plane_grid(), seed=9)
    for r in (two, again):
        np.testing.assert_allclose(r.rollouts, one.rollouts, rtol=0, atol=1e-6)
        np.testing.assert_allclose(r.step_rewards, one.step_rewards, rtol=1e-5, atol=1e-6)
    assert np.array_equal(two.rollouts, again.rollouts)  # bit for bit for a fixed thread count
    assert np.array_equal(two.returns, again.returns) and two.chosen_index == again.chosen_index
    # the blocks really differ from each other (no block copied the other's rows)
    assert not np.array_equal(two.rollouts[:100], two.rollouts[100:])
    odd = Planner(load_stack(stack_dir, intra_op_threads=2), PlannerSettings(rollouts=7, horizon=4))
    small = odd.plan(plane_grid(), seed=3)
    ref = Planner(load_stack(stack_dir), PlannerSettings(rollouts=7, horizon=4)).plan(plane_grid(), seed=3)
    np.testing.assert_allclose(small.rollouts, ref.rollouts, rtol=0, atol=1e-6)


def test_failing_policy_in_a_worker_fails_the_plan(stack_dir: Path, tmp_path: Path) -> None:
    nets = StackNetworks.random(41)
    with torch.no_grad():
        nets.policy.log_std[0] = float("nan")
    bad: ModelStack = with_replaced_graph(stack_dir, tmp_path / "bad", StackRole.POLICY, nets)
    planner = Planner(load_stack(bad.directory, intra_op_threads=2), PlannerSettings(rollouts=8))
    with pytest.raises(PlannerModelError, match="non-finite") as info:
        planner.plan(plane_grid(), seed=0)
    assert info.value.stage == "rollouts"


def test_run_here_and_there_runs_every_item_and_waits_before_raising() -> None:
    import threading
    import time
    from concurrent.futures import ThreadPoolExecutor

    from runtime.planner.rollouts import run_here_and_there

    seen: dict[int, str] = {}
    with ThreadPoolExecutor(max_workers=2) as ex:
        run_here_and_there(ex, lambda i: seen.__setitem__(i, threading.current_thread().name), [0, 1, 2])
        assert sorted(seen) == [0, 1, 2] and seen[0] == threading.current_thread().name
        done = threading.Event()

        def f(i: int) -> None:
            if i == 0:
                raise RuntimeError("inline block failed")
            time.sleep(0.2)
            done.set()

        with pytest.raises(RuntimeError, match="inline"):
            run_here_and_there(ex, f, [0, 1])
        assert done.is_set()  # the other block had finished before the error left (its arrays still alive)

        def g(i: int) -> None:
            if i == 1:
                raise ValueError("worker block failed")

        with pytest.raises(ValueError, match="worker"):
            run_here_and_there(ex, g, [0, 1])
