"""The out-of-distribution gate and the planner's behaviour on a hand-built stack (real export, onnxruntime):
the decoder always reconstructs a plane, so clouds on that plane are in distribution and a sphere, a random
cloud or a raised plane are not; the policy heads for a known point, so an accepted plan converges there."""

from __future__ import annotations

import logging
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from models.defaults import PAPER_ACTION_BOX
from models.export import StackNetworks
from models.ood import chamfer_distance
from models.stack import ModelStack
from runtime.planner import (
    ConvergenceSettings,
    GateMode,
    GateResult,
    InvalidPlannerInput,
    Planner,
    PlannerError,
    PlannerSettings,
    PlanStatus,
    evaluate_gate,
    plot_plan,
)
from tests.planner_stacks import (
    export,
    logit_of_position,
    plane_grid,
    set_constant_policy,
    set_plane_decoder,
)

TARGET = np.array([0.03, -0.42, 0.04])
THRESHOLD = 1.0e-4  # [m²]: ≈ 7 mm RMS nearest-neighbour error each way


def _plane_cloud(seed: int, z: float = 0.03) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-0.1, 0.1, 256), rng.uniform(-0.5, -0.4, 256), np.full(256, z)])


def _sphere_cloud(seed: int) -> np.ndarray:
    v = np.random.default_rng(seed).standard_normal((256, 3))
    return np.array([0.0, -0.45, 0.06]) + 0.03 * v / np.linalg.norm(v, axis=1, keepdims=True)


