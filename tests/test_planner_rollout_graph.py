"""The load-time unrolled rollout graph (runtime.planner.rollout_graph): a valid ONNX graph, the same positions
as the per-step path (real exported stacks, real onnxruntime), the per-step checks kept (non-finite and shape),
graphs it must not unroll left to the per-step path, and a wrong unrolled graph refused at load."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import onnx.helper as oh
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from onnx import numpy_helper

from models.export import StackNetworks
from models.manifest import Box3, NoiseConvention, NoiseSpec, StackRole
from models.stack import ModelStack, load_stack
from runtime.planner import OrtFastPath, Planner, PlannerModelError, PlannerSettings, draw_noise
from runtime.planner import ort_fast_path as fast_module
from runtime.planner.errors import RewriteParityError
from runtime.planner.onnx_wire import TENSOR_DOUBLE, TENSOR_FLOAT, TENSOR_INT64, tensor_proto, value_info
from runtime.planner.ort_fast_path import check_rollout_outputs
from runtime.planner.rollout_graph import (
    MIN_OPSET,
    ROLLOUT_INPUTS,
    ROLLOUT_OUTPUTS,
    RolloutGraph,
    build_rollout_graph,
)
from runtime.planner.rollouts import RAW_CLIP, inner_f32_bounds, sample_rollouts
from tests.planner_stacks import export, plane_grid, set_log_std, with_noise, with_replaced_graph


@pytest.fixture(scope="module")
def stack_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export(StackNetworks.random(7), tmp_path_factory.mktemp("unroll") / "stack").directory


@pytest.fixture(scope="module")
def stack(stack_dir: Path) -> ModelStack:
    return load_stack(stack_dir)


def _graph(stack: ModelStack, horizon: int, box: Box3 | None = None) -> RolloutGraph:
    m = stack.manifest
    b = m.action_box if box is None else box
    return build_rollout_graph(stack.model_bytes(StackRole.POLICY), horizon, b, m.noise, RAW_CLIP, inner_f32_bounds(b))


def _positions(fast: OrtFastPath, stack: ModelStack, seed: int, n: int, t: int, scale: float = 1.0) -> np.ndarray:
    m = stack.manifest
    latent = stack.encode(plane_grid()[None].astype(np.float32))
    eps = scale * draw_noise(seed, n, t)
    return sample_rollouts(fast, latent, m.start, m.action_box, m.noise, eps)


def test_the_unrolled_graph_is_a_valid_onnx_model(stack: ModelStack) -> None:
    g = _graph(stack, 5)
    assert g.model is not None and g.skipped == ""
    model = onnx.load_from_string(g.model)
    onnx.checker.check_model(model, full_check=True)  # types and shapes infer through all 5 steps
    assert [i.name for i in model.graph.input] == list(ROLLOUT_INPUTS)
    assert [o.name for o in model.graph.output] == list(ROLLOUT_OUTPUTS)
    policy = onnx.load_from_string(stack.model_bytes(StackRole.POLICY))
    # the weights are shared by the 5 steps, not copied
    assert {i.name for i in policy.graph.initializer} <= {i.name for i in model.graph.initializer}
    names = [i.name for i in model.graph.initializer]
    assert all(names.count(i.name) == 1 for i in policy.graph.initializer)
    weights = sum(i.ByteSize() for i in policy.graph.initializer)
    assert sum(i.ByteSize() for i in model.graph.initializer) < 1.1 * weights  # not 5 copies
    inferred = onnx.shape_inference.infer_shapes(model, strict_mode=True)
    dims = [d.dim_value or d.dim_param for d in inferred.graph.output[0].type.tensor_type.shape.dim]
    assert dims == [5, "n", 3]


@pytest.mark.parametrize(("threads", "n", "t"), [(1, 200, 30), (2, 200, 30), (1, 7, 4), (2, 9, 3)])
def test_unrolled_positions_equal_the_per_step_path(stack_dir: Path, threads: int, n: int, t: int) -> None:
    stack = load_stack(stack_dir, intra_op_threads=threads)
    unrolled = OrtFastPath(stack, horizon=t)
    stepwise = OrtFastPath(stack, horizon=t, unroll=False)
    assert unrolled.unrolled and unrolled.unroll_skipped == ""
    assert not stepwise.unrolled and stepwise.unroll_skipped
    for seed in (0, 1):
        a = _positions(unrolled, stack, seed, n, t)
        b = _positions(stepwise, stack, seed, n, t)
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-6)
        assert np.isfinite(a).all() and not np.array_equal(a[1], a[-1])  # the rollouts really moved


@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([0.0, 0.3, 1.0, 5.0, 60.0]),
    n=st.integers(1, 40),
)
def test_unrolled_matches_per_step_for_random_noise(stack: ModelStack, seed: int, scale: float, n: int) -> None:
    """Any noise scale (0: the mean path; 60: every step saturated onto the box's faces) and any row count."""
    unrolled = OrtFastPath(stack, horizon=6)
    stepwise = OrtFastPath(stack, horizon=6, unroll=False)
    a = _positions(unrolled, stack, seed, n, 6, scale)
    b = _positions(stepwise, stack, seed, n, 6, scale)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-6)
    lo, hi = (np.asarray(x, dtype=np.float64) for x in (stack.manifest.action_box.min, stack.manifest.action_box.max))
    assert (a[1:] >= lo).all() and (a[1:] <= hi).all()


