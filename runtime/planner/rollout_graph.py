"""Load-time unrolled rollout graph: the policy's T open-loop steps and the squash in ONE onnxruntime graph.

The per-step path (:func:`runtime.planner.rollouts.sample_block_stepwise`) makes T policy calls per block of
rollouts and squashes each step's actions in numpy between them. This builds, from the (already
activation-rewritten) policy bytes, one graph that does the same T steps inside onnxruntime, so a block of
rollouts is one ``run``: no Python, no GIL and no numpy call between steps (two blocks on two one-thread
sessions then run truly concurrently), and the latent's share of the first layer is computed once instead
of T times (onnxruntime's common-subexpression elimination merges the T identical nodes on the constant
latent).

Graph (inputs ``latent`` (1, L) float32, ``start`` (1, 3) float32, ``eps`` (T, n, 3) float64; T fixed, n
symbolic), for t = 0..T−1, with p_0 = ``start`` (one row: every rollout sits at s, so step 0 is evaluated
once and broadcast, as in the per-step path):

    mean_t, log_std_t = policy(latent, p_t)                     (the policy's nodes, copied per step)
    neg_raw = eps[t] · (−exp(factor · f64(log_std_t))) − f64(mean_t)      (factor 2 for ``std_squared``)
    p_{t+1} = min(max(f32(lo + w / (1 + exp(clip(neg_raw, ±RAW_CLIP)))), lo32), hi32)

— the same float64 operations in the same order as the per-step numpy path. The positions agreed bit for bit
in every case measured here (onnxruntime's float64 ``Exp`` differs from numpy's in the last bit for ≈ 15 % of
inputs, but the rounding to float32 hid every such difference in a sample of 10⁶); they are checked at load
by :class:`~runtime.planner.ort_fast_path.OrtFastPath` against the per-step path on probe batches, and any
deviation above the parity tolerance refuses the stack. Outputs:

- ``positions`` (T, n, 3) float32: p_1..p_T;
- ``finite`` (T,) float32: Σ(0·mean_t) + Σ(0·log_std_t), 0 iff every value of step t is finite, NaN
  otherwise (0·x is NaN exactly for x = ±inf or NaN) — the per-step path's finiteness check;
- ``shapes`` (5T,) int64 for a correct policy: per step the rank of mean_t, its dims, the rank of log_std_t,
  its dims — ``[2, 1, 3, 1, 3]`` at step 0, ``[2, n, 3, 1, 3]`` after; each rank before its dims, so the
  sequence parses one way only — the per-step path's shape check.

The graph is built at the protobuf wire level (:mod:`runtime.planner.onnx_wire`): the runtime needs
onnxruntime only. A policy graph it cannot unroll safely — a default opset below :data:`MIN_OPSET`, inputs
or outputs other than the contract's, nodes out of topological order, a node with a subgraph attribute,
sparse initializers, a name collision — is reported in :attr:`RolloutGraph.skipped`, and the planner keeps
the per-step path (correct, merely slower).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from models.manifest import Box3, NoiseConvention, NoiseSpec
from runtime.planner.errors import PlannerModelError
from runtime.planner.onnx_wire import (
    TENSOR_DOUBLE,
    TENSOR_FLOAT,
    TENSOR_INT64,
    AttributeField,
    GraphField,
    ModelField,
    NodeField,
    TensorField,
    ValueInfoField,
    WireType,
    default_opset,
    field_bytes,
    field_message,
    field_string,
    graph_names,
    int_attribute,
    node_field,
    parse_message,
    tensor_proto,
    unique_prefix,
    value_info,
)

__all__ = [
    "MIN_OPSET",
    "POLICY_INPUTS",
    "POLICY_OUTPUTS",
    "ROLLOUT_INPUTS",
    "ROLLOUT_OUTPUTS",
    "RolloutGraph",
    "build_rollout_graph",
]

MIN_OPSET = 13
"""Lowest default-domain opset unrolled (``Unsqueeze`` takes its axes as an input from opset 13 on)."""
POLICY_INPUTS = ("latent", "eef")
"""The policy graph's inputs (the model contract)."""
POLICY_OUTPUTS = ("mean", "log_std")
"""The policy graph's outputs (the model contract)."""
ROLLOUT_INPUTS = ("latent", "start", "eps")
"""The unrolled graph's inputs."""
ROLLOUT_OUTPUTS = ("positions", "finite", "shapes")
"""The unrolled graph's outputs."""

