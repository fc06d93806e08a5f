"""Load-time graph rewrite: ``Selu`` and ``Elu`` nodes → an equivalent chain of vectorised elementwise nodes.

onnxruntime's CPU ``Selu``/``Elu`` kernels (also when fused into ``FusedGemm``) evaluate ``exp`` one element
at a time; its ``Exp``, ``Min``, ``Sub``, ``Mul`` and ``Add`` kernels are vectorised. For the policy's
200 × (256 + 128 + 64) activations per step this was ≈ 90 µs of a ≈ 340 µs call on this machine. Each node

    y = Selu(x; α, γ) = γ·x (x > 0),  γ·α·(eˣ − 1) (x ≤ 0)        (Elu: γ = 1)

becomes, with m = min(x, 0) (so x − m = max(x, 0) exactly, and eᵐ never overflows):

    y = γ·(x − m) + γα·(eᵐ − 1)

For x > 0 the second term is exactly 0 (e⁰ = 1), so y = γ·x exactly, as in the fused kernel (adding and
subtracting γα instead would round away low bits that large downstream weights amplify); for x ≤ 0 the values
agree to a few float32 ulps. NaN propagates (x − m is NaN when x is), +inf stays +inf; only x = −inf, which
a finite input cannot produce, becomes NaN (fail closed: the planner refuses non-finite outputs) instead of
−γα. :mod:`runtime.planner.checked_session` compares every rewritten graph with
the verified one on probe batches before it is used.

Only nodes of the default domain in the main graph are rewritten (a subgraph or a local function keeps its
nodes: correct, merely slower); a graph whose default opset is below 8 (no broadcasting ``Min``) or a node
with an unexpected attribute is left unchanged. The bytes are edited at the protobuf wire level
(:mod:`runtime.planner.onnx_wire`): the runtime needs onnxruntime only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from types import MappingProxyType

import numpy as np

from runtime.planner.errors import PlannerModelError
from runtime.planner.onnx_wire import (
    ATTRIBUTE_TYPE_FLOAT,
    ATTRIBUTE_TYPE_TENSOR,
    AttributeField,
    GraphField,
    ModelField,
    NodeField,
    WireField,
    WireType,
    default_opset,
    field_bytes,
    field_message,
    field_string,
    field_varint,
    graph_names,
    node_field,
    parse_message,
    tensor_proto,
    unique_prefix,
)

__all__ = [
    "SELU_ALPHA",
    "SELU_GAMMA",
    "ELU_ALPHA",
    "MIN_OPSET",
    "RewrittenOp",
    "ActivationRewrite",
    "rewrite_exp_activations",
]

SELU_ALPHA = 1.67326319217681884765625
"""ONNX's default ``Selu`` alpha (float32)."""
SELU_GAMMA = 1.05070102214813232421875
"""ONNX's default ``Selu`` gamma (float32)."""
ELU_ALPHA = 1.0
"""ONNX's default ``Elu`` alpha."""
MIN_OPSET = 8
"""Lowest default-domain opset rewritten (``Min`` broadcasts from opset 8 on)."""

_DEFAULT_DOMAINS = ("", "ai.onnx")


class RewrittenOp(str, Enum):
    """The activations the rewrite replaces."""

    SELU = "Selu"
    ELU = "Elu"


_ATTRIBUTES: dict[RewrittenOp, dict[str, float]] = {
    RewrittenOp.SELU: {"alpha": SELU_ALPHA, "gamma": SELU_GAMMA},
    RewrittenOp.ELU: {"alpha": ELU_ALPHA},
}


@dataclass(frozen=True)
class ActivationRewrite:
    """Result of :func:`rewrite_exp_activations`.

    Attributes:
        model: the rewritten model bytes (the input bytes unchanged when nothing was rewritten).
        replaced: ``{op type: count}`` of the nodes replaced.
        skipped: why nodes or the whole graph were left unchanged (empty when nothing was skipped).
    """

    model: bytes
    replaced: Mapping[str, int] = field(default_factory=lambda: MappingProxyType({}))
    skipped: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        bad = {k: v for k, v in self.replaced.items() if v < 1 or k not in {o.value for o in RewrittenOp}}
        if bad:
            raise PlannerModelError("load", f"rewrite counts {bad}: op types must be in {list(RewrittenOp)}, ≥ 1")

    @property
    def changed(self) -> bool:
        """True when at least one node was replaced."""
        return bool(self.replaced)


@dataclass(frozen=True)
class _Activation:
    op: RewrittenOp
    x: str
    y: str
    alpha: float
    gamma: float