def test_std_squared_convention_unrolled(tmp_path: Path) -> None:
    nets = StackNetworks.random(7)
    set_log_std(nets, 0.3)  # exp(log σ) ≠ exp(2 log σ)
    plain = export(nets, tmp_path / "plain")
    sq = with_noise(plain.directory, tmp_path / "sq", NoiseConvention.STD_SQUARED)
    a = _positions(OrtFastPath(sq, horizon=8), sq, 3, 50, 8)
    b = _positions(OrtFastPath(sq, horizon=8, unroll=False), sq, 3, 50, 8)
    c = _positions(OrtFastPath(plain, horizon=8), plain, 3, 50, 8)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-6)
    assert np.abs(a - c).max() > 1e-4  # the convention reaches the graph (σ differs)


def test_a_policy_the_per_step_path_refuses_is_not_unrolled(stack_dir: Path, tmp_path: Path) -> None:
    """An inf log_std: both paths refuse every probe, so nothing could check the graph — it is not used, and
    the plan is refused by the per-step path (before: a graph accepted without one comparison)."""
    nets = StackNetworks.random(7)
    with torch.no_grad():
        nets.policy.log_std[1] = float("inf")
    bad = with_replaced_graph(stack_dir, tmp_path / "bad", StackRole.POLICY, nets)
    fast = OrtFastPath(bad, horizon=5)
    assert not fast.unrolled and "refuses probe batch 0" in fast.unroll_skipped
    with pytest.raises(PlannerModelError, match=r"non-finite mean or log_std") as info:
        _positions(fast, bad, 0, 10, 5)
    assert info.value.stage == "rollouts"


def test_a_nan_latent_is_refused_not_squashed(stack: ModelStack) -> None:
    fast = OrtFastPath(stack, horizon=4)
    latent = stack.encode(plane_grid()[None].astype(np.float32)).copy()
    latent[0, 3] = np.nan
    s = np.asarray(stack.manifest.start, dtype=np.float32).reshape(1, 3)
    with pytest.raises(PlannerModelError, match="non-finite mean or log_std at step 0"):
        fast.rollouts(latent, s, draw_noise(0, 5, 4))


def test_wrong_horizon_noise_is_refused_and_sample_rollouts_steps_instead(stack: ModelStack) -> None:
    fast = OrtFastPath(stack, horizon=4)
    s = np.asarray(stack.manifest.start, dtype=np.float32).reshape(1, 3)
    latent = stack.encode(plane_grid()[None].astype(np.float32))
    with pytest.raises(PlannerModelError, match=r"expected \(4, n, 3\)"):
        fast.rollouts(latent, s, draw_noise(0, 5, 6))
    a = _positions(fast, stack, 2, 5, 6)  # T = 6 ≠ 4: the per-step path
    b = _positions(OrtFastPath(stack, horizon=6), stack, 2, 5, 6)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-6)