_CAST_TO_FLOAT = 1  # TensorProto.FLOAT
_CAST_TO_DOUBLE = 11  # TensorProto.DOUBLE


@dataclass(frozen=True)
class RolloutGraph:
    """Result of :func:`build_rollout_graph`.

    Attributes:
        model: the unrolled model's bytes, or None when the policy graph was not unrolled.
        horizon: T, the steps unrolled.
        skipped: why the graph was not unrolled ("" when it was).
    """

    model: bytes | None
    horizon: int
    skipped: str = ""

    def __post_init__(self) -> None:
        if (self.model is None) == (not self.skipped):
            raise PlannerModelError("load", "a rollout graph has either model bytes or a reason it has none")
        if self.horizon < 1:
            raise PlannerModelError("load", f"rollout graph horizon {self.horizon}; expected ≥ 1")


def _name_of(message: bytes, number: int) -> str:
    return next((g.text for g in parse_message(message) if g.number == number and g.wire_type is WireType.LEN), "")


@dataclass(frozen=True)
class _Node:
    """One policy node: its input and output names and its other fields (copied byte for byte)."""

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    name: str
    rest: tuple[bytes, ...]


def _parse_node(payload: bytes) -> _Node | str:
    inputs, outputs, rest = [], [], []
    name = ""
    for f in parse_message(payload):
        if f.number == NodeField.INPUT and f.wire_type is WireType.LEN:
            inputs.append(f.text)
        elif f.number == NodeField.OUTPUT and f.wire_type is WireType.LEN:
            outputs.append(f.text)
        elif f.number == NodeField.NAME and f.wire_type is WireType.LEN:
            name = f.text
        else:
            if f.number == NodeField.ATTRIBUTE and f.wire_type is WireType.LEN:
                attr = parse_message(f.payload)
                if any(g.number in (AttributeField.G, AttributeField.GRAPHS) for g in attr):
                    return f"node {name or outputs!r} has a subgraph attribute"
            rest.append(f.raw)
    return _Node(tuple(inputs), tuple(outputs), name, tuple(rest))


def _policy_node(node: _Node, index: int, rename: dict[str, str], prefix: str) -> bytes:
    """``node`` (the ``index``-th of the policy) with its outputs prefixed, its name prefixed and numbered (node
    names may be empty, and must be unique), and its inputs renamed through ``rename`` (which gains the node's
    outputs)."""
    ins = [rename.get(i, i) for i in node.inputs]  # "" (an omitted optional input) and initializers stay
    outs = []
    for o in node.outputs:
        if o:
            rename[o] = prefix + o
        outs.append(rename.get(o, o))
    parts = [field_string(NodeField.INPUT, i) for i in ins]
    parts += [field_string(NodeField.OUTPUT, o) for o in outs]
    parts.append(field_string(NodeField.NAME, f"{prefix}{index}_{node.name}"))
    return field_message(GraphField.NODE, [*parts, *node.rest])


def _initializer(name: str, value: npt.ArrayLike, dtype: type) -> bytes:
    return field_message(GraphField.INITIALIZER, tensor_proto(name, value, dtype))


