"""The planner's load-time graph rewrite (Selu/Elu → vectorised elementwise nodes) on real exported stacks and
real onnxruntime sessions: parity with the verified session on random inputs, NaN/inf behaviour, what is and
is not rewritten, refusal when a rewritten graph does not match (a broken rewrite, other weights, a file
changed on disk), and the protobuf wire codec it edits the bytes with."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from onnx import TensorProto, helper

import runtime.planner.activation_rewrite as activation_rewrite
from models.errors import StackVerificationError
from models.export import StackNetworks
from models.manifest import StackRole
from models.networks import ActorCritic
from models.stack import ModelStack, load_stack
from runtime.planner import OrtFastPath, Planner, PlannerModelError, PlannerSettings
from runtime.planner.activation_rewrite import SELU_ALPHA, SELU_GAMMA, rewrite_exp_activations
from runtime.planner.checked_session import PARITY_TOLERANCE, checked_session, parity_deviation
from runtime.planner.errors import RewriteParityError
from runtime.planner.onnx_wire import WireType, encode_varint, field_varint, parse_message
from runtime.planner.ort_fast_path import probe_batches
from tests.planner_stacks import export, plane_grid


def _nets(seed: int, activation: str = "selu") -> StackNetworks:
    nets = StackNetworks.random(seed)
    if activation == "selu":
        return nets
    policy = ActorCritic(latent=nets.policy.latent, activation=activation)
    return StackNetworks(nets.encoder, nets.decoder, nets.reward, policy)


@pytest.fixture(scope="module")
def selu_stack(tmp_path_factory: pytest.TempPathFactory) -> ModelStack:
    return export(_nets(31), tmp_path_factory.mktemp("selu") / "stack")


@pytest.fixture(scope="module")
def elu_stack(tmp_path_factory: pytest.TempPathFactory) -> ModelStack:
    return export(_nets(32, "elu"), tmp_path_factory.mktemp("elu") / "stack")


@pytest.fixture(scope="module")
def tanh_stack(tmp_path_factory: pytest.TempPathFactory) -> ModelStack:
    return export(_nets(33, "tanh"), tmp_path_factory.mktemp("tanh") / "stack")


def _verified(stack: ModelStack, role: StackRole) -> ort.InferenceSession:
    return stack._sessions[role]


def _ops(model: bytes) -> list[str]:
    return [n.op_type for n in onnx.load_from_string(model).graph.node]


# ------------------------------------------------------------------------------------ what gets rewritten


def test_selu_policy_rewritten_into_a_valid_graph(selu_stack: ModelStack) -> None:
    data = (selu_stack.directory / "policy.onnx").read_bytes()
    rw = rewrite_exp_activations(data)
    assert dict(rw.replaced) == {"Selu": 3} and rw.changed and rw.skipped == ()
    model = onnx.load_from_string(rw.model)
    onnx.checker.check_model(model, full_check=True)  # types and shapes infer through the new nodes
    ops = _ops(rw.model)
    assert "Selu" not in ops and ops.count("Exp") == 3 and ops.count("Min") == 3
    assert rewrite_exp_activations(data).model == rw.model  # deterministic bytes
    # everything else is carried over unchanged
    before = onnx.load_from_string(data)
    assert [i.name for i in model.graph.initializer] == [i.name for i in before.graph.initializer]
    assert model.graph.input == before.graph.input and model.graph.output == before.graph.output
    assert model.opset_import == before.opset_import
    fast = OrtFastPath(selu_stack)
    assert dict(fast.rewrites["policy"]) == {"Selu": 3} and dict(fast.rewrites["reward"]) == {}
    assert fast._policy is not _verified(selu_stack, StackRole.POLICY)
    assert fast._reward is _verified(selu_stack, StackRole.REWARD)  # LeakyRelu: nothing to rewrite


def test_elu_policy_rewritten(elu_stack: ModelStack) -> None:
    rw = rewrite_exp_activations((elu_stack.directory / "policy.onnx").read_bytes())
    assert dict(rw.replaced) == {"Elu": 3}
    assert "Elu" not in _ops(rw.model)
    assert dict(OrtFastPath(elu_stack).rewrites["policy"]) == {"Elu": 3}


def test_graph_without_exp_activation_keeps_the_verified_session(tanh_stack: ModelStack) -> None:
    for role in (StackRole.POLICY, StackRole.REWARD, StackRole.ENCODER, StackRole.DECODER):
        data = (tanh_stack.directory / f"{role.value}.onnx").read_bytes()
        rw = rewrite_exp_activations(data)
        assert not rw.changed and rw.model is data
    fast = OrtFastPath(tanh_stack)
    assert fast._policy is _verified(tanh_stack, StackRole.POLICY)


# ------------------------------------------------------------------------------------------------ parity


@pytest.fixture(scope="module")
def fast_paths(selu_stack: ModelStack, elu_stack: ModelStack) -> dict[str, tuple[ModelStack, OrtFastPath]]:
    return {"selu": (selu_stack, OrtFastPath(selu_stack)), "elu": (elu_stack, OrtFastPath(elu_stack))}


@pytest.mark.parametrize("activation", ["selu", "elu"])
@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    rows=st.integers(1, 700),
    scale=st.sampled_from([0.01, 1.0, 30.0]),
)
def test_rewritten_policy_matches_verified_on_random_inputs(
    fast_paths: dict[str, tuple[ModelStack, OrtFastPath]], activation: str, seed: int, rows: int, scale: float
) -> None:
    stack, fast = fast_paths[activation]
    rng = np.random.default_rng(seed)
    latent = (scale * rng.standard_normal((1, stack.manifest.latent))).astype(np.float32)
    eef = (scale * rng.standard_normal((rows, 3))).astype(np.float32)
    mean, log_std = fast.policy(latent, eef)
    ref = stack.policy(latent, eef)  # the verified session, through the checked ModelStack API
    assert parity_deviation(ref.mean, mean) <= PARITY_TOLERANCE
    np.testing.assert_allclose(mean, ref.mean, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(log_std, ref.log_std)


def _selu_model(op: str, **attrs: float) -> bytes:
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, ["N", 8])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, ["N", 8])
    node = helper.make_node(op, ["x"], ["y"], **attrs)
    graph = helper.make_graph([node], "g", [x], [y])
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]).SerializeToString()


@pytest.mark.parametrize(
    ("op", "attrs"),
    [("Selu", {}), ("Selu", {"alpha": 2.5, "gamma": 0.75}), ("Elu", {}), ("Elu", {"alpha": 0.3})],
)
def test_single_node_values_nan_and_inf(op: str, attrs: dict[str, float]) -> None:
    data = _selu_model(op, **attrs)
    rw = rewrite_exp_activations(data)
    assert dict(rw.replaced) == {op: 1}
    ref_s = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
    new_s = ort.InferenceSession(rw.model, providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    x = np.concatenate(
        [rng.standard_normal((50, 8)) * s for s in (1e-6, 1e-2, 1.0, 10.0, 100.0)]
        + [np.array([[0.0, -0.0, np.nan, np.inf, 1e30, -1e30, 89.0, -89.0]])]
    ).astype(np.float32)
    (ref,) = ref_s.run(None, {"x": x})
    (got,) = new_s.run(None, {"x": x})
    assert parity_deviation(ref, got) <= PARITY_TOLERANCE
    alpha = attrs.get("alpha", SELU_ALPHA if op == "Selu" else 1.0)
    gamma = attrs.get("gamma", SELU_GAMMA if op == "Selu" else 1.0)
    x64 = x.astype(np.float64)
    want = gamma * np.where(x64 > 0, x64, alpha * np.expm1(np.minimum(x64, 0.0)))
    finite = np.isfinite(x64)
    np.testing.assert_allclose(got[finite], want[finite], rtol=1e-6, atol=1e-6)
    pos = x64 > 0
    np.testing.assert_array_equal(got[pos], (np.float32(gamma) * x)[pos])  # y = γ·x exactly for x > 0
    assert np.isnan(got[-1, 2]) and got[-1, 3] == np.inf  # NaN propagates, +inf stays +inf


def test_selu_node_with_unknown_attribute_is_left_alone() -> None:
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [2])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [2])
    node = helper.make_node("Selu", ["x"], ["y"], alpha=1.0)
    node.attribute.append(helper.make_attribute("beta", 3.0))  # not an ONNX Selu attribute
    data = helper.make_model(
        helper.make_graph([node], "g", [x], [y]), opset_imports=[helper.make_opsetid("", 17)]
    ).SerializeToString()
    rw = rewrite_exp_activations(data)
    assert not rw.changed and rw.model is data and "beta" in rw.skipped[0]


def test_generated_names_do_not_collide() -> None:
    """A graph already using the rewrite's name prefix gets a longer one."""
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, ["N", 8])
    y = helper.make_tensor_value_info("planner_rewrite_0_m", TensorProto.FLOAT, ["N", 8])
    node = helper.make_node("Selu", ["x"], ["planner_rewrite_0_m"])
    data = helper.make_model(
        helper.make_graph([node], "g", [x], [y]), opset_imports=[helper.make_opsetid("", 17)]
    ).SerializeToString()
    rw = rewrite_exp_activations(data)
    onnx.checker.check_model(onnx.load_from_string(rw.model), full_check=True)
    s = ort.InferenceSession(rw.model, providers=["CPUExecutionProvider"])
    (out,) = s.run(None, {"x": np.ones((3, 8), np.float32)})
    np.testing.assert_allclose(out, SELU_GAMMA, rtol=1e-7)