def test_another_box_or_noise_than_the_graphs_steps_instead(stack: ModelStack) -> None:
    """The graph has the manifest's box and noise convention baked in: a caller asking for others must get
    them, through the per-step path, not the graph's silently."""
    fast = OrtFastPath(stack, horizon=5)
    m = stack.manifest
    narrow = Box3(min=m.action_box.min, max=(m.action_box.max[0] - 0.05, *m.action_box.max[1:]))
    squared = NoiseSpec(convention=NoiseConvention.STD_SQUARED)
    assert fast.unrolls(m.action_box, m.noise, 5)
    assert not fast.unrolls(narrow, m.noise, 5) and not fast.unrolls(m.action_box, squared, 5)
    assert not fast.unrolls(m.action_box, m.noise, 6)
    latent = stack.encode(plane_grid()[None].astype(np.float32))
    eps = draw_noise(1, 30, 5)
    got = sample_rollouts(fast, latent, m.start, narrow, m.noise, eps)
    ref = sample_rollouts(OrtFastPath(stack, horizon=5, unroll=False), latent, m.start, narrow, m.noise, eps)
    np.testing.assert_array_equal(got, ref)
    assert (got[1:, :, 0] <= narrow.max[0] + 1e-7).all()


def test_planner_builds_the_graph_for_its_own_horizon(stack: ModelStack) -> None:
    planner = Planner(stack, PlannerSettings(rollouts=12, horizon=5))
    assert planner._fast.horizon == 5 and planner._fast.unrolled
    r = planner.plan(plane_grid(), seed=4)
    ref = Planner(stack, PlannerSettings(rollouts=12, horizon=5))
    ref._fast = OrtFastPath(stack, horizon=5, unroll=False)
    np.testing.assert_allclose(r.rollouts, ref.plan(plane_grid(), seed=4).rollouts, rtol=0, atol=1e-6)
    assert Planner(stack)._fast.horizon == stack.manifest.horizon


def test_an_unrolled_graph_that_deviates_is_refused(stack: ModelStack, monkeypatch: pytest.MonkeyPatch) -> None:
    real = fast_module.build_rollout_graph

    def shifted(policy: bytes, horizon: int, box: Box3, *rest: object) -> RolloutGraph:
        wide = Box3(min=box.min, max=(box.max[0] + 0.01, box.max[1], box.max[2]))  # a 1 cm wider box
        return real(policy, horizon, wide, *rest)  # type: ignore[arg-type]

    monkeypatch.setattr(fast_module, "build_rollout_graph", shifted)
    with pytest.raises(RewriteParityError, match="unrolled") as info:
        OrtFastPath(stack, horizon=4)
    assert info.value.output == "positions" and info.value.deviation > 1e-5


def test_horizon_validated(stack: ModelStack) -> None:
    for bad in (0, -1, 2.5, True):
        with pytest.raises(PlannerModelError, match="horizon"):
            OrtFastPath(stack, horizon=bad)  # type: ignore[arg-type]


# ------------------------------------------------------------------ graphs left to the per-step path


