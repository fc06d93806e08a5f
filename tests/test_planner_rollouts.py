"""Planner rollouts on real exported stacks in onnxruntime: seeded determinism, the noise convention (std vs
the authors' std²), squashing into the box, the learned-return argmax against a brute-force per-rollout
recomputation, a policy that never settles, and bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from models.defaults import PAPER_ACTION_BOX, PAPER_RETURN_NORMALISATION, PAPER_START
from models.export import StackNetworks
from models.manifest import NoiseConvention, StackRole
from models.stack import ModelStack, load_stack
from runtime.errors import CauteryRuntimeError
from runtime.planner import (
    ConvergenceSettings,
    InvalidPlannerInput,
    Planner,
    PlannerModelError,
    PlannerSettings,
    PlanStatus,
    SeedPolicy,
    draw_noise,
)
from tests.planner_stacks import (
    HI,
    LO,
    export,
    logit_of_position,
    plane_grid,
    set_affine_policy,
    set_constant_policy,
    set_plane_decoder,
    with_noise,
    with_replaced_graph,
)

BOX_CENTRE = (LO + HI) / 2


def _cloud(seed: int = 0) -> np.ndarray:
    """A tissue-like cloud: 256 points on a gently curved sheet [m], task frame."""
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(-0.1, 0.1, 256), rng.uniform(-0.55, -0.35, 256)
    return np.column_stack([x, y, 0.03 + 0.2 * (x * x) + 0.001 * rng.standard_normal(256)])


@pytest.fixture(scope="module")
def random_stack(tmp_path_factory: pytest.TempPathFactory) -> ModelStack:
    return export(StackNetworks.random(11), tmp_path_factory.mktemp("random") / "stack")


@pytest.fixture(scope="module")
def zero_mean_stacks(tmp_path_factory: pytest.TempPathFactory) -> tuple[ModelStack, ModelStack]:
    """Same weights (action mean 0 = the box centre, σ = exp(log_std) = 0.5), two noise conventions."""
    nets = StackNetworks.random(12)
    set_constant_policy(nets, np.zeros(3), 0.5)
    root = tmp_path_factory.mktemp("zero_mean")
    std = export(nets, root / "std", noise=NoiseConvention.STD)
    return std, with_noise(root / "std", root / "std_squared", NoiseConvention.STD_SQUARED)


@pytest.fixture(scope="module")
def oscillating_stack(tmp_path_factory: pytest.TempPathFactory) -> ModelStack:
    """A policy that bangs from corner to opposite corner of the box every step (never settles)."""
    nets = StackNetworks.random(13)
    K = np.array([200.0, 400.0, 600.0])
    set_affine_policy(nets, np.diag(-K), K * BOX_CENTRE + np.array([3.0, 0.0, 2.0]), 1e-3)
    set_plane_decoder(nets, plane_grid())  # so the gate accepts the plane cloud
    return export(nets, tmp_path_factory.mktemp("osc") / "stack")


# ------------------------------------------------------------------------------------------- determinism


def test_same_seed_same_plan_bit_for_bit(random_stack: ModelStack) -> None:
    planner = Planner(random_stack)
    a, b = planner.plan(_cloud(), seed=7), planner.plan(_cloud(), seed=7)
    # a second planner on a freshly loaded stack (as replay does) reproduces it too
    c = Planner(load_stack(random_stack.directory)).plan(_cloud(), seed=7)
    for other in (b, c):
        assert np.array_equal(a.rollouts, other.rollouts)
        assert np.array_equal(a.step_rewards, other.step_rewards)
        assert np.array_equal(a.returns, other.returns)
        assert a.chosen_index == other.chosen_index and a.seed == other.seed == 7
        assert a.convergence.index == other.convergence.index
    assert dict(a.model_hashes) == random_stack.hashes


def test_different_seed_different_plan(random_stack: ModelStack) -> None:
    planner = Planner(random_stack)
    a, b = planner.plan(_cloud(), seed=1), planner.plan(_cloud(), seed=2)
    assert np.array_equal(a.rollouts[:, 0], b.rollouts[:, 0])  # same start
    assert not np.allclose(a.rollouts[:, 1:], b.rollouts[:, 1:])
    assert not np.array_equal(a.returns, b.returns)


def test_shapes_start_and_defaults_from_manifest(random_stack: ModelStack) -> None:
    r = Planner(random_stack).plan(_cloud(), seed=3)
    assert r.rollouts.shape == (200, 31, 3) and r.rollouts.dtype == np.float32
    assert r.step_rewards.shape == (200, 31) and r.returns.shape == (200,)
    np.testing.assert_array_equal(r.rollouts[:, 0], np.tile(np.float32(PAPER_START), (200, 1)))
    np.testing.assert_array_equal(r.chosen_trajectory, r.rollouts[r.chosen_index])
    assert not r.rollouts.flags.writeable and not r.returns.flags.writeable
    t = r.timings
    assert 0 < t.encode and 0 < t.rollouts and 0 < t.reward
    assert t.encode + t.gate + t.rollouts + t.reward <= t.total
    short = Planner(random_stack, PlannerSettings(rollouts=17, horizon=5)).plan(_cloud(), seed=3)
    assert short.rollouts.shape == (17, 6, 3)


def test_entropy_seed_is_recorded_and_replays(random_stack: ModelStack) -> None:
    planner = Planner(random_stack, PlannerSettings(seed_policy=SeedPolicy.ENTROPY, rollouts=20))
    a = planner.plan(_cloud())
    b = planner.plan(_cloud(), seed=a.seed)
    assert np.array_equal(a.rollouts, b.rollouts)
    assert planner.plan(_cloud()).seed != a.seed


# ------------------------------------------------------------------- brute force: rollouts, rewards, argmax


def test_rollouts_and_argmax_match_per_rollout_reference(random_stack: ModelStack) -> None:
    """Recompute every rollout step by step with separate single-row policy calls, then every return with a
    separate reward call per rollout, through the checked ModelStack API."""
    n, t_steps, seed = 40, 30, 5
    r = Planner(random_stack, PlannerSettings(rollouts=n)).plan(_cloud(1), seed=seed)
    latent = random_stack.encode(_cloud(1)[None].astype(np.float32))
    eps = np.random.Generator(np.random.PCG64(seed)).standard_normal((t_steps, n, 3))
    np.testing.assert_array_equal(draw_noise(seed, n, t_steps), eps)
    ref_pos = np.empty((n, t_steps + 1, 3))
    ref_ret = np.empty(n)
    for i in range(n):
        p = np.asarray(PAPER_START, dtype=np.float32)
        ref_pos[i, 0] = p
        for t in range(t_steps):
            out = random_stack.policy(latent, p[None])
            raw = out.mean[0] + np.exp(out.log_std.astype(np.float64)) * eps[t, i]
            p = PAPER_ACTION_BOX.squash(raw).astype(np.float32)
            ref_pos[i, t + 1] = p
        rew = random_stack.reward(latent, ref_pos[i].astype(np.float32))
        ref_ret[i] = PAPER_RETURN_NORMALISATION.apply(rew.sum(dtype=np.float64), t_steps + 1)
        np.testing.assert_allclose(r.step_rewards[i], rew, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(r.rollouts, ref_pos, atol=2e-6)
    np.testing.assert_allclose(r.returns, ref_ret, rtol=1e-7, atol=1e-3)
    best = int(np.argmax(ref_ret))
    assert r.chosen_index == int(np.argmax(r.returns))
    assert r.predicted_return == r.returns.max()
    gap = np.sort(ref_ret)[-1] - np.sort(ref_ret)[-2]
    if gap > 1e-2:  # no near-tie within the recomputation's float tolerance
        assert r.chosen_index == best


# ----------------------------------------------------------------------------------------- noise convention


def test_noise_convention_std_vs_std_squared(zero_mean_stacks: tuple[ModelStack, ModelStack]) -> None:
    """Mean action 0, exp(log_std) = 0.5: the raw samples' spread is 0.5 under ``std`` and 0.25 under the
    authors' ``std_squared`` quirk (measured on the planner's positions, un-squashed by the logit)."""
    std_stack, sq_stack = zero_mean_stacks
    graphs = ("encoder", "decoder", "reward", "policy")
    assert [std_stack.hashes[k] for k in graphs] == [sq_stack.hashes[k] for k in graphs]
    assert std_stack.hashes["manifest"] != sq_stack.hashes["manifest"]  # not the same stack
    spreads = {}
    for name, stack in (("std", std_stack), ("std_squared", sq_stack)):
        r = Planner(stack).plan(_cloud(), seed=21)
        raw = logit_of_position(r.rollouts[:, 1:].astype(np.float64))  # (N, T, 3)
        eps = draw_noise(21, 200, 30).transpose(1, 0, 2)
        spreads[name] = float(raw.std())
        # each raw sample is exactly σ·ε (to float32 position resolution)
        sigma = 0.5 if name == "std" else 0.25
        assert np.abs(raw - sigma * eps).max() < 1e-4
    assert spreads["std"] == pytest.approx(0.5, rel=0.02)
    assert spreads["std_squared"] == pytest.approx(0.25, rel=0.02)
    assert spreads["std"] / spreads["std_squared"] == pytest.approx(2.0, rel=0.01)


# ------------------------------------------------------------------------------- squashing, never settles


def test_squashing_keeps_every_position_in_the_box(oscillating_stack: ModelStack) -> None:
    r = Planner(oscillating_stack).plan(_cloud(), seed=0)
    p = r.rollouts[:, 1:].astype(np.float64)
    assert PAPER_ACTION_BOX.contains(
        p
    ).all()  # inclusive, no tolerance, float32 positions compared in float64
    at_edge = np.isclose(p, LO, atol=1e-4) | np.isclose(p, HI, atol=1e-4)
    assert at_edge.mean() > 0.9  # the saturated case is really exercised


@pytest.mark.parametrize(
    "settings",
    [
        PlannerSettings(horizon=12),  # paper thresholds
        PlannerSettings(convergence=ConvergenceSettings(mean_threshold=0.001, std_threshold=0.0002)),
    ],
    ids=["T12-paper-thresholds", "T30-strict-thresholds"],
)
def test_policy_that_never_settles_gives_no_convergence(
    oscillating_stack: ModelStack, settings: PlannerSettings
) -> None:
    r = Planner(oscillating_stack, settings).plan(plane_grid(), seed=4)
    assert r.gate.accepted
    assert r.status is PlanStatus.NO_CONVERGENCE
    assert r.waypoints is None and r.attachment is None and r.truncation_index is None
    assert r.convergence.index is None
    assert np.all(r.convergence.mean_deltas > settings.convergence.mean_threshold)
    # the chosen rollout really jumps across the box every step
    steps = np.linalg.norm(np.diff(r.chosen_trajectory[1:], axis=0), axis=1)
    assert steps.min() > 0.2


# ------------------------------------------------------------------------------------------------ bad input


@pytest.mark.parametrize(
    ("cloud", "match"),
    [
        (np.zeros((255, 3)), "shape"),
        (np.zeros((256, 2)), "shape"),
        (np.zeros((1, 256, 3)), "shape"),
        (np.full((256, 3), np.nan), "NaN"),
        (np.where(np.arange(768).reshape(256, 3) == 500, np.inf, 0.0), "row 166"),
        (np.zeros((256, 3), dtype=complex), "dtype"),
        (np.array([["a", "b", "c"]] * 256), "dtype"),
    ],
)
def test_bad_cloud_refused(random_stack: ModelStack, cloud: np.ndarray, match: str) -> None:
    with pytest.raises(InvalidPlannerInput, match=match) as info:
        Planner(random_stack, PlannerSettings(rollouts=4)).plan(cloud, seed=0)
    assert isinstance(info.value, CauteryRuntimeError)


@pytest.mark.parametrize("seed", [None, -1, 2**64, True, 1.5, "3"])
def test_bad_seed_refused(random_stack: ModelStack, seed: object) -> None:
    with pytest.raises(InvalidPlannerInput, match="seed"):
        Planner(random_stack, PlannerSettings(rollouts=4)).plan(_cloud(), seed=seed)  # type: ignore[arg-type]


def test_largest_seed_and_numpy_ints_accepted(random_stack: ModelStack, tmp_path: Path) -> None:
    planner = Planner(random_stack, PlannerSettings(rollouts=4, horizon=3))
    assert planner.plan(_cloud(), seed=2**64 - 1).seed == 2**64 - 1
    assert planner.plan(_cloud(), seed=np.uint64(9)).seed == 9


# ------------------------------------------------------------------------------------ misbehaving networks


def _nan_nets(role: StackRole) -> StackNetworks:
    nets = StackNetworks.random(11)
    with torch.no_grad():
        if role is StackRole.ENCODER:
            nets.encoder.conv5.bias[0] = float("nan")
        elif role is StackRole.POLICY:
            nets.policy.log_std[1] = float("nan")
        else:
            nets.reward.fc3.bias[0] = float("nan")
    return nets


@pytest.mark.parametrize(
    ("role", "stage"),
    [(StackRole.ENCODER, "encode"), (StackRole.POLICY, "rollouts"), (StackRole.REWARD, "reward")],
)
def test_network_returning_nan_fails_closed(
    random_stack: ModelStack, tmp_path: Path, role: StackRole, stage: str
) -> None:
    bad = with_replaced_graph(random_stack.directory, tmp_path / "bad", role, _nan_nets(role))
    assert bad.hashes[role.value] != random_stack.hashes[role.value]
    with pytest.raises(PlannerModelError, match="non-finite|NaN") as info:
        Planner(bad, PlannerSettings(rollouts=8)).plan(plane_grid(), seed=0)
    assert info.value.stage == stage


def test_a_cloud_beyond_float32_is_refused_as_input_not_blamed_on_the_model(random_stack: ModelStack) -> None:
    """1e39 is finite as float64 and inf as the float32 the networks get: a bad input, named as one."""
    cloud = _cloud().astype(np.float64)
    cloud[7, 2] = 1e39
    with pytest.raises(InvalidPlannerInput, match="float32") as info:
        Planner(random_stack, PlannerSettings(rollouts=4)).plan(cloud, seed=0)
    assert "row 7" in str(info.value)


def test_a_bad_seed_is_refused_before_perception(random_stack: ModelStack) -> None:
    """A frame that perception refuses (an empty depth image) with a bad seed: the seed is refused first, so
    that no decision — refused or not — ever carries an unusable seed."""
    from hardware.camera import CameraIntrinsics, DepthFrame
    from runtime.decision import DecisionPipeline, DecisionStatus

    intr = CameraIntrinsics(width=8, height=6, fx=10.0, fy=10.0, ppx=4.0, ppy=3.0)
    frame = DepthFrame(np.zeros((6, 8), np.uint16), 1e-4, intr, 0.0)
    pipe = DecisionPipeline(random_stack, np.eye(4), PlannerSettings(rollouts=4))
    assert pipe.decide(frame, seed=3).status is DecisionStatus.PERCEPTION_REFUSED
    with pytest.raises(InvalidPlannerInput, match="seed"):
        pipe.decide(frame, seed=-1)


def test_a_non_numeric_model_input_is_a_model_input_error(random_stack: ModelStack) -> None:
    from models.errors import ModelInputError

    with pytest.raises(ModelInputError, match="points must be numbers"):
        random_stack.encode("not a cloud")
    with pytest.raises(ModelInputError, match="points must be numbers"):
        random_stack.encode([[0.0, 0.0, 0.0], [0.0, 0.0]])