def _as_activation(node: list[WireField]) -> _Activation | str | None:
    """The node as a rewritable activation; why not, if it is one it cannot rewrite; else None."""
    op_type, domain = "", ""
    inputs, outputs, attrs = [], [], []
    for f in node:
        if f.wire_type is not WireType.LEN:
            continue
        if f.number == NodeField.OP_TYPE:
            op_type = f.text
        elif f.number == NodeField.DOMAIN:
            domain = f.text
        elif f.number == NodeField.INPUT:
            inputs.append(f.text)
        elif f.number == NodeField.OUTPUT:
            outputs.append(f.text)
        elif f.number == NodeField.ATTRIBUTE:
            attrs.append(parse_message(f.payload))
    if op_type not in {o.value for o in RewrittenOp} or domain not in _DEFAULT_DOMAINS:
        return None
    op = RewrittenOp(op_type)
    if len(inputs) != 1 or len(outputs) != 1 or not inputs[0] or not outputs[0]:
        return f"{op_type} node with inputs {inputs}, outputs {outputs} (expected one each)"
    values = dict(_ATTRIBUTES[op])
    for attr in attrs:
        name = next((g.text for g in attr if g.number == AttributeField.NAME and g.wire_type is WireType.LEN), "")
        kind = next((g.varint for g in attr if g.number == AttributeField.TYPE and g.wire_type is WireType.VARINT), 0)
        f_ = [g for g in attr if g.number == AttributeField.F and g.wire_type is WireType.FIXED32]
        if name not in values or kind != ATTRIBUTE_TYPE_FLOAT or len(f_) != 1:
            return f"{op_type} node {outputs[0]!r}: attribute {name!r} not understood (valid: {sorted(values)})"
        values[name] = f_[0].float32
    return _Activation(op, inputs[0], outputs[0], values["alpha"], values.get("gamma", 1.0))


def _scalar(value: float) -> bytes:
    """AttributeProto ``value`` holding a float32 scalar TensorProto."""
    tensor = tensor_proto("", value, np.float32)
    return field_message(
        NodeField.ATTRIBUTE,
        [
            field_string(AttributeField.NAME, "value"),
            field_message(AttributeField.T, tensor),
            field_varint(AttributeField.TYPE, ATTRIBUTE_TYPE_TENSOR),
        ],
    )


def _replacement(a: _Activation, prefix: str) -> list[bytes]:
    """Nodes computing ``y = γ·(x − m) + γα·(eᵐ − 1)`` with m = min(x, 0) (constants as float32)."""
    gamma = float(np.float32(a.gamma))
    ga = float(np.float32(np.float64(a.gamma) * np.float64(a.alpha)))
    n = {k: prefix + k for k in ("zero", "one", "gamma", "ga", "m", "pos", "e", "em1", "pos_s", "neg")}
    return [
        node_field("Constant", [], [n["zero"]], n["zero"], _scalar(0.0)),
        node_field("Constant", [], [n["one"]], n["one"], _scalar(1.0)),
        node_field("Constant", [], [n["gamma"]], n["gamma"], _scalar(gamma)),
        node_field("Constant", [], [n["ga"]], n["ga"], _scalar(ga)),
        node_field("Min", [a.x, n["zero"]], [n["m"]], n["m"]),
        node_field("Sub", [a.x, n["m"]], [n["pos"]], n["pos"]),
        node_field("Exp", [n["m"]], [n["e"]], n["e"]),
        node_field("Sub", [n["e"], n["one"]], [n["em1"]], n["em1"]),
        node_field("Mul", [n["pos"], n["gamma"]], [n["pos_s"]], n["pos_s"]),
        node_field("Mul", [n["em1"], n["ga"]], [n["neg"]], n["neg"]),
        node_field("Add", [n["pos_s"], n["neg"]], [a.y], prefix + "out"),
    ]


def rewrite_exp_activations(model: bytes) -> ActivationRewrite:
    """Replace every default-domain ``Selu``/``Elu`` node of the main graph by the elementwise chain above.

    Args:
        model: serialised ONNX ``ModelProto`` (the verified file's bytes).
    Returns:
        the rewritten bytes and what was replaced or skipped; ``model`` itself when nothing applies.
    Raises:
        PlannerModelError: the bytes are not a well-formed protobuf message.
    """
    top = parse_message(model)
    graphs = [f for f in top if f.number == ModelField.GRAPH and f.wire_type is WireType.LEN]
    if len(graphs) != 1:
        return ActivationRewrite(model, skipped=(f"{len(graphs)} graph fields (expected 1)",))
    opset = default_opset(top)
    graph = parse_message(graphs[0].payload)
    nodes = [(f, parse_message(f.payload)) for f in graph if f.number == GraphField.NODE]
    found = [_as_activation(n) for _, n in nodes]
    if not any(found):
        return ActivationRewrite(model)
    if opset is None or opset < MIN_OPSET:
        return ActivationRewrite(model, skipped=(f"default-domain opset {opset} < {MIN_OPSET}",))
    prefix = unique_prefix(graph_names(graph), "planner_rewrite_")
    replacements = dict(zip((id(f) for f, _ in nodes), found, strict=True))
    out_graph: list[bytes] = []
    counts: dict[str, int] = {}
    skipped: list[str] = []
    k = 0
    for f in graph:
        act = replacements.get(id(f)) if f.number == GraphField.NODE else None
        if isinstance(act, _Activation):
            out_graph += _replacement(act, f"{prefix}{k}_")
            counts[act.op.value] = counts.get(act.op.value, 0) + 1
            k += 1
        else:
            if isinstance(act, str):
                skipped.append(act)
            out_graph.append(f.raw)
    if not counts:
        return ActivationRewrite(model, skipped=tuple(skipped))
    new_graph = field_bytes(ModelField.GRAPH, b"".join(out_graph))
    out_model = b"".join(new_graph if f is graphs[0] else f.raw for f in top)
    return ActivationRewrite(out_model, MappingProxyType(counts), tuple(skipped))