def _tiny_policy(
    opset: int = 17,
    extra_node: onnx.NodeProto | None = None,
    out_name: str = "mean",
    names: str = "lat",
    reversed_nodes: bool = False,
    flat_mean: bool = False,
) -> bytes:
    """A hand-made policy: mean = eef + latent[:, :3]·0 (shapes (n, 3)), log_std an initializer; its two
    intermediate tensors are named ``names`` and ``names + "0"``. ``flat_mean``: mean (n,) = Σ over eef's
    axis 1 and log_std (3, 3) — wrong shapes whose dims, listed flat, equal a right policy's for n = 3."""
    mean_nodes = [oh.make_node("Add", ["eef", names + "0"], [out_name])]
    if flat_mean:
        mean_nodes = [
            oh.make_node("Add", ["eef", names + "0"], ["wide"]),
            oh.make_node("ReduceSum", ["wide", "ax1"], [out_name], keepdims=0),
        ]
    nodes = [
        oh.make_node("Slice", ["latent", "s0", "s3", "ax1"], [names]),
        oh.make_node("Mul", [names, "zero"], [names + "0"]),
        *mean_nodes,
        oh.make_node("Identity", ["ls"], ["log_std"]),
    ]
    if reversed_nodes:
        nodes.reverse()  # onnxruntime sorts them; a copy renamed in file order would not
    if extra_node is not None:
        nodes.append(extra_node)
    ls = np.full((3, 3) if flat_mean else 3, -2.0, np.float32)
    inits = [
        numpy_helper.from_array(np.array([0], np.int64), "s0"),
        numpy_helper.from_array(np.array([3], np.int64), "s3"),
        numpy_helper.from_array(np.array([1], np.int64), "ax1"),
        numpy_helper.from_array(np.float32(0.0), "zero"),
        numpy_helper.from_array(ls, "ls"),
    ]
    graph = oh.make_graph(
        nodes,
        "tiny",
        [
            oh.make_tensor_value_info("latent", onnx.TensorProto.FLOAT, [1, 8]),
            oh.make_tensor_value_info("eef", onnx.TensorProto.FLOAT, ["n", 3]),
        ],
        [
            oh.make_tensor_value_info(out_name, onnx.TensorProto.FLOAT, ["n"] if flat_mean else ["n", 3]),
            oh.make_tensor_value_info("log_std", onnx.TensorProto.FLOAT, [3, 3] if flat_mean else [3]),
        ],
        initializer=inits,
    )
    return oh.make_model(graph, opset_imports=[oh.make_opsetid("", opset)]).SerializeToString()


def _build(policy: bytes, stack: ModelStack, horizon: int = 3) -> RolloutGraph:
    m = stack.manifest
    return build_rollout_graph(policy, horizon, m.action_box, m.noise, RAW_CLIP, inner_f32_bounds(m.action_box))


@pytest.mark.parametrize("names", ["lat", "e", "p", "neg_raw"])  # the last three: the squash's own names
def test_a_tiny_hand_made_policy_unrolls_and_runs(stack: ModelStack, names: str) -> None:
    import onnxruntime as ort

    g = _build(_tiny_policy(names=names), stack)
    assert g.model is not None
    sess = ort.InferenceSession(g.model, providers=["CPUExecutionProvider"])
    eps = np.zeros((3, 4, 3))
    s = np.asarray(stack.manifest.start, dtype=np.float32).reshape(1, 3)
    pos, finite, shapes = sess.run(
        list(ROLLOUT_OUTPUTS), {"latent": np.ones((1, 8), np.float32), "start": s, "eps": eps}
    )
    box = stack.manifest.action_box
    expect = np.asarray(box.squash(s.astype(np.float64)[0]), dtype=np.float32)  # mean = position: one squash
    np.testing.assert_allclose(pos[0], np.broadcast_to(expect, (4, 3)), atol=1e-6)
    assert finite.tolist() == [0.0, 0.0, 0.0]
    assert shapes.tolist() == [2, 1, 3, 1, 3] + [2, 4, 3, 1, 3] * 2
    check_rollout_outputs("tiny.onnx", 3, 4, pos, finite, shapes)  # passes


def test_wrong_shapes_are_refused_even_when_their_dims_line_up() -> None:
    """mean (n,) and log_std (3, 3) with n = 3 list the same dims as mean (3, 3), log_std (3,): the ranks
    tell them apart (before: the flat dims were compared, and this policy's mixed-up rows were accepted)."""
    import onnxruntime as ort

    from models.defaults import PAPER_ACTION_BOX, PAPER_START
    from models.manifest import NoiseSpec as Noise

    box = PAPER_ACTION_BOX
    g = build_rollout_graph(_tiny_policy(flat_mean=True), 3, box, Noise(), RAW_CLIP, inner_f32_bounds(box))
    assert g.model is not None
    sess = ort.InferenceSession(g.model, providers=["CPUExecutionProvider"])
    s = np.asarray(PAPER_START, dtype=np.float32).reshape(1, 3)
    outs = sess.run(
        list(ROLLOUT_OUTPUTS), {"latent": np.ones((1, 8), np.float32), "start": s, "eps": np.zeros((3, 3, 3))}
    )
    assert outs[0].shape == (3, 3, 3)  # the graph runs: only the shape check can catch it
    with pytest.raises(PlannerModelError, match=r"returned mean \(1,\), log_std \(3, 3\) at step 0"):
        check_rollout_outputs("flat.onnx", 3, 3, *outs)


