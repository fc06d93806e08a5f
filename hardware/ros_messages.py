"""ROS 2 message types of the wire and their CDR encoding: one rosbags typestore for the whole project.

The store holds the ROS 2 Jazzy built-ins (``std_msgs``, ``sensor_msgs``, ``geometry_msgs``, ``tf2_msgs``,
...; identical to Humble for every type used here) plus the ``.msg`` files kept in this repository,
registered at import time:

* ``hardware/msg/lbr_fri_idl/msg/*.msg`` — the driver's messages, field layout as in lbr_fri_idl
  (github.com/lbr-stack/lbr_fri_idl; lbr_fri_ros2_stack 2.x): ``LBRJointPositionCommand``, ``LBRState``;
* ``hardware/msg/cautery_msgs/msg/*.msg`` — the project's own messages.

Payloads are CDR with the 4-byte encapsulation header ``00 01 00 00`` (little endian), as rmw/DDS and
zenoh-bridge-ros2dds put them on the wire. Every failure raises :class:`~hardware.errors.MessageError` naming
the type (and, when decoding, the byte length).
"""

from __future__ import annotations

import difflib
import math
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from hardware.arm import N_JOINTS, ConnectionQuality, SessionState
from hardware.errors import MessageError

__all__ = [
    "MsgType",
    "MSG_DIR",
    "typestore",
    "normalize_type",
    "known_types",
    "msg_class",
    "new",
    "encode",
    "decode",
    "msg_definitions",
    "msg_definition",
    "ros2msg_schema",
    "time_msg",
    "time_parts",
    "stamp_seconds",
    "header",
    "joint_position_command",
    "joint_state",
    "validate_lbr_state",
]

MSG_DIR = Path(__file__).with_name("msg")
"""Root of the repository's ``.msg`` files: ``<package>/msg/<Name>.msg``."""


class MsgType(str, Enum):
    """ROS 2 message types spoken on the wire (values are the full ROS 2 type names)."""

    LBR_JOINT_POSITION_COMMAND = "lbr_fri_idl/msg/LBRJointPositionCommand"
    LBR_STATE = "lbr_fri_idl/msg/LBRState"
    JOINT_STATE = "sensor_msgs/msg/JointState"
    CAUTERY_COMMAND = "cautery_msgs/msg/CauteryCommand"
    CAUTERY_STATUS = "cautery_msgs/msg/CauteryStatus"
    ESTOP = "cautery_msgs/msg/EStop"
    SAFETY_EVENT = "cautery_msgs/msg/SafetyEvent"
    TRIAL_EVENT = "cautery_msgs/msg/TrialEvent"
    OPERATOR_ACTION = "cautery_msgs/msg/OperatorAction"
    SIM_TRUTH = "cautery_msgs/msg/SimTruth"
    SIM_CONTROL = "cautery_msgs/msg/SimControl"
    SIM_EVENT = "cautery_msgs/msg/SimEvent"


def _msg_files() -> dict[str, Path]:
    files: dict[str, Path] = {}
    for path in sorted(MSG_DIR.glob("*/msg/*.msg")):
        files[f"{path.parent.parent.name}/msg/{path.stem}"] = path
    return files


def _build_store() -> tuple[Typestore, dict[str, str]]:
    store = get_typestore(Stores.ROS2_JAZZY)
    texts: dict[str, str] = {}
    typs: dict[str, Any] = {}
    for name, path in _msg_files().items():
        text = path.read_text(encoding="utf-8")
        try:
            typs.update(get_types_from_msg(text, name))
        except Exception as e:  # rosbags raises TypesysError on a malformed definition
            raise MessageError(f"message definition {path} ({name}) does not parse: {e}") from e
        texts[name] = text
    try:
        store.register(typs)
    except Exception as e:
        raise MessageError(f"registering {sorted(typs)} in the typestore failed: {e}") from e
    return store, texts


_STORE, _OWN_TEXTS = _build_store()

_missing = [t.value for t in MsgType if t.value not in _STORE.types]
if _missing:  # pragma: no cover - only when a .msg file was deleted
    raise MessageError(f"message types {_missing} are missing from {MSG_DIR}")