# ----------------------------------------------------------------------------------------------- refusal


def test_broken_rewrite_is_refused(selu_stack: ModelStack, monkeypatch: pytest.MonkeyPatch) -> None:
    """A rewrite that drops γ (an Elu where a Selu was) must not reach the planner."""
    real = activation_rewrite._replacement

    def without_gamma(a: activation_rewrite._Activation, prefix: str) -> list[bytes]:
        return real(activation_rewrite._Activation(a.op, a.x, a.y, a.alpha, 1.0), prefix)

    monkeypatch.setattr(activation_rewrite, "_replacement", without_gamma)
    with pytest.raises(RewriteParityError) as info:
        Planner(selu_stack)
    e = info.value
    assert e.file == "policy.onnx" and e.output == "mean" and e.probe == 0
    assert e.deviation > e.tolerance == PARITY_TOLERANCE
    assert isinstance(e, PlannerModelError) and e.stage == "load"
    assert "policy.onnx" in str(e) and "at most 1e-05" in str(e)


def test_candidate_with_other_weights_is_refused(selu_stack: ModelStack, tmp_path: Path) -> None:
    other = export(_nets(77), tmp_path / "other")
    rw = rewrite_exp_activations((other.directory / "policy.onnx").read_bytes())
    probes = probe_batches(selu_stack.manifest)
    with pytest.raises(RewriteParityError, match="deviates"):
        checked_session(_verified(selu_stack, StackRole.POLICY), rw.model, "policy.onnx", probes)
    # the same candidate against its own verified session passes
    checked_session(_verified(other, StackRole.POLICY), rw.model, "policy.onnx", probes)