def build_rollout_graph(
    policy: bytes,
    horizon: int,
    box: Box3,
    noise: NoiseSpec,
    raw_clip: float,
    bounds32: tuple[npt.ArrayLike, npt.ArrayLike],
) -> RolloutGraph:
    """Unroll the policy graph ``policy`` over ``horizon`` steps with the squash into ``box``.

    Args:
        policy: serialised ONNX ``ModelProto`` of the policy (inputs ``latent``, ``eef``; outputs ``mean``,
            ``log_std``), e.g. the activation-rewritten verified bytes.
        horizon: T ≥ 1.
        box: the action box [m] the raw actions are squashed into.
        noise: the manifest's noise convention (σ = exp(log_std), or exp(2·log_std) for ``std_squared``).
        raw_clip: |raw| at which raw actions are clipped before ``exp``
            (:data:`~runtime.planner.rollouts.RAW_CLIP`).
        bounds32: the box's float32 bounds rounded inward, shapes (3,), (3,)
            (:func:`~runtime.planner.rollouts.inner_f32_bounds`).
    Returns:
        the unrolled bytes, or the reason the graph was not unrolled.
    Raises:
        PlannerModelError: the bytes are not a well-formed protobuf message, or ``horizon`` < 1.
    """
    if horizon < 1:
        raise PlannerModelError("load", f"rollout graph horizon {horizon}; expected ≥ 1")
    top = parse_message(policy)
    graphs = [f for f in top if f.number == ModelField.GRAPH and f.wire_type is WireType.LEN]
    if len(graphs) != 1:
        return RolloutGraph(None, horizon, f"{len(graphs)} graph fields (expected 1)")
    opset = default_opset(top)
    if opset is None or opset < MIN_OPSET:
        return RolloutGraph(None, horizon, f"default-domain opset {opset} < {MIN_OPSET}")
    graph = parse_message(graphs[0].payload)
    if any(f.number == GraphField.SPARSE_INITIALIZER for f in graph):
        return RolloutGraph(None, horizon, "the policy graph has sparse initializers")
    initializers = {
        _name_of(f.payload, TensorField.NAME)
        for f in graph
        if f.number == GraphField.INITIALIZER and f.wire_type is WireType.LEN
    }
    inputs = [
        n
        for n in (_name_of(f.payload, ValueInfoField.NAME) for f in graph if f.number == GraphField.INPUT)
        if n not in initializers
    ]
    outputs = [_name_of(f.payload, ValueInfoField.NAME) for f in graph if f.number == GraphField.OUTPUT]
    if sorted(inputs) != sorted(POLICY_INPUTS) or sorted(outputs) != sorted(POLICY_OUTPUTS):
        return RolloutGraph(
            None, horizon, f"policy inputs {inputs}, outputs {outputs}; expected {POLICY_INPUTS}, {POLICY_OUTPUTS}"
        )
    nodes = []
    for f in graph:
        if f.number == GraphField.NODE and f.wire_type is WireType.LEN:
            node = _parse_node(f.payload)
            if isinstance(node, str):
                return RolloutGraph(None, horizon, node)
            nodes.append(node)
    known = set(initializers) | set(POLICY_INPUTS) | {""}
    for node in nodes:
        missing = [i for i in node.inputs if i not in known]
        if missing:
            return RolloutGraph(
                None,
                horizon,
                f"node {node.name or node.outputs!r} reads {missing} before any node makes them "
                "(nodes not in topological order, or an undefined input)",
            )
        known.update(node.outputs)
    names = graph_names(graph)
    clash = sorted(names & (set(ROLLOUT_INPUTS) | set(ROLLOUT_OUTPUTS)) - {"latent"})
    if clash:
        return RolloutGraph(None, horizon, f"the policy graph already uses the names {clash}")
    base = unique_prefix(names, "planner_rollout_")

    def c(name: str) -> str:
        return base + name

    lo64 = np.asarray(box.min, dtype=np.float64)
    width = np.asarray(box.max, dtype=np.float64) - lo64
    factor = 2.0 if noise.convention is NoiseConvention.STD_SQUARED else 1.0
    lo32, hi32 = bounds32
    body: list[bytes] = [
        _initializer(c("lo"), lo64, np.float64),
        _initializer(c("width"), width, np.float64),
        _initializer(c("one"), 1.0, np.float64),
        _initializer(c("clip_lo"), -float(raw_clip), np.float64),
        _initializer(c("clip_hi"), float(raw_clip), np.float64),
        _initializer(c("factor"), factor, np.float64),
        _initializer(c("lo32"), lo32, np.float32),
        _initializer(c("hi32"), hi32, np.float32),
        _initializer(c("zero32"), 0.0, np.float32),
        _initializer(c("axis0"), [0], np.int64),
    ]
    body += [f.raw for f in graph if f.number == GraphField.INITIALIZER]
    position, steps, checks, shapes = "start", [], [], []
    for t in range(horizon):
        p = f"{base}{t}_"
        rename = {"latent": "latent", "eef": position}
        # the policy's own names get a sub-prefix none of the squash's names below starts with
        body += [_policy_node(node, i, rename, p + "net_") for i, node in enumerate(nodes)]
        mean, log_std = rename.get("mean", "mean"), rename.get("log_std", "log_std")

        def n(op: str, ins: list[str], out: str, *attrs: bytes, p: str = p) -> bytes:
            return node_field(op, ins, [p + out], p + out, *attrs)

        body += [
            _initializer(p + "index", t, np.int64),
            n("Cast", [log_std], "log_std64", int_attribute("to", _CAST_TO_DOUBLE)),
            n("Mul", [p + "log_std64", c("factor")], "log_std_f"),
            n("Exp", [p + "log_std_f"], "sigma"),
            n("Neg", [p + "sigma"], "neg_sigma"),
            n("Gather", ["eps", p + "index"], "eps", int_attribute("axis", 0)),
            n("Mul", [p + "eps", p + "neg_sigma"], "neg_noise"),
            n("Cast", [mean], "mean64", int_attribute("to", _CAST_TO_DOUBLE)),
            n("Sub", [p + "neg_noise", p + "mean64"], "neg_raw"),
            n("Clip", [p + "neg_raw", c("clip_lo"), c("clip_hi")], "neg_raw_c"),
            n("Exp", [p + "neg_raw_c"], "e"),
            n("Add", [p + "e", c("one")], "e1"),
            n("Div", [c("width"), p + "e1"], "q"),
            n("Add", [p + "q", c("lo")], "p64"),
            n("Cast", [p + "p64"], "p32", int_attribute("to", _CAST_TO_FLOAT)),
            n("Max", [p + "p32", c("lo32")], "p_lo"),
            n("Min", [p + "p_lo", c("hi32")], "p"),
            n("Unsqueeze", [p + "p", c("axis0")], "p_u"),
            n("Mul", [mean, c("zero32")], "mean0"),
            n("Mul", [log_std, c("zero32")], "log_std0"),
            n("ReduceSum", [p + "mean0"], "mean0_s", int_attribute("keepdims", 0)),
            n("ReduceSum", [p + "log_std0"], "log_std0_s", int_attribute("keepdims", 0)),
            n("Add", [p + "mean0_s", p + "log_std0_s"], "finite"),
            n("Unsqueeze", [p + "finite", c("axis0")], "finite_u"),
            n("Shape", [mean], "mean_shape"),
            n("Shape", [p + "mean_shape"], "mean_rank"),
            n("Shape", [log_std], "log_std_shape"),
            n("Shape", [p + "log_std_shape"], "log_std_rank"),
        ]
        position = p + "p"
        steps.append(p + "p_u")
        checks.append(p + "finite_u")
        shapes += [p + "mean_rank", p + "mean_shape", p + "log_std_rank", p + "log_std_shape"]
    body += [
        node_field("Concat", steps, ["positions"], c("positions"), int_attribute("axis", 0)),
        node_field("Concat", checks, ["finite"], c("finite"), int_attribute("axis", 0)),
        node_field("Concat", shapes, ["shapes"], c("shapes"), int_attribute("axis", 0)),
    ]
    latent_dims: list[int | str] = [1, "latent"]
    io = [
        (GraphField.INPUT, value_info("latent", TENSOR_FLOAT, latent_dims)),
        (GraphField.INPUT, value_info("start", TENSOR_FLOAT, [1, 3])),
        (GraphField.INPUT, value_info("eps", TENSOR_DOUBLE, [horizon, "n", 3])),
        (GraphField.OUTPUT, value_info("positions", TENSOR_FLOAT, [horizon, "n", 3])),
        (GraphField.OUTPUT, value_info("finite", TENSOR_FLOAT, [horizon])),
        (GraphField.OUTPUT, value_info("shapes", TENSOR_INT64, ["shape_values"])),
    ]
    body.append(field_string(GraphField.NAME, "planner_rollouts"))
    body += [field_message(number, parts) for number, parts in io]
    new_graph = field_bytes(ModelField.GRAPH, b"".join(body))
    return RolloutGraph(b"".join(new_graph if f is graphs[0] else f.raw for f in top), horizon)