def test_nodes_out_of_order_are_left_to_the_per_step_path(stack: ModelStack) -> None:
    import onnxruntime as ort

    policy = _tiny_policy(reversed_nodes=True)
    ort.InferenceSession(policy, providers=["CPUExecutionProvider"])  # onnxruntime itself accepts it
    g = _build(policy, stack)
    assert g.model is None and "topological order" in g.skipped


def test_low_opset_is_left_to_the_per_step_path(stack: ModelStack) -> None:
    g = _build(_tiny_policy(opset=MIN_OPSET - 1), stack)
    assert g.model is None and "opset 12 < 13" in g.skipped


def test_subgraph_attribute_is_left_to_the_per_step_path(stack: ModelStack) -> None:
    branch = oh.make_graph(
        [oh.make_node("Identity", ["zero"], ["b_out"])], "b", [], [oh.make_tensor_value_info("b_out", 1, [])]
    )
    cond = oh.make_node("If", ["cond"], ["unused"], then_branch=branch, else_branch=branch)
    g = _build(_tiny_policy(extra_node=cond), stack)
    assert g.model is None and "subgraph" in g.skipped


def test_other_io_names_are_left_to_the_per_step_path(stack: ModelStack) -> None:
    g = _build(_tiny_policy(out_name="action"), stack)
    assert g.model is None and "expected ('latent', 'eef'), ('mean', 'log_std')" in g.skipped


def test_name_clash_is_left_to_the_per_step_path(stack: ModelStack) -> None:
    clash = oh.make_node("Identity", ["eef"], ["positions"])
    g = _build(_tiny_policy(extra_node=clash), stack)
    assert g.model is None and "positions" in g.skipped


def test_rollout_graph_result_is_consistent() -> None:
    with pytest.raises(PlannerModelError):
        RolloutGraph(None, 3)  # no bytes and no reason
    with pytest.raises(PlannerModelError):
        RolloutGraph(b"x", 3, "why")
    with pytest.raises(PlannerModelError):
        RolloutGraph(b"x", 0)


# ----------------------------------------------------------------------------------- wire helpers


@settings(max_examples=100)
@given(
    dtype=st.sampled_from([np.float32, np.float64, np.int64]),
    shape=st.lists(st.integers(0, 4), max_size=3),
    seed=st.integers(0, 2**32 - 1),
)
def test_tensor_proto_round_trips_through_onnx(dtype: type, shape: list[int], seed: int) -> None:
    rng = np.random.default_rng(seed)
    value = (rng.standard_normal(shape) * 1e3).astype(dtype)
    t = onnx.TensorProto()
    t.ParseFromString(b"".join(tensor_proto("w", value, dtype)))
    back = numpy_helper.to_array(t)
    assert t.name == "w" and back.dtype == value.dtype and back.shape == value.shape  # a scalar stays ()
    assert np.array_equal(back, value)


@settings(max_examples=100)
@given(
    elem=st.sampled_from([TENSOR_FLOAT, TENSOR_DOUBLE, TENSOR_INT64]),
    dims=st.lists(st.one_of(st.integers(0, 2**40), st.sampled_from(["n", "batch"])), max_size=4),
)
def test_value_info_round_trips_through_onnx(elem: int, dims: list[int | str]) -> None:
    v = onnx.ValueInfoProto()
    v.ParseFromString(b"".join(value_info("x", elem, dims)))
    got = [d.dim_param if d.HasField("dim_param") else d.dim_value for d in v.type.tensor_type.shape.dim]
    assert v.name == "x" and v.type.tensor_type.elem_type == elem and got == dims