_NUMPY_DTYPES: dict[str, type[np.generic]] = {
    "bool": np.bool_,
    "byte": np.uint8,
    "char": np.uint8,
    "int8": np.int8,
    "uint8": np.uint8,
    "int16": np.int16,
    "uint16": np.uint16,
    "int32": np.int32,
    "uint32": np.uint32,
    "int64": np.int64,
    "uint64": np.uint64,
    "float32": np.float32,
    "float64": np.float64,
}


def typestore() -> Typestore:
    """The project's one typestore (built-ins + the repository's ``.msg`` files)."""
    return _STORE


def normalize_type(msg_type: MsgType | str) -> str:
    """Full ROS 2 type name (``pkg/msg/Name``) of ``msg_type``; ``"pkg/Name"`` is accepted too.

    Raises ``MessageError`` for a type that is not in the store, suggesting close names.
    """
    name = msg_type.value if isinstance(msg_type, MsgType) else str(msg_type)
    parts = name.split("/")
    if len(parts) == 2:
        name = f"{parts[0]}/msg/{parts[1]}"
    if name not in _STORE.types:
        close = difflib.get_close_matches(name, list(_STORE.types), n=5)
        raise MessageError(
            f"unknown message type {str(msg_type)!r}; close matches: {close}; "
            f"project types: {[t.value for t in MsgType]}"
        )
    return name


def known_types() -> tuple[str, ...]:
    """Every type name in the store, sorted."""
    return tuple(sorted(_STORE.types))


def msg_class(msg_type: MsgType | str) -> type[Any]:
    """The rosbags dataclass of ``msg_type`` (all fields are required by its constructor; see :func:`new`)."""
    return _STORE.types[normalize_type(msg_type)]


def _default_for(desc: Any) -> Any:
    kind, arg = desc
    if kind == Nodetype.BASE:
        base = arg[0]
        if base == "string":
            return ""
        if base == "bool":
            return False
        if base.startswith("float"):
            return 0.0
        return 0
    if kind == Nodetype.NAME:
        return new(arg)
    (sub_kind, sub_arg), count = arg
    if sub_kind == Nodetype.BASE and sub_arg[0] in _NUMPY_DTYPES:
        n = count if kind == Nodetype.ARRAY else 0
        return np.zeros(n, dtype=_NUMPY_DTYPES[sub_arg[0]])
    if kind == Nodetype.ARRAY:
        return [_default_for((sub_kind, sub_arg)) for _ in range(count)]
    return []


def _coerce(type_name: str, field: str, desc: Any, value: Any) -> Any:
    kind, arg = desc
    if kind not in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        return value
    (sub_kind, sub_arg), count = arg
    if sub_kind == Nodetype.BASE and sub_arg[0] in _NUMPY_DTYPES:
        try:
            value = np.asarray(value, dtype=_NUMPY_DTYPES[sub_arg[0]])
        except (TypeError, ValueError) as e:
            raise MessageError(f"{type_name}.{field}: cannot convert to {sub_arg[0]} array: {e}") from e
        if value.ndim != 1:
            raise MessageError(f"{type_name}.{field}: must be 1-D, got shape {value.shape}")
    if kind == Nodetype.ARRAY and len(value) != count:
        raise MessageError(f"{type_name}.{field}: fixed array needs {count} entries, got {len(value)}")
    if kind == Nodetype.SEQUENCE and count and len(value) > count:
        raise MessageError(
            f"{type_name}.{field}: bounded sequence allows <= {count} entries, got {len(value)}"
        )
    return value


def new(msg_type: MsgType | str, **fields: Any) -> Any:
    """A message of ``msg_type`` with the given fields and ROS defaults for the rest.

    Defaults: 0 / 0.0 / False / "" for scalars, zero-filled numpy arrays for numeric fixed arrays, empty for
    sequences, nested defaults for sub-messages. Numeric arrays are converted to numpy arrays of the field's
    dtype and fixed-array lengths are checked. Unknown field names raise ``MessageError`` listing the valid
    ones.
    """
    name = normalize_type(msg_type)
    defs = _STORE.fielddefs[name][1]
    valid = [f for f, _ in defs]
    unknown = sorted(set(fields) - set(valid))
    if unknown:
        raise MessageError(f"{name}: unknown fields {unknown}; valid fields: {valid}")
    values = {f: _coerce(name, f, desc, fields[f]) if f in fields else _default_for(desc) for f, desc in defs}
    try:
        return _STORE.types[name](**values)
    except (TypeError, ValueError) as e:
        raise MessageError(f"{name}: cannot construct from {sorted(fields)}: {e}") from e


