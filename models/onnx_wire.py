"""Reading ONNX model bytes at the protobuf wire level (no ``onnx`` package: the runtime has onnxruntime only).

A serialised message is a sequence of fields: ``tag = (number << 3) | wire type`` followed by a varint (type 0),
8 bytes (type 1), a varint length and that many bytes (type 2: strings, bytes, sub-messages, packed arrays) or
4 bytes (type 5). Deprecated groups (types 3 and 4) are refused. :func:`iter_fields` is the one reader of that
format in the project (the planner's graph rewrite, :mod:`runtime.planner.onnx_wire`, builds on it).

:func:`external_tensors` finds every tensor of a model that keeps its values in a file outside the model
(``TensorProto.data_location = EXTERNAL``): a stack refuses such a file, because its manifest hashes the
model's bytes only and onnxruntime, given those bytes, reads the weights from the working directory.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from enum import IntEnum

from models.errors import ModelWireError

__all__ = ["WireType", "RawField", "iter_fields", "ExternalTensor", "external_tensors"]

_MAX_VARINT_BYTES = 10


class WireType(IntEnum):
    """Protobuf wire types (3 and 4, groups, are refused)."""

    VARINT = 0
    FIXED64 = 1
    LEN = 2
    FIXED32 = 5


@dataclass(frozen=True)
class RawField:
    """One field as read: its number, wire type, value (int for a varint, else the payload bytes) and its span
    ``[start, end)`` in the message's bytes (tag included)."""

    number: int
    wire_type: WireType
    value: int | bytes
    start: int
    end: int


def _varint(buf: bytes, pos: int) -> tuple[int, int]:
    result = 0
    for i in range(_MAX_VARINT_BYTES):
        if pos + i >= len(buf):
            raise ModelWireError(f"protobuf varint truncated at byte {pos + i} of {len(buf)}")
        b = buf[pos + i]
        result |= (b & 0x7F) << (7 * i)
        if not b & 0x80:
            return result, pos + i + 1
    raise ModelWireError(f"protobuf varint at byte {pos} longer than {_MAX_VARINT_BYTES} bytes")


def iter_fields(buf: bytes) -> Iterator[RawField]:
    """The fields of one serialised message, in order (sub-messages are left as bytes).

    Raises:
        ModelWireError: truncated or malformed bytes, a field number 0, or a group (wire types 3, 4).
    """
    pos, end = 0, len(buf)
    while pos < end:
        start = pos
        tag, pos = _varint(buf, pos)
        number, wt = tag >> 3, tag & 7
        if number < 1:
            raise ModelWireError(f"protobuf field number {number} at byte {start}; valid: >= 1")
        value: int | bytes
        if wt == WireType.VARINT:
            value, pos = _varint(buf, pos)
        elif wt in (WireType.FIXED64, WireType.FIXED32):
            size = 8 if wt == WireType.FIXED64 else 4
            if pos + size > end:
                raise ModelWireError(f"protobuf field {number} truncated at byte {pos} of {end}")
            value, pos = buf[pos : pos + size], pos + size
        elif wt == WireType.LEN:
            size, pos = _varint(buf, pos)
            if pos + size > end:
                raise ModelWireError(
                    f"protobuf field {number} claims {size} bytes at byte {pos}, only {end - pos} left"
                )
            value, pos = buf[pos : pos + size], pos + size
        else:
            raise ModelWireError(f"protobuf wire type {wt} at byte {start} (field {number}); valid: 0, 1, 2, 5")
        yield RawField(number, WireType(wt), value, start, pos)


# --- where tensors live in onnx.proto (field numbers of the messages that can hold a TensorProto) ----------
_MODEL_GRAPH, _MODEL_TRAINING_INFO, _MODEL_FUNCTIONS = 7, 20, 25
_TRAINING_INITIALIZATION, _TRAINING_ALGORITHM = 1, 2
_FUNCTION_NODE, _FUNCTION_ATTRIBUTE_PROTO = 7, 11
_GRAPH_NODE, _GRAPH_INITIALIZER, _GRAPH_SPARSE_INITIALIZER = 1, 5, 15
_NODE_ATTRIBUTE = 5
_ATTR_T, _ATTR_G, _ATTR_TENSORS, _ATTR_GRAPHS, _ATTR_SPARSE_TENSOR, _ATTR_SPARSE_TENSORS = 5, 6, 10, 11, 22, 23
_SPARSE_VALUES, _SPARSE_INDICES = 1, 2
_TENSOR_NAME, _TENSOR_EXTERNAL_DATA, _TENSOR_DATA_LOCATION = 8, 13, 14
_ENTRY_KEY, _ENTRY_VALUE = 1, 2
_DATA_LOCATION_EXTERNAL = 1
_MAX_DEPTH = 64  # nested graphs (If / Loop bodies) deeper than this are refused, not recursed into


