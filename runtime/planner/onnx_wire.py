"""The protobuf wire format, as far as the planner's graph rewrite needs it to edit ONNX model bytes.

The runtime depends on onnxruntime only (no ``onnx`` package), so the rewrite
(:mod:`runtime.planner.activation_rewrite`) reads and writes ``ModelProto`` bytes at the wire level: a
message is a sequence of fields ``tag = (number << 3) | wire type`` followed by a varint (type 0), 8 bytes
(type 1), a varint length and that many bytes (type 2: strings, bytes, sub-messages, packed arrays) or 4
bytes (type 5). Fields the rewrite does not touch are copied back byte for byte (:attr:`WireField.raw`), so
unknown or future fields survive. Deprecated groups (types 3 and 4) are refused.

Only the field numbers of ``onnx.proto`` that the rewrite reads or writes are named here.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import numpy.typing as npt

from models.errors import ModelWireError
from models.onnx_wire import WireType, iter_fields
from runtime.planner.errors import PlannerModelError

__all__ = [
    "WireType",
    "WireField",
    "parse_message",
    "encode_varint",
    "field_bytes",
    "field_string",
    "field_varint",
    "field_message",
    "ModelField",
    "GraphField",
    "NodeField",
    "AttributeField",
    "TensorField",
    "OpsetField",
    "ValueInfoField",
    "ATTRIBUTE_TYPE_FLOAT",
    "ATTRIBUTE_TYPE_INT",
    "ATTRIBUTE_TYPE_TENSOR",
    "TENSOR_FLOAT",
    "TENSOR_INT64",
    "TENSOR_DOUBLE",
    "default_opset",
    "unique_prefix",
    "graph_names",
    "node_field",
    "int_attribute",
    "tensor_proto",
    "value_info",
]


class ModelField(IntEnum):
    """``ModelProto`` field numbers."""

    GRAPH = 7
    OPSET_IMPORT = 8


class GraphField(IntEnum):
    """``GraphProto`` field numbers."""

    NODE = 1
    NAME = 2
    INITIALIZER = 5
    INPUT = 11
    OUTPUT = 12
    VALUE_INFO = 13
    SPARSE_INITIALIZER = 15


class NodeField(IntEnum):
    """``NodeProto`` field numbers."""

    INPUT = 1
    OUTPUT = 2
    NAME = 3
    OP_TYPE = 4
    ATTRIBUTE = 5
    DOMAIN = 7


class AttributeField(IntEnum):
    """``AttributeProto`` field numbers."""

    NAME = 1
    F = 2
    I = 3  # noqa: E741 (onnx.proto's name)
    T = 5
    G = 6
    GRAPHS = 11
    TYPE = 20


class TensorField(IntEnum):
    """``TensorProto`` field numbers."""

    DIMS = 1
    DATA_TYPE = 2
    NAME = 8
    RAW_DATA = 9


class OpsetField(IntEnum):
    """``OperatorSetIdProto`` field numbers."""

    DOMAIN = 1
    VERSION = 2


class ValueInfoField(IntEnum):
    """``ValueInfoProto`` field numbers (and, nested below its ``type``, those of ``TypeProto``,
    ``TypeProto.Tensor``, ``TensorShapeProto`` and ``TensorShapeProto.Dimension``, used by :func:`value_info`)."""

    NAME = 1
    TYPE = 2


ATTRIBUTE_TYPE_FLOAT = 1
ATTRIBUTE_TYPE_INT = 2
ATTRIBUTE_TYPE_TENSOR = 4
TENSOR_FLOAT = 1
TENSOR_INT64 = 7
TENSOR_DOUBLE = 11

_TENSOR_TYPES = {
    np.dtype(np.float32): TENSOR_FLOAT,
    np.dtype(np.int64): TENSOR_INT64,
    np.dtype(np.float64): TENSOR_DOUBLE,
}


@dataclass(frozen=True)
class WireField:
    """One field of a message.

    Attributes:
        number: the field number (≥ 1).
        wire_type: how the value is encoded.
        value: the varint (type 0) as int; the payload bytes otherwise (8, length-delimited or 4 bytes).
        raw: the field's complete encoding (tag and payload), for copying it back unchanged.
    """

    number: int
    wire_type: WireType
    value: int | bytes
    raw: bytes

    def __post_init__(self) -> None:
        if self.number < 1:
            raise PlannerModelError("load", f"protobuf field number {self.number} < 1")

    @property
    def payload(self) -> bytes:
        """The bytes of a length-delimited, fixed32 or fixed64 field."""
        if not isinstance(self.value, bytes):
            raise PlannerModelError("load", f"protobuf field {self.number} is a varint, not bytes")
        return self.value

    @property
    def varint(self) -> int:
        """The integer of a varint field."""
        if not isinstance(self.value, int):
            raise PlannerModelError("load", f"protobuf field {self.number} is {self.wire_type.name}, not a varint")
        return self.value

    @property
    def text(self) -> str:
        """A string field as UTF-8."""
        try:
            return self.payload.decode("utf-8")
        except UnicodeDecodeError as e:
            raise PlannerModelError("load", f"protobuf field {self.number} is not UTF-8: {e}") from e

    @property
    def float32(self) -> float:
        """A fixed32 field read as a little-endian float32."""
        if self.wire_type is not WireType.FIXED32:
            raise PlannerModelError("load", f"protobuf field {self.number} is {self.wire_type.name}, not FIXED32")
        return float(struct.unpack("<f", self.payload)[0])


def parse_message(buf: bytes) -> list[WireField]:
    """The fields of one serialised message, in order (sub-messages are left as bytes), read by
    :func:`models.onnx_wire.iter_fields`.

    Raises:
        PlannerModelError: truncated or malformed bytes, a field number 0, or a group (wire types 3, 4).
    """
    try:
        return [WireField(f.number, f.wire_type, f.value, buf[f.start : f.end]) for f in iter_fields(buf)]
    except ModelWireError as e:
        raise PlannerModelError("load", str(e)) from e


def encode_varint(v: int) -> bytes:
    """Unsigned varint of ``v`` (0 ≤ v < 2**64)."""
    if not 0 <= v < 2**64:
        raise PlannerModelError("load", f"varint {v} outside [0, 2**64)")
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        if v:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _tag(number: int, wt: WireType) -> bytes:
    return encode_varint((number << 3) | int(wt))


def field_bytes(number: int, payload: bytes) -> bytes:
    """A length-delimited field."""
    return _tag(number, WireType.LEN) + encode_varint(len(payload)) + payload


def field_string(number: int, text: str) -> bytes:
    """A UTF-8 string field."""
    return field_bytes(number, text.encode("utf-8"))


def field_varint(number: int, v: int) -> bytes:
    """A varint field (int32/int64 ≥ 0, enum)."""
    return _tag(number, WireType.VARINT) + encode_varint(v)


def field_message(number: int, parts: list[bytes]) -> bytes:
    """A sub-message field made of already encoded fields."""
    return field_bytes(number, b"".join(parts))


def graph_names(graph: list[WireField]) -> set[str]:
    """Every tensor and node name a parsed ``GraphProto`` uses (so generated names cannot collide)."""
    names: set[str] = set()
    for f in graph:
        if f.wire_type is not WireType.LEN:
            continue
        if f.number == GraphField.NODE:
            for g in parse_message(f.payload):
                if g.number in (NodeField.INPUT, NodeField.OUTPUT, NodeField.NAME) and g.wire_type is WireType.LEN:
                    names.add(g.text)
        elif f.number in (GraphField.INITIALIZER, GraphField.INPUT, GraphField.OUTPUT):
            name_field = TensorField.NAME if f.number == GraphField.INITIALIZER else ValueInfoField.NAME
            for g in parse_message(f.payload):
                if g.number == name_field and g.wire_type is WireType.LEN:
                    names.add(g.text)
    return names


def node_field(op: str, inputs: Sequence[str], outputs: Sequence[str], name: str, *attributes: bytes) -> bytes:
    """A ``GraphProto.node`` field: a default-domain ``NodeProto`` with already encoded attribute fields."""
    parts = [field_string(NodeField.INPUT, i) for i in inputs]
    parts += [field_string(NodeField.OUTPUT, o) for o in outputs]
    parts += [field_string(NodeField.NAME, name), field_string(NodeField.OP_TYPE, op), *attributes]
    return field_message(GraphField.NODE, parts)


def _int64(v: int) -> int:
    """An int64 as protobuf encodes it in a varint (two's complement, 64 bits)."""
    if not -(2**63) <= v < 2**63:
        raise PlannerModelError("load", f"int64 {v} out of range")
    return v & (2**64 - 1)


def int_attribute(name: str, value: int) -> bytes:
    """A ``NodeProto.attribute`` field holding an INT attribute."""
    return field_message(
        NodeField.ATTRIBUTE,
        [
            field_string(AttributeField.NAME, name),
            field_varint(AttributeField.I, _int64(value)),
            field_varint(AttributeField.TYPE, ATTRIBUTE_TYPE_INT),
        ],
    )


def tensor_proto(name: str, value: npt.ArrayLike, dtype: npt.DTypeLike) -> list[bytes]:
    """The fields of a ``TensorProto`` holding ``value`` as ``dtype`` (float32, float64 or int64), little-endian
    raw data, dims of its shape (none for a scalar)."""
    a = np.array(value, dtype=dtype, order="C")  # not ascontiguousarray: it turns a scalar into shape (1,)
    if a.dtype not in _TENSOR_TYPES:
        raise PlannerModelError("load", f"tensor {name!r}: dtype {a.dtype} not one of {list(_TENSOR_TYPES)}")
    parts = [field_varint(TensorField.DIMS, _int64(d)) for d in a.shape]
    parts.append(field_varint(TensorField.DATA_TYPE, _TENSOR_TYPES[a.dtype]))
    if name:
        parts.append(field_string(TensorField.NAME, name))
    parts.append(field_bytes(TensorField.RAW_DATA, a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()))
    return parts


def value_info(name: str, elem_type: int, dims: Sequence[int | str]) -> list[bytes]:
    """The fields of a ``ValueInfoProto``: a tensor of ``elem_type`` (``TENSOR_*``) and shape ``dims`` (an int
    is a fixed size, a str a named symbolic one)."""
    dim_fields = [
        field_message(1, [field_varint(1, _int64(d)) if isinstance(d, int) else field_string(2, d)]) for d in dims
    ]  # TensorShapeProto.dim = 1; Dimension.dim_value = 1, dim_param = 2
    tensor = [field_varint(1, elem_type), field_message(2, dim_fields)]  # TypeProto.Tensor elem_type, shape
    return [field_string(ValueInfoField.NAME, name), field_message(ValueInfoField.TYPE, [field_message(1, tensor)])]


def default_opset(model: list[WireField]) -> int | None:
    """The default-domain (``""`` or ``"ai.onnx"``) opset version of a parsed ``ModelProto``; None if absent."""
    for f in model:
        if f.number == ModelField.OPSET_IMPORT and f.wire_type is WireType.LEN:
            domain, version = "", None
            for g in parse_message(f.payload):
                if g.number == OpsetField.DOMAIN and g.wire_type is WireType.LEN:
                    domain = g.text
                elif g.number == OpsetField.VERSION and g.wire_type is WireType.VARINT:
                    version = g.varint
            if domain in ("", "ai.onnx"):
                return version
    return None


def unique_prefix(names: set[str], base: str) -> str:
    """``base``, with underscores prepended until no name in ``names`` starts with it (generated names
    ``prefix + anything`` then cannot collide with the graph's)."""
    while any(n.startswith(base) for n in names):
        base = "_" + base
    return base