def encode(msg_type: MsgType | str, msg: Any) -> bytes:
    """CDR bytes (little-endian encapsulation ``00 01 00 00`` + payload) of ``msg`` as ``msg_type``."""
    name = normalize_type(msg_type)
    have = getattr(msg, "__msgtype__", None)
    if have != name:
        raise MessageError(f"encode: expected a {name} message, got {type(msg).__name__} ({have})")
    try:
        return bytes(_STORE.serialize_cdr(msg, name, little_endian=True))
    except Exception as e:  # rosbags raises struct.error / TypeError / AttributeError / SerdeError
        raise MessageError(f"encode {name}: a field does not fit its type: {type(e).__name__}: {e}") from e


def decode(msg_type: MsgType | str, data: bytes | bytearray | memoryview) -> Any:
    """The message of ``msg_type`` held by the CDR bytes ``data``.

    Raises ``MessageError`` (naming the type and the byte length) on anything that is not a valid CDR
    encoding of that type; never any other exception.
    """
    name = normalize_type(msg_type)
    try:
        raw = bytes(data)
    except Exception as e:
        raise MessageError(f"decode {name}: payload of type {type(data).__name__} is not bytes-like") from e
    try:
        return _STORE.deserialize_cdr(raw, name)
    except Exception as e:  # SerdeError, and anything a corrupted length could provoke
        raise MessageError(
            f"decode {name}: {len(raw)} bytes are not a valid CDR message: {type(e).__name__}: {e}"
        ) from e


def msg_definitions() -> dict[str, str]:
    """The ``.msg`` text (as kept in the repository, with comments) of each of the repository's types."""
    return dict(_OWN_TEXTS)


def msg_definition(msg_type: MsgType | str) -> str:
    """``.msg`` text of one type: the repository file for ours, the store's generated text for built-ins."""
    name = normalize_type(msg_type)
    if name in _OWN_TEXTS:
        return _OWN_TEXTS[name]
    text, _ = _STORE.generate_msgdef(name, ros_version=2)
    return str(text).split("\n" + "=" * 80 + "\n", 1)[0]


def ros2msg_schema(msg_type: MsgType | str) -> str:
    """The concatenated ``ros2msg`` schema text of ``msg_type`` for MCAP / rosbag2.

    The type's own fields first, then each dependency once, each preceded by a line of 80 ``=`` and a line
    ``MSG: pkg/Name`` (the format mcap-ros2-support and rosbag2 write and Foxglove reads).
    """
    name = normalize_type(msg_type)
    text, _ = _STORE.generate_msgdef(name, ros_version=2)
    return str(text)


def time_parts(t: float) -> tuple[int, int]:
    """(sec, nanosec) of ``t`` seconds since the epoch [s] (t >= 0, finite), as ``builtin_interfaces/Time``
    holds it: whole seconds (int32) and the rounded nanoseconds (< 1e9)."""
    ok = isinstance(t, (int, float, np.integer, np.floating)) and not isinstance(t, (bool, np.bool_))
    if not (ok and math.isfinite(t) and 0.0 <= t < 2.0**31):
        raise MessageError(f"time stamp must be a finite number within [0, 2^31) s, got {t!r}")
    sec = math.floor(t)
    nsec = round((t - sec) * 1e9)
    if nsec >= 1_000_000_000:  # rounds up to the next whole second (t = 5.9999999999 → 6 s, 0 ns) ...
        sec, nsec = (sec + 1, 0) if sec + 1 < 2**31 else (sec, 999_999_999)  # ... inside int32 seconds
    return int(sec), int(nsec)


def time_msg(t: float) -> Any:
    """``builtin_interfaces/msg/Time`` of ``t`` seconds since the epoch [s] (t >= 0, finite)."""
    sec, nsec = time_parts(t)
    return new("builtin_interfaces/msg/Time", sec=sec, nanosec=nsec)


def stamp_seconds(stamp: Any) -> float:
    """Seconds [s] of a ``builtin_interfaces/msg/Time``."""
    return float(stamp.sec) + float(stamp.nanosec) * 1e-9


def header(t: float, frame_id: str = "") -> Any:
    """``std_msgs/msg/Header`` stamped ``t`` [s since the epoch] in ``frame_id``."""
    return new("std_msgs/msg/Header", stamp=time_msg(t), frame_id=frame_id)