def _random_cloud(seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform([-0.12, -0.57, 0.027], [0.12, -0.33, 0.15], (256, 3))


def _tilted_plane(seed: int) -> np.ndarray:
    c = _plane_cloud(seed)
    c[:, 2] = 0.03 + 0.8 * (c[:, 1] + 0.5)  # rises 8 cm over the 10 cm of y
    return c


OOD_CLOUDS = {
    "sphere": _sphere_cloud,
    "random": _random_cloud,
    "tilted": _tilted_plane,
    "raised": lambda s: _plane_cloud(s, z=0.06),
}


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> ModelStack:
    nets = StackNetworks.random(21)
    set_plane_decoder(nets, plane_grid())
    set_constant_policy(nets, logit_of_position(TARGET), 0.02)
    return export(nets, tmp_path_factory.mktemp("gate") / "stack", ood_threshold=THRESHOLD)


def _score(stack: ModelStack, cloud: np.ndarray) -> float:
    c = cloud.astype(np.float32)
    return evaluate_gate(stack, c, stack.encode(c[None])).score


@pytest.mark.parametrize("seed", range(5))
def test_gate_accepts_clouds_on_the_plane(stack: ModelStack, seed: int) -> None:
    c = _plane_cloud(seed).astype(np.float32)
    g = evaluate_gate(stack, c, stack.encode(c[None]))
    assert g.accepted and not g.refuses and g.threshold == THRESHOLD
    # the score is the Chamfer distance to the decoder's output, which is the plane grid
    assert g.score == pytest.approx(chamfer_distance(c, plane_grid()), rel=1e-4)
    assert g.score == pytest.approx(stack.reconstruction_error(c), rel=1e-6)


@pytest.mark.parametrize("kind", sorted(OOD_CLOUDS))
def test_gate_refuses_out_of_distribution_clouds(stack: ModelStack, kind: str) -> None:
    for seed in range(3):
        c = OOD_CLOUDS[kind](seed).astype(np.float32)
        g = evaluate_gate(stack, c, stack.encode(c[None]))
        assert not g.accepted and g.refuses and g.score > THRESHOLD and g.margin > 1.0


def test_planned_plan_converges_at_the_known_point(stack: ModelStack) -> None:
    planner = Planner(stack)
    for seed in range(3):
        r = planner.plan(_plane_cloud(seed), seed=seed)
        assert r.status is PlanStatus.PLANNED and r.gate.accepted
        k = r.truncation_index
        assert k is not None and 1 <= k < 30 and r.convergence.index == k
        assert r.waypoints is not None and r.waypoints.shape == (k + 1, 3)
        np.testing.assert_array_equal(r.waypoints, r.chosen_trajectory[: k + 1].astype(np.float64))
        np.testing.assert_array_equal(r.attachment, r.chosen_trajectory[k])
        assert np.linalg.norm(r.attachment - TARGET) < 0.003  # σ_raw 0.02 → ≈ 1 mm spread
        assert PAPER_ACTION_BOX.contains(r.waypoints[1:]).all()
        assert not r.waypoints.flags.writeable


def test_refused_plan_carries_no_waypoints(stack: ModelStack, caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="runtime.planner"):
        r = Planner(stack).plan(_sphere_cloud(0), seed=1)
    assert r.status is PlanStatus.OOD_REFUSED
    assert r.waypoints is None and r.attachment is None and r.truncation_index is None
    assert r.gate.score > r.gate.threshold == THRESHOLD
    assert r.convergence.converged  # the policy would have converged: the gate alone refused
    assert r.rollouts.shape == (200, 31, 3)  # kept for the log, never offered
    assert any("out of distribution" in m for m in caplog.messages)


def test_gate_off_is_explicit_and_logged(stack: ModelStack, caplog: pytest.LogCaptureFixture) -> None:
    settings = PlannerSettings(gate=GateMode.OFF, gate_off_reason="bench test of an uncalibrated stack")
    with caplog.at_level(logging.WARNING, logger="runtime.planner"):
        planner = Planner(stack, settings)
        assert any("gate is OFF" in m and "uncalibrated" in m for m in caplog.messages)
        caplog.clear()
        r = planner.plan(_sphere_cloud(0), seed=1)
    assert r.status is PlanStatus.PLANNED and r.gate.mode is GateMode.OFF
    assert not r.gate.accepted and not r.gate.refuses
    assert any("planning anyway" in m for m in caplog.messages)


def test_score_separates_in_from_out(stack: ModelStack) -> None:
    inside = max(_score(stack, _plane_cloud(s)) for s in range(5))
    outside = min(_score(stack, f(s)) for f in OOD_CLOUDS.values() for s in range(3))
    assert inside < THRESHOLD < outside


# ------------------------------------------------------------------------------------------------- the plot


@pytest.mark.parametrize("case", ["planned", "refused", "no_convergence"])
def test_plot_plan_writes_a_png(stack: ModelStack, tmp_path: Path, case: str) -> None:
    settings = PlannerSettings()
    cloud = _plane_cloud(0)
    if case == "refused":
        cloud = _sphere_cloud(0)
    if case == "no_convergence":
        settings = PlannerSettings(convergence=ConvergenceSettings(mean_threshold=1e-7, std_threshold=1e-8))
    r = Planner(stack, settings).plan(cloud, seed=2)
    assert (
        r.status
        is {
            "planned": PlanStatus.PLANNED,
            "refused": PlanStatus.OOD_REFUSED,
            "no_convergence": PlanStatus.NO_CONVERGENCE,
        }[case]
    )
    out = plot_plan(
        r, tmp_path / "sub" / f"{case}.png", truth=TARGET, box=(PAPER_ACTION_BOX.min, PAPER_ACTION_BOX.max)
    )
    img = mpimg.imread(out)
    assert img.shape[0] > 400 and img.shape[1] > 1500
    assert img[..., :3].std() > 0.05  # not a blank canvas


def test_plot_plan_refuses_bad_arguments(stack: ModelStack, tmp_path: Path) -> None:
    r = Planner(stack, PlannerSettings(rollouts=5)).plan(_plane_cloud(0), seed=0)
    with pytest.raises(InvalidPlannerInput, match="png"):
        plot_plan(r, tmp_path / "x.jpg")
    with pytest.raises(InvalidPlannerInput, match="shape"):
        plot_plan(r, tmp_path / "x.png", truth=np.zeros(2))


def test_gate_result_is_validated() -> None:
    with pytest.raises(PlannerError, match="cannot accept"):
        GateResult(score=3e-4, threshold=1e-4, accepted=True)
    with pytest.raises(PlannerError, match="cannot accept"):
        GateResult(score=float("nan"), threshold=1e-4, accepted=True)
    with pytest.raises(PlannerError, match="threshold"):
        GateResult(score=0.0, threshold=0.0, accepted=False)
    g = GateResult(score=float("nan"), threshold=1e-4, accepted=False)
    assert g.refuses