@dataclass(frozen=True)
class ExternalTensor:
    """A tensor whose values are outside the model bytes.

    Attributes:
        name: the tensor's name ("" when it has none).
        location: the file it names (its ``external_data`` entry ``location``; "" when absent).
        where: the path of messages that hold it, e.g. ``graph.initializer``.
    """

    name: str
    location: str
    where: str


def _len_fields(buf: bytes) -> Iterator[tuple[int, bytes]]:
    """(number, payload) of the length-delimited fields of ``buf`` (sub-messages, strings, bytes)."""
    for f in iter_fields(buf):
        if isinstance(f.value, bytes) and f.wire_type is WireType.LEN:
            yield f.number, f.value


def _text(b: bytes) -> str:
    return b.decode("utf-8", errors="replace")


def _tensor(buf: bytes, where: str, out: list[ExternalTensor]) -> None:
    name, location, external = "", "", False
    for f in iter_fields(buf):
        if f.number == _TENSOR_NAME and isinstance(f.value, bytes):
            name = _text(f.value)
        elif f.number == _TENSOR_DATA_LOCATION and f.value == _DATA_LOCATION_EXTERNAL:
            external = True
        elif f.number == _TENSOR_EXTERNAL_DATA and isinstance(f.value, bytes):
            external = True  # an entry alone names an outside file, whatever data_location says
            entry = dict(_len_fields(f.value))
            if _text(entry.get(_ENTRY_KEY, b"")) == "location":
                location = _text(entry.get(_ENTRY_VALUE, b""))
    if external:
        out.append(ExternalTensor(name, location, where))


def _sparse(buf: bytes, where: str, out: list[ExternalTensor]) -> None:
    for number, payload in _len_fields(buf):
        if number in (_SPARSE_VALUES, _SPARSE_INDICES):
            _tensor(payload, where, out)


def _depth_check(depth: int, where: str) -> None:
    if depth > _MAX_DEPTH:
        raise ModelWireError(f"graphs nested deeper than {_MAX_DEPTH} levels at {where}")


def _attribute(buf: bytes, where: str, out: list[ExternalTensor], depth: int) -> None:
    for number, payload in _len_fields(buf):
        if number in (_ATTR_T, _ATTR_TENSORS):
            _tensor(payload, f"{where}.tensor", out)
        elif number in (_ATTR_SPARSE_TENSOR, _ATTR_SPARSE_TENSORS):
            _sparse(payload, f"{where}.sparse_tensor", out)
        elif number in (_ATTR_G, _ATTR_GRAPHS):
            _graph(payload, f"{where}.graph", out, depth + 1)


def _node(buf: bytes, where: str, out: list[ExternalTensor], depth: int) -> None:
    for number, payload in _len_fields(buf):
        if number == _NODE_ATTRIBUTE:
            _attribute(payload, f"{where}.attribute", out, depth)


def _graph(buf: bytes, where: str, out: list[ExternalTensor], depth: int) -> None:
    _depth_check(depth, where)
    for number, payload in _len_fields(buf):
        if number == _GRAPH_INITIALIZER:
            _tensor(payload, f"{where}.initializer", out)
        elif number == _GRAPH_SPARSE_INITIALIZER:
            _sparse(payload, f"{where}.sparse_initializer", out)
        elif number == _GRAPH_NODE:
            _node(payload, f"{where}.node", out, depth)


def external_tensors(model: bytes) -> tuple[ExternalTensor, ...]:
    """Every tensor of the serialised ``ModelProto`` ``model`` whose values are stored outside it: graph
    initializers (dense and sparse), constant tensors in node attributes, and those of nested graphs (``If`` /
    ``Loop`` bodies), of functions and of training info.

    Raises:
        ModelWireError: the bytes are not a well-formed protobuf message.
    """
    out: list[ExternalTensor] = []
    for number, payload in _len_fields(model):
        if number == _MODEL_GRAPH:
            _graph(payload, "graph", out, 0)
        elif number == _MODEL_TRAINING_INFO:
            for inner, sub in _len_fields(payload):
                if inner in (_TRAINING_INITIALIZATION, _TRAINING_ALGORITHM):
                    _graph(sub, "training_info.graph", out, 1)
        elif number == _MODEL_FUNCTIONS:
            for inner, sub in _len_fields(payload):
                if inner == _FUNCTION_NODE:
                    _node(sub, "functions.node", out, 1)
                elif inner == _FUNCTION_ATTRIBUTE_PROTO:
                    _attribute(sub, "functions.attribute", out, 1)
    return tuple(out)