def joint_position_command(q: Any) -> Any:
    """``LBRJointPositionCommand`` of joint positions ``q`` [rad], shape (7,), finite."""
    qa = np.asarray(q, dtype=np.float64)
    if qa.shape != (N_JOINTS,) or not np.all(np.isfinite(qa)):
        raise MessageError(f"joint position command must be 7 finite values [rad], got {qa.tolist()}")
    return new(MsgType.LBR_JOINT_POSITION_COMMAND, joint_position=qa)


def joint_state(t: float, names: tuple[str, ...], position: Any, velocity: Any, effort: Any) -> Any:
    """``sensor_msgs/msg/JointState`` at ``t`` [s]: positions [rad], velocities [rad/s], efforts [N m]."""
    return new(
        MsgType.JOINT_STATE,
        header=header(t),
        name=list(names),
        position=position,
        velocity=velocity,
        effort=effort,
    )


LBR_STATE_ARRAYS = (
    "measured_joint_position",
    "measured_torque",
    "commanded_torque",
    "external_torque",
    "ipo_joint_position",
)
"""The joint arrays of ``LBRState``, in their wire order (7 values each)."""
MAX_SAMPLE_TIME = 1.0
"""[s] largest ``LBRState.sample_time`` accepted; FRI offers 1-10 ms, a slow mock may use up to 1 s."""


def check_lbr_state_scalars(
    sample_time: float, tracking: float, session_state: int, connection_quality: int, nano_sec: int
) -> None:
    """The scalar part of the ``LBRState`` contract (shared by the generic and the fixed-layout decoder).

    Raises ``MessageError`` naming the field: ``sample_time`` [s] outside (0, MAX_SAMPLE_TIME], a non-finite
    ``tracking_performance``, an unknown FRI session state or connection quality, ``time_stamp_nano_sec`` ≥ 1e9.
    """
    if not (math.isfinite(sample_time) and 0.0 < sample_time <= MAX_SAMPLE_TIME):
        raise MessageError(f"LBRState.sample_time: must lie in (0, {MAX_SAMPLE_TIME}] s, got {sample_time}")
    if not math.isfinite(tracking):
        raise MessageError(f"LBRState.tracking_performance: must be finite, got {tracking}")
    if session_state not in _SESSION_VALUES:
        raise MessageError(
            f"LBRState.session_state: {session_state} is not an FRI session state; valid: "
            + ", ".join(f"{int(s)} {s.name}" for s in SessionState)
        )
    if connection_quality not in _QUALITY_VALUES:
        raise MessageError(
            f"LBRState.connection_quality: {connection_quality} is not an FRI quality; valid: "
            + ", ".join(f"{int(c)} {c.name}" for c in ConnectionQuality)
        )
    if nano_sec >= 1_000_000_000:
        raise MessageError(f"LBRState.time_stamp_nano_sec: must be < 1e9 ns, got {nano_sec}")


_SESSION_VALUES = frozenset(int(s) for s in SessionState)
_QUALITY_VALUES = frozenset(int(c) for c in ConnectionQuality)


def validate_lbr_state(msg: Any) -> None:
    """Check a decoded ``LBRState`` against its contract; ``MessageError`` naming the field otherwise.

    Contract: every joint array has 7 finite entries [rad] / [N m]; ``sample_time`` finite in (0, 1] s;
    ``tracking_performance`` finite; ``session_state`` a known FRI session state (0..4);
    ``connection_quality`` a known FRI quality (0..3); ``time_stamp_nano_sec`` < 1e9.
    """
    if getattr(msg, "__msgtype__", None) != MsgType.LBR_STATE.value:
        raise MessageError(f"expected an {MsgType.LBR_STATE.value}, got {type(msg).__name__}")
    for f in LBR_STATE_ARRAYS:
        v = np.asarray(getattr(msg, f), dtype=np.float64)
        if v.shape != (N_JOINTS,):
            raise MessageError(f"LBRState.{f}: expected shape (7,), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise MessageError(f"LBRState.{f}: must be finite, got {v.tolist()}")
    check_lbr_state_scalars(
        float(msg.sample_time),
        float(msg.tracking_performance),
        int(msg.session_state),
        int(msg.connection_quality),
        int(msg.time_stamp_nano_sec),
    )