def test_candidate_that_swallows_nan_is_refused(selu_stack: ModelStack) -> None:
    """Probe 2 carries a NaN latent: a graph mapping it to finite values is refused even if it matches
    elsewhere (the planner's non-finite check must keep seeing what the verified graph produces)."""
    verified = _verified(selu_stack, StackRole.POLICY)
    data = (selu_stack.directory / "policy.onnx").read_bytes()
    model = onnx.load_from_string(rewrite_exp_activations(data).model)
    # latent → Where(IsNaN(latent), 0, latent) before anything else reads it
    g = model.graph
    for n in g.node:
        for i, name in enumerate(n.input):
            if name == "latent":
                n.input[i] = "latent_clean"
    zero = helper.make_node(
        "Constant", [], ["nan_zero"], value=helper.make_tensor("z", TensorProto.FLOAT, [], [0.0])
    )
    isnan = helper.make_node("IsNaN", ["latent"], ["latent_isnan"])
    where = helper.make_node("Where", ["latent_isnan", "nan_zero", "latent"], ["latent_clean"])
    new_nodes = [zero, isnan, where, *g.node]
    del g.node[:]
    g.node.extend(new_nodes)
    probes = probe_batches(selu_stack.manifest)
    checked_session(verified, model.SerializeToString(), "policy.onnx", probes[:2])  # fine without NaN
    with pytest.raises(RewriteParityError) as info:
        checked_session(verified, model.SerializeToString(), "policy.onnx", probes)
    assert info.value.probe == 2 and info.value.deviation == float("inf")


