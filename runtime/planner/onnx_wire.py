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
from dataclasses import dataclass
from enum import IntEnum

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
    "ATTRIBUTE_TYPE_FLOAT",
    "ATTRIBUTE_TYPE_TENSOR",
    "TENSOR_FLOAT",
]

_MAX_VARINT_BYTES = 10


class WireType(IntEnum):
    """Protobuf wire types (3 and 4, groups, are refused)."""

    VARINT = 0
    FIXED64 = 1
    LEN = 2
    FIXED32 = 5


class ModelField(IntEnum):
    """``ModelProto`` field numbers."""

    GRAPH = 7
    OPSET_IMPORT = 8


class GraphField(IntEnum):
    """``GraphProto`` field numbers."""

    NODE = 1
    INITIALIZER = 5
    INPUT = 11
    OUTPUT = 12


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
    T = 5
    TYPE = 20


class TensorField(IntEnum):
    """``TensorProto`` field numbers."""

    DATA_TYPE = 2
    NAME = 8
    RAW_DATA = 9


class OpsetField(IntEnum):
    """``OperatorSetIdProto`` field numbers."""

    DOMAIN = 1
    VERSION = 2


ATTRIBUTE_TYPE_FLOAT = 1
ATTRIBUTE_TYPE_TENSOR = 4
TENSOR_FLOAT = 1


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
            raise PlannerModelError(
                "load", f"protobuf field {self.number} is {self.wire_type.name}, not a varint"
            )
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
            raise PlannerModelError(
                "load", f"protobuf field {self.number} is {self.wire_type.name}, not FIXED32"
            )
        return float(struct.unpack("<f", self.payload)[0])


def _varint(buf: bytes, pos: int) -> tuple[int, int]:
    result = 0
    for i in range(_MAX_VARINT_BYTES):
        if pos + i >= len(buf):
            raise PlannerModelError("load", f"protobuf varint truncated at byte {pos + i} of {len(buf)}")
        b = buf[pos + i]
        result |= (b & 0x7F) << (7 * i)
        if not b & 0x80:
            return result, pos + i + 1
    raise PlannerModelError("load", f"protobuf varint at byte {pos} longer than {_MAX_VARINT_BYTES} bytes")


def parse_message(buf: bytes) -> list[WireField]:
    """The fields of one serialised message, in order (sub-messages are left as bytes).

    Raises:
        PlannerModelError: truncated or malformed bytes, or a group (wire types 3, 4).
    """
    fields: list[WireField] = []
    pos, end = 0, len(buf)
    while pos < end:
        start = pos
        tag, pos = _varint(buf, pos)
        number, wt = tag >> 3, tag & 7
        value: int | bytes
        if wt == WireType.VARINT:
            value, pos = _varint(buf, pos)
        elif wt in (WireType.FIXED64, WireType.FIXED32):
            size = 8 if wt == WireType.FIXED64 else 4
            if pos + size > end:
                raise PlannerModelError("load", f"protobuf field {number} truncated at byte {pos} of {end}")
            value, pos = buf[pos : pos + size], pos + size
        elif wt == WireType.LEN:
            size, pos = _varint(buf, pos)
            if pos + size > end:
                raise PlannerModelError(
                    "load",
                    f"protobuf field {number} claims {size} bytes at byte {pos}, only {end - pos} left",
                )
            value, pos = buf[pos : pos + size], pos + size
        else:
            raise PlannerModelError(
                "load", f"protobuf wire type {wt} at byte {start} (field {number}); valid: 0, 1, 2, 5"
            )
        fields.append(WireField(number, WireType(wt), value, buf[start:pos]))
    return fields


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