def test_the_rewrite_works_on_the_verified_bytes_not_on_a_second_read(
    selu_stack: ModelStack, tmp_path: Path
) -> None:
    """A file replaced on disk after load_stack cannot reach the planner: it rewrites the bytes load_stack
    hashed and loaded (ModelStack.model_bytes), so its plans are those of the verified stack."""
    shutil.copytree(selu_stack.directory, tmp_path / "stack")
    stack = load_stack(tmp_path / "stack")
    other = export(_nets(78), tmp_path / "other")
    shutil.copy(other.directory / "policy.onnx", tmp_path / "stack" / "policy.onnx")
    assert stack.model_bytes(StackRole.POLICY) == (selu_stack.directory / "policy.onnx").read_bytes()
    a = Planner(stack, PlannerSettings(rollouts=8)).plan(plane_grid(), seed=3)
    b = Planner(selu_stack, PlannerSettings(rollouts=8)).plan(plane_grid(), seed=3)
    assert np.array_equal(a.rollouts, b.rollouts) and a.chosen_index == b.chosen_index  # the verified model
    with pytest.raises(StackVerificationError, match="policy.onnx"):
        load_stack(tmp_path / "stack")  # a reload verifies the new file (and refuses it)


def test_parity_deviation_rules() -> None:
    a = np.array([1.0, -2000.0, np.nan, np.inf, 0.0], np.float32)
    assert parity_deviation(a, a.copy()) == 0.0
    b = a.copy()
    b[1] = -2000.01  # 5e-6 relative: within
    assert parity_deviation(a, b) == pytest.approx(0.01 / 2000, rel=1e-2)
    c = a.copy()
    c[4] = 2e-5  # absolute below 1: beyond
    assert parity_deviation(a, c) > PARITY_TOLERANCE
    for bad in (np.nan_to_num(a), np.where(np.isinf(a), -np.inf, a), a[:4], a.astype(np.float64)):
        assert parity_deviation(a, bad) == float("inf")


def test_planner_uses_the_rewritten_policy_and_replays(selu_stack: ModelStack) -> None:
    """Two planners on freshly loaded stacks (as replay builds them) give the same plan bit for bit."""
    pa, pb = Planner(load_stack(selu_stack.directory)), Planner(load_stack(selu_stack.directory))
    assert dict(pa._fast.rewrites["policy"]) == {"Selu": 3}
    a, b = pa.plan(plane_grid(), seed=5), pb.plan(plane_grid(), seed=5)
    assert np.array_equal(a.rollouts, b.rollouts) and np.array_equal(a.step_rewards, b.step_rewards)
    assert np.array_equal(a.returns, b.returns) and a.chosen_index == b.chosen_index


# --------------------------------------------------------------------------------------------- wire codec


@given(st.integers(0, 2**64 - 1), st.integers(1, 2**29 - 1))
def test_varint_field_roundtrip(v: int, number: int) -> None:
    (f,) = parse_message(field_varint(number, v))
    assert f.number == number and f.wire_type is WireType.VARINT and f.varint == v
    assert f.raw == field_varint(number, v)
    assert len(encode_varint(v)) == max(1, -(-v.bit_length() // 7))


@settings(max_examples=300)
@given(st.binary(max_size=64))
def test_parse_arbitrary_bytes_raises_only_planner_errors(data: bytes) -> None:
    try:
        fields = parse_message(data)
    except PlannerModelError:
        return
    assert b"".join(f.raw for f in fields) == data  # a successful parse accounts for every byte


@settings(max_examples=100)
@given(st.binary(max_size=200))
def test_rewrite_of_arbitrary_bytes_never_crashes(data: bytes) -> None:
    try:
        rw = rewrite_exp_activations(data)
    except PlannerModelError:
        return
    assert not rw.changed and rw.model == data


def test_truncated_model_refused(selu_stack: ModelStack) -> None:
    data = (selu_stack.directory / "policy.onnx").read_bytes()
    with pytest.raises(PlannerModelError, match="truncated|claims"):
        rewrite_exp_activations(data[: len(data) // 2])
