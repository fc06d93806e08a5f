"""numpy ↔ ROS 2 messages of the trial log: one builder per logged kind, and its exact inverse.

Builders validate their inputs (shape, dtype, finiteness; :class:`~runtime.trial_log.errors.InvalidLogInput`
naming the argument, what was found and what is expected) and COPY every array, so a caller may reuse its
buffers as soon as the builder returns. Times are seconds [s] (``t``), turned into ``builtin_interfaces/Time``
by :func:`hardware.ros_messages.time_msg` (rounded to the nanosecond).

Exactness: the depth image (uint16), intrinsics (float64), clouds (float32), rollouts and step rewards
(float32, refused when float32 cannot hold the values exactly), returns and deltas (float64) and paths
(float64) come back bit for bit through CDR. Transforms go through a quaternion (``/tf`` is for viewers).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from enum import Enum
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from hardware.camera import CameraIntrinsics, DepthFrame
from hardware.errors import HardwareError
from hardware.robot_description import JOINT_NAMES
from hardware.ros_messages import MsgType, header, new, time_msg
from runtime.trial_log.errors import InvalidLogInput
from runtime.trial_log.topics import Frame

__all__ = [
    "UINT64_MAX",
    "stamp_ns",
    "depth_image_msg",
    "camera_info_msg",
    "depth_frame_info_msg",
    "depth_frame_from_msgs",
    "intrinsics_from_camera_info",
    "pointcloud_msg",
    "points_from_pointcloud",
    "transform_msg",
    "transforms_msg",
    "matrix_from_transform",
    "pose_msg",
    "path_msg",
    "positions_from_path",
    "joint_state_msg",
    "joint_command_msg",
    "rollouts_msg",
    "gate_msg",
    "plan_summary_msg",
    "settings_json",
    "trial_event_msg",
    "operator_action_msg",
    "safety_event_msg",
    "cautery_status_msg",
]

UINT64_MAX = 2**64 - 1
_RIGID_TOL = 1e-6
_FLOAT32 = 7  # sensor_msgs/PointField.FLOAT32
_ROS_PLUMB_BOB = ("none", "brown_conrady")  # RealSense models that ROS calls plumb_bob (5 coefficients)

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]


# -- validation helpers ---------------------------------------------------------------------------------
def _real_array(name: str, value: Any, shape: tuple[int | None, ...], unit: str) -> npt.NDArray[Any]:
    """``value`` as a real numpy array of ``shape`` (None: any length), every entry finite."""
    dims = ["N" if s is None else str(s) for s in shape]
    expected = f"shape ({', '.join(dims)}{',' if len(dims) == 1 else ''}) finite {unit}".rstrip()
    try:
        a = np.asarray(value)
    except Exception as e:  # ragged nested sequences and the like
        raise InvalidLogInput(name, f"not an array ({e})", expected) from e
    if a.dtype.kind not in "fiu":
        raise InvalidLogInput(name, f"dtype {a.dtype}", f"a real dtype, {expected}")
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape, strict=True)):
        raise InvalidLogInput(name, f"shape {a.shape}", expected)
    if a.dtype.kind == "f":
        bad = ~np.isfinite(a)
        if bad.any():
            first = np.argwhere(bad)[0].tolist()
            raise InvalidLogInput(
                name, f"{int(bad.sum())} NaN/inf value(s), first at index {first}", expected
            )
    return a


def _exact_float32(name: str, a: npt.NDArray[Any]) -> F32:
    """``a`` as a C-contiguous float32 copy; refused when float32 cannot hold its values exactly."""
    out = np.array(a, dtype=np.float32, order="C", copy=True)
    if a.dtype != np.float32 and not np.array_equal(out.astype(a.dtype), a):
        raise InvalidLogInput(
            name,
            f"dtype {a.dtype} values that float32 cannot hold exactly",
            "float32 values (logged bit for bit)",
        )
    return out


def _int_in(name: str, v: Any, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= int(v) <= hi:
        raise InvalidLogInput(name, repr(v), f"an int within [{lo}, {hi}]")
    return int(v)


def _finite(name: str, v: Any, unit: str, allow_nan: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise InvalidLogInput(name, repr(v), f"a finite number {unit}")
    f = float(v)
    if math.isnan(f) and allow_nan:
        return f
    if not math.isfinite(f):
        raise InvalidLogInput(name, repr(v), f"a finite number {unit}")
    return f


def _text(name: str, v: Any) -> str:
    if isinstance(v, Enum):
        v = v.value
    if not isinstance(v, str):
        raise InvalidLogInput(name, repr(v), "a string (or a str Enum)")
    return v


def _header(t: float, frame_id: str) -> Any:
    _finite("t", t, "[s]")
    try:
        return header(float(t), _text("frame_id", frame_id))
    except HardwareError as e:
        raise InvalidLogInput("t", repr(t), "a time within [0, 2^31) s") from e


def _time(name: str, t: float) -> Any:
    _finite(name, t, "[s]")
    try:
        return time_msg(float(t))
    except HardwareError as e:
        raise InvalidLogInput(name, repr(t), "a time within [0, 2^31) s") from e


def stamp_ns(stamp: Any) -> int:
    """Nanoseconds of a ``builtin_interfaces/Time`` (exact: ``sec * 10^9 + nanosec``)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


# -- camera ---------------------------------------------------------------------------------------------
def depth_image_msg(frame: DepthFrame, frame_id: str = Frame.CAMERA.value) -> Any:
    """``sensor_msgs/Image`` of a depth frame: encoding ``16UC1``, little endian, raw depth units.

    Args:
        frame: the depth frame (depth shape (H, W) uint16; × ``depth_scale`` gives [m]).
        frame_id: the camera's frame id.
    """
    if not isinstance(frame, DepthFrame):
        raise InvalidLogInput("frame", type(frame).__name__, "a hardware.camera.DepthFrame")
    d = np.ascontiguousarray(frame.depth, dtype="<u2")
    h, w = d.shape
    return new(
        "sensor_msgs/msg/Image",
        header=_header(frame.timestamp, frame_id),
        height=h,
        width=w,
        encoding="16UC1",
        is_bigendian=0,
        step=2 * w,
        data=np.frombuffer(d.tobytes(), dtype=np.uint8).copy(),
    )


def camera_info_msg(intrinsics: CameraIntrinsics, t: float, frame_id: str = Frame.CAMERA.value) -> Any:
    """``sensor_msgs/CameraInfo`` of pinhole intrinsics [px] at time ``t`` [s].

    ``k`` = [fx 0 ppx; 0 fy ppy; 0 0 1], ``p`` = [K | 0], ``r`` = identity, ``d`` the five coefficients;
    ``distortion_model`` is ROS's ``plumb_bob`` for RealSense ``none``/``brown_conrady``, else the driver's
    name (the driver's own name is kept exactly in :func:`depth_frame_info_msg`).
    """
    if not isinstance(intrinsics, CameraIntrinsics):
        raise InvalidLogInput("intrinsics", type(intrinsics).__name__, "a hardware.camera.CameraIntrinsics")
    i = intrinsics
    k = np.array([i.fx, 0.0, i.ppx, 0.0, i.fy, i.ppy, 0.0, 0.0, 1.0], dtype=np.float64)
    p = np.array([i.fx, 0.0, i.ppx, 0.0, 0.0, i.fy, i.ppy, 0.0, 0.0, 0.0, 1.0, 0.0], dtype=np.float64)
    model = "plumb_bob" if i.model in _ROS_PLUMB_BOB else i.model
    return new(
        "sensor_msgs/msg/CameraInfo",
        header=_header(t, frame_id),
        height=i.height,
        width=i.width,
        distortion_model=model,
        d=np.asarray(i.coeffs, dtype=np.float64),
        k=k,
        r=np.eye(3).ravel(),
        p=p,
    )


def depth_frame_info_msg(frame: DepthFrame, frame_id: str = Frame.CAMERA.value) -> Any:
    """``cautery_msgs/DepthFrameInfo``: depth scale [m/unit], exact timestamp [s], counters, meta."""
    if not isinstance(frame, DepthFrame):
        raise InvalidLogInput("frame", type(frame).__name__, "a hardware.camera.DepthFrame")
    keys = sorted(frame.meta)
    values = [_finite(f"frame.meta[{k!r}]", frame.meta[k], "") for k in keys]
    return new(
        "cautery_msgs/msg/DepthFrameInfo",
        header=_header(frame.timestamp, frame_id),
        timestamp=float(frame.timestamp),
        depth_scale=float(frame.depth_scale),
        frame_number=_int_in("frame.frame_number", frame.frame_number, 0, UINT64_MAX),
        serial=frame.serial,
        intrinsics_model=frame.intrinsics.model,
        meta_keys=keys,
        meta_values=np.asarray(values, dtype=np.float64),
    )


def intrinsics_from_camera_info(info: Any, model: str | None = None) -> CameraIntrinsics:
    """The :class:`CameraIntrinsics` a ``CameraInfo`` holds (``model``: the driver's name, if known)."""
    k = np.asarray(info.k, dtype=np.float64)
    d = np.asarray(info.d, dtype=np.float64)
    if d.shape != (5,):
        raise InvalidLogInput("camera_info.d", f"{d.size} coefficients", "5 distortion coefficients")
    name = model if model is not None else ("none" if not d.any() else "brown_conrady")
    coeffs = (float(d[0]), float(d[1]), float(d[2]), float(d[3]), float(d[4]))
    try:
        return CameraIntrinsics(
            width=int(info.width),
            height=int(info.height),
            fx=float(k[0]),
            fy=float(k[4]),
            ppx=float(k[2]),
            ppy=float(k[5]),
            model=name,
            coeffs=coeffs,
        )
    except HardwareError as e:
        raise InvalidLogInput("camera_info", str(e), "valid intrinsics") from e


def depth_frame_from_msgs(image: Any, info: Any, frame_info: Any) -> DepthFrame:
    """The exact :class:`DepthFrame` logged as ``Image`` + ``CameraInfo`` + ``DepthFrameInfo``."""
    if image.encoding != "16UC1" or int(image.is_bigendian) != 0:
        raise InvalidLogInput(
            "image", f"encoding {image.encoding!r} big endian {image.is_bigendian}", "16UC1 little endian"
        )
    h, w = int(image.height), int(image.width)
    raw = np.asarray(image.data, dtype=np.uint8)
    if int(image.step) != 2 * w or raw.size != 2 * w * h:
        raise InvalidLogInput(
            "image", f"{raw.size} bytes, step {image.step}", f"{2 * w * h} bytes, step {2 * w}"
        )
    depth = raw.view("<u2").reshape(h, w).astype(np.uint16)
    intr = intrinsics_from_camera_info(info, model=str(frame_info.intrinsics_model))
    if len(frame_info.meta_keys) != len(frame_info.meta_values):
        raise InvalidLogInput(
            "frame_info.meta",
            f"{len(frame_info.meta_keys)} keys, {len(frame_info.meta_values)} values",
            "one value per key",
        )
    meta = {str(k): float(v) for k, v in zip(frame_info.meta_keys, frame_info.meta_values, strict=True)}
    try:
        return DepthFrame(
            depth=depth,
            depth_scale=float(frame_info.depth_scale),
            intrinsics=intr,
            timestamp=float(frame_info.timestamp),
            frame_number=int(frame_info.frame_number),
            serial=str(frame_info.serial),
            meta=meta,
        )
    except HardwareError as e:
        raise InvalidLogInput("depth frame", str(e), "a valid depth frame") from e


# -- clouds ---------------------------------------------------------------------------------------------
def pointcloud_msg(points: npt.ArrayLike, t: float, frame_id: str = Frame.TASK.value) -> Any:
    """``sensor_msgs/PointCloud2`` of ``points`` [m], shape (N, 3), N >= 0, finite, in ``frame_id``.

    Fields ``x``, ``y``, ``z`` FLOAT32 at offsets 0, 4, 8 (point_step 12), height 1, width N, little endian,
    dense; the points keep their order (the planner's cloud is in farthest-point order). float64 input is
    rounded to float32 (0.06 µm at 1 m).
    """
    a = _real_array("points", points, (None, 3), "[m]")
    p = np.ascontiguousarray(a, dtype="<f4")
    n = int(p.shape[0])
    fields = [new("sensor_msgs/msg/PointField", name=c, offset=4 * j, datatype=_FLOAT32, count=1)
              for j, c in enumerate("xyz")]  # fmt: skip
    return new(
        "sensor_msgs/msg/PointCloud2",
        header=_header(t, frame_id),
        height=1,
        width=n,
        fields=fields,
        is_bigendian=False,
        point_step=12,
        row_step=12 * n,
        data=np.frombuffer(p.tobytes(), dtype=np.uint8).copy(),
        is_dense=True,
    )


def points_from_pointcloud(msg: Any) -> F32:
    """The (N, 3) float32 points [m] of a ``PointCloud2`` with float32 ``x, y, z`` fields (any point_step)."""
    offsets: dict[str, int] = {}
    for f in msg.fields:
        if f.name in ("x", "y", "z"):
            if int(f.datatype) != _FLOAT32 or int(f.count) != 1:
                raise InvalidLogInput(f"PointCloud2 field {f.name}", f"datatype {f.datatype}", "FLOAT32 (7)")
            offsets[f.name] = int(f.offset)
    if sorted(offsets) != ["x", "y", "z"]:
        raise InvalidLogInput("PointCloud2 fields", str(sorted(offsets)), "x, y and z")
    if bool(msg.is_bigendian):
        raise InvalidLogInput("PointCloud2", "big endian", "little endian")
    n = int(msg.width) * int(msg.height)
    step = int(msg.point_step)
    for c in "xyz":
        if not 0 <= offsets[c] <= step - 4:
            raise InvalidLogInput(
                f"PointCloud2 field {c}",
                f"offset {offsets[c]} with point_step {step}",
                "a 4-byte field inside the point",
            )
    o = sorted(offsets.values())
    if o[1] - o[0] < 4 or o[2] - o[1] < 4:
        raise InvalidLogInput("PointCloud2 fields", f"offsets {offsets}", "x, y, z in 4-byte fields, not overlapping")
    raw = np.asarray(msg.data, dtype=np.uint8)
    if raw.size < n * step:
        raise InvalidLogInput("PointCloud2 data", f"{raw.size} bytes", f"{n * step} bytes ({n} points)")
    dt = np.dtype({"names": ["x", "y", "z"], "formats": ["<f4"] * 3,
                   "offsets": [offsets["x"], offsets["y"], offsets["z"]], "itemsize": step})  # fmt: skip
    rec = np.frombuffer(raw[: n * step].tobytes(), dtype=dt)
    return np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float32)


# -- frames ---------------------------------------------------------------------------------------------
def _rigid(name: str, T: npt.ArrayLike) -> F64:
    M = _real_array(name, T, (4, 4), "[m]").astype(np.float64)
    R = M[:3, :3]
    if not np.allclose(M[3], [0.0, 0.0, 0.0, 1.0], atol=0.0):
        raise InvalidLogInput(
            name, f"last row {M[3].tolist()}", "a rigid transform with last row [0, 0, 0, 1]"
        )
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > _RIGID_TOL or np.linalg.det(R) <= 0.0:
        raise InvalidLogInput(
            name, f"rotation part off orthonormal by {err:.2e} (det {np.linalg.det(R):.6f})",
            f"a proper rotation (R^T R = I within {_RIGID_TOL}, det +1)",
        )  # fmt: skip
    return M


def _quaternion(R: F64) -> Any:
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return new("geometry_msgs/msg/Quaternion", x=float(x), y=float(y), z=float(z), w=float(w))


def transform_msg(t: float, parent: str, child: str, T_parent_child: npt.ArrayLike) -> Any:
    """``geometry_msgs/TransformStamped`` of ``T_parent_child``, shape (4, 4) [m] (child → parent)."""
    M = _rigid(f"T_{parent}_{child}", T_parent_child)
    return new(
        "geometry_msgs/msg/TransformStamped",
        header=_header(t, parent),
        child_frame_id=_text("child", child),
        transform=new(
            "geometry_msgs/msg/Transform",
            translation=new(
                "geometry_msgs/msg/Vector3", x=float(M[0, 3]), y=float(M[1, 3]), z=float(M[2, 3])
            ),
            rotation=_quaternion(M[:3, :3]),
        ),
    )


def transforms_msg(t: float, transforms: Sequence[tuple[str, str, npt.ArrayLike]]) -> Any:
    """``tf2_msgs/TFMessage`` of ``(parent, child, T_parent_child (4, 4) [m])`` triples stamped ``t`` [s]."""
    if isinstance(transforms, (str, bytes)) or not isinstance(transforms, Sequence) or not transforms:
        raise InvalidLogInput("transforms", repr(transforms), "a non-empty sequence of (parent, child, T)")
    out = []
    for i, item in enumerate(transforms):
        if not (isinstance(item, tuple) and len(item) == 3):
            raise InvalidLogInput(f"transforms[{i}]", repr(item)[:80], "a (parent, child, T (4, 4)) tuple")
        out.append(transform_msg(t, item[0], item[1], item[2]))
    return new("tf2_msgs/msg/TFMessage", transforms=out)


def matrix_from_transform(msg: Any) -> F64:
    """The (4, 4) matrix [m] of a ``TransformStamped`` or ``Transform`` (parent ← child)."""
    tr = getattr(msg, "transform", msg)
    q = tr.rotation
    M = np.eye(4)
    M[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    M[:3, 3] = [tr.translation.x, tr.translation.y, tr.translation.z]
    return M


def pose_msg(t: float, T_frame_tcp: npt.ArrayLike, frame_id: str = Frame.BASE.value) -> Any:
    """``geometry_msgs/PoseStamped`` of a pose (4, 4) [m] expressed in ``frame_id``."""
    M = _rigid("pose", T_frame_tcp)
    return new(
        "geometry_msgs/msg/PoseStamped",
        header=_header(t, frame_id),
        pose=new(
            "geometry_msgs/msg/Pose",
            position=new("geometry_msgs/msg/Point", x=float(M[0, 3]), y=float(M[1, 3]), z=float(M[2, 3])),
            orientation=_quaternion(M[:3, :3]),
        ),
    )


def path_msg(positions: npt.ArrayLike, t: float, frame_id: str = Frame.TASK.value) -> Any:
    """``nav_msgs/Path`` through ``positions`` [m], shape (K >= 1, 3), exact float64, no orientations."""
    P = _real_array("positions", positions, (None, 3), "[m]").astype(np.float64)
    if P.shape[0] < 1:
        raise InvalidLogInput("positions", "shape (0, 3)", "at least one waypoint, shape (K >= 1, 3)")
    h = _header(t, frame_id)
    ident = new("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0)
    poses = [
        new(
            "geometry_msgs/msg/PoseStamped",
            header=h,
            pose=new(
                "geometry_msgs/msg/Pose",
                position=new("geometry_msgs/msg/Point", x=float(p[0]), y=float(p[1]), z=float(p[2])),
                orientation=ident,
            ),
        )
        for p in P
    ]
    return new("nav_msgs/msg/Path", header=h, poses=poses)


def positions_from_path(msg: Any) -> F64:
    """The (K, 3) float64 positions [m] of a ``nav_msgs/Path``."""
    return np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in msg.poses],
                    dtype=np.float64).reshape(-1, 3)  # fmt: skip


# -- arm ------------------------------------------------------------------------------------------------
def joint_state_msg(
    t: float,
    position: npt.ArrayLike,
    velocity: npt.ArrayLike | None = None,
    effort: npt.ArrayLike | None = None,
    names: Sequence[str] = JOINT_NAMES,
) -> Any:
    """``sensor_msgs/JointState`` at ``t`` [s]: positions [rad] shape (7,), velocities [rad/s], efforts [N m].

    ``velocity``/``effort`` None are logged empty (ROS's "not reported").
    """
    n = len(names)
    q = _real_array("position", position, (n,), "[rad]").astype(np.float64)
    dq = np.zeros(0) if velocity is None else _real_array("velocity", velocity, (n,), "[rad/s]")
    tau = np.zeros(0) if effort is None else _real_array("effort", effort, (n,), "[N m]")
    return new(
        MsgType.JOINT_STATE,
        header=_header(t, ""),
        name=[_text("names", s) for s in names],
        position=q,
        velocity=np.asarray(dq, dtype=np.float64),
        effort=np.asarray(tau, dtype=np.float64),
    )


def joint_command_msg(q: npt.ArrayLike) -> Any:
    """``lbr_fri_idl/LBRJointPositionCommand`` of joint positions [rad], shape (7,) (it has no header)."""
    a = _real_array("q", q, (7,), "[rad]").astype(np.float64)
    return new(MsgType.LBR_JOINT_POSITION_COMMAND, joint_position=a)


# -- planner --------------------------------------------------------------------------------------------
def rollouts_msg(
    t: float,
    plan_id: str,
    seed: int,
    rollouts: npt.ArrayLike,
    returns: npt.ArrayLike,
    chosen: int,
    truncation_index: int | None,
    mean_deltas: npt.ArrayLike,
    std_deltas: npt.ArrayLike,
    status: str | Enum,
    step_rewards: npt.ArrayLike | None = None,
    frame_id: str = Frame.TASK.value,
) -> Any:
    """``cautery_msgs/Rollouts`` of one plan, exact.

    Args:
        t: time of the plan [s].
        plan_id: links the plan's messages.
        seed: the plan's noise seed, within [0, 2^64).
        rollouts: positions [m], shape (N, T + 1, 3), task frame, float32 (or values float32 holds exactly).
        returns: normalised learned returns, shape (N,), finite.
        chosen: index of the chosen rollout in [0, N).
        truncation_index: k in [1, T] (waypoints 0..k), or None when nothing is executed.
        mean_deltas, std_deltas: convergence curves of the chosen rollout [m], shape (T,), finite, >= 0.
        status: the planner's outcome (``"planned"`` ...).
        step_rewards: learned reward of each position, shape (N, T + 1) (float32 exact), or None.
    """
    R = _real_array("rollouts", rollouts, (None, None, 3), "[m]")
    n, p = int(R.shape[0]), int(R.shape[1])
    if n < 1 or p < 2:
        raise InvalidLogInput("rollouts", f"shape {R.shape}", "shape (N >= 1, T + 1 >= 2, 3)")
    pos = _exact_float32("rollouts", R)
    rew = np.zeros(0, dtype=np.float32)
    if step_rewards is not None:
        rew = _exact_float32("step_rewards", _real_array("step_rewards", step_rewards, (n, p), "")).ravel()
    ret = _real_array("returns", returns, (n,), "").astype(np.float64)
    dm = _real_array("mean_deltas", mean_deltas, (p - 1,), "[m]").astype(np.float64)
    ds = _real_array("std_deltas", std_deltas, (p - 1,), "[m]").astype(np.float64)
    for name, d in (("mean_deltas", dm), ("std_deltas", ds)):
        if (d < 0).any():
            raise InvalidLogInput(name, f"negative entry {float(d.min())}", "norms >= 0 [m]")
    k = -1 if truncation_index is None else _int_in("truncation_index", truncation_index, 1, p - 1)
    return new(
        "cautery_msgs/msg/Rollouts",
        header=_header(t, frame_id),
        plan_id=_text("plan_id", plan_id),
        seed=_int_in("seed", seed, 0, UINT64_MAX),
        n_rollouts=n,
        n_points=p,
        positions=pos.ravel(),
        step_rewards=rew,
        returns=ret,
        chosen=_int_in("chosen", chosen, 0, n - 1),
        truncation_index=k,
        mean_deltas=dm,
        std_deltas=ds,
        status=_text("status", status),
    )


def gate_msg(
    t: float,
    plan_id: str,
    score: float,
    threshold: float,
    accepted: bool,
    mode: str | Enum,
    refuses: bool,
) -> Any:
    """``cautery_msgs/GateResult``: Chamfer ``score`` [m²] (NaN allowed: a misbehaving model is logged as
    such), ``threshold`` [m²] finite > 0, the verdict and whether it was enforced."""
    s = _finite("score", score, "[m²] (or NaN)", allow_nan=True)
    th = _finite("threshold", threshold, "[m²]")
    if th <= 0.0:
        raise InvalidLogInput("threshold", repr(threshold), "a finite threshold > 0 [m²]")
    for name, b in (("accepted", accepted), ("refuses", refuses)):
        if not isinstance(b, (bool, np.bool_)):
            raise InvalidLogInput(name, repr(b), "a bool")
    if bool(accepted) and not s <= th:
        raise InvalidLogInput(
            "accepted", f"True with score {s} > threshold {th}", "accepted only if score <= threshold"
        )
    return new(
        "cautery_msgs/msg/GateResult",
        header=_header(t, Frame.TASK.value),
        plan_id=_text("plan_id", plan_id),
        score=s,
        threshold=th,
        accepted=bool(accepted),
        mode=_text("mode", mode),
        refuses=bool(refuses),
    )


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Enum):
        return _jsonable(obj.value)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if obj is None or isinstance(obj, (str, int, float, bool)):
        return obj
    raise InvalidLogInput(
        "settings", f"a value of type {type(obj).__name__}", "dataclasses/enums/JSON values"
    )


def settings_json(settings: Any) -> str:
    """Canonical JSON (sorted keys) of a settings object: a dataclass (nested, enums by value), a mapping, or
    a JSON string (re-serialised canonically). Floats keep their exact repr."""
    if isinstance(settings, str):
        try:
            settings = json.loads(settings)
        except json.JSONDecodeError as e:
            raise InvalidLogInput("settings", f"invalid JSON ({e})", "a JSON object") from e
    return json.dumps(_jsonable(settings), sort_keys=True, allow_nan=True)


def plan_summary_msg(
    t: float,
    plan_id: str,
    status: str | Enum,
    seed: int,
    n_rollouts: int,
    horizon: int,
    chosen: int,
    truncation_index: int | None,
    predicted_return: float,
    end_point: npt.ArrayLike | None,
    input_stamp: float,
    model_hashes: Mapping[str, str],
    settings: Any,
    planning_time: float,
    distance_from_tool: float | None = None,
) -> Any:
    """``cautery_msgs/PlanSummary`` of one plan.

    Args:
        t: time of the plan [s].
        end_point: position k [m], shape (3,), task frame (None when nothing is executed).
        input_stamp: timestamp [s] of the cloud/depth frame planned on (as in their headers).
        model_hashes: ``{role: sha256 hex}`` of the stack that planned.
        settings: the planner settings (dataclass, mapping or JSON; see :func:`settings_json`).
        planning_time: wall time of the plan [s], >= 0.
        distance_from_tool: tool tip to ``end_point`` [m], or None when unknown (logged NaN).
    """
    n = _int_in("n_rollouts", n_rollouts, 1, 2**32 - 1)
    T = _int_in("horizon", horizon, 1, 2**32 - 2)
    k = -1 if truncation_index is None else _int_in("truncation_index", truncation_index, 1, T)
    if end_point is None:
        ep, has = np.zeros(3), False
    else:
        ep, has = _real_array("end_point", end_point, (3,), "[m]").astype(np.float64), True
    if not isinstance(model_hashes, Mapping):
        raise InvalidLogInput("model_hashes", repr(model_hashes), "a mapping {role: sha256 hex}")
    roles = sorted(str(r) for r in model_hashes)
    hashes = [_text(f"model_hashes[{r!r}]", model_hashes[r]) for r in roles]
    dist = (
        math.nan if distance_from_tool is None else _finite("distance_from_tool", distance_from_tool, "[m]")
    )
    pt = _finite("planning_time", planning_time, "[s]")
    if pt < 0.0:
        raise InvalidLogInput("planning_time", repr(planning_time), "a time >= 0 [s]")
    return new(
        "cautery_msgs/msg/PlanSummary",
        header=_header(t, Frame.TASK.value),
        plan_id=_text("plan_id", plan_id),
        status=_text("status", status),
        seed=_int_in("seed", seed, 0, UINT64_MAX),
        n_rollouts=n,
        horizon=T,
        chosen=_int_in("chosen", chosen, 0, n - 1),
        truncation_index=k,
        predicted_return=_finite("predicted_return", predicted_return, ""),
        has_end_point=has,
        end_point=new("geometry_msgs/msg/Point", x=float(ep[0]), y=float(ep[1]), z=float(ep[2])),
        distance_from_tool=dist,
        input_stamp=_time("input_stamp", input_stamp),
        model_roles=roles,
        model_sha256=hashes,
        settings_json=settings_json(settings),
        planning_time=pt,
    )


# -- events ---------------------------------------------------------------------------------------------
def trial_event_msg(t: float, trial_id: str, state: str | Enum, detail: str = "") -> Any:
    """``cautery_msgs/TrialEvent``: the trial entered ``state`` at ``t`` [s]."""
    return new(MsgType.TRIAL_EVENT, header=_header(t, ""), trial_id=_text("trial_id", trial_id),
               state=_text("state", state), detail=_text("detail", detail))  # fmt: skip


def operator_action_msg(t: float, action: str | Enum, detail: str = "") -> Any:
    """``cautery_msgs/OperatorAction``: the operator did ``action`` at ``t`` [s]."""
    return new(MsgType.OPERATOR_ACTION, header=_header(t, ""), action=_text("action", action),
               detail=_text("detail", detail))  # fmt: skip


def safety_event_msg(
    t: float, kind: str | Enum, message: str, value: float, bound: float, phase: str | Enum = ""
) -> Any:
    """``cautery_msgs/SafetyEvent``: check ``kind`` failed with ``value`` against ``bound`` [SI unit of the
    check] (NaN allowed: a non-finite measurement is itself a reason to stop)."""
    return new(
        MsgType.SAFETY_EVENT,
        header=_header(t, ""),
        kind=_text("kind", kind),
        message=_text("message", message),
        value=_finite("value", value, "(or NaN)", allow_nan=True),
        bound=_finite("bound", bound, "(or NaN)", allow_nan=True),
        phase=_text("phase", phase),
    )


def cautery_status_msg(t: float, enabled: bool, mode: str | Enum, fault: str = "") -> Any:
    """``cautery_msgs/CauteryStatus`` reported at ``t`` [s]."""
    if not isinstance(enabled, (bool, np.bool_)):
        raise InvalidLogInput("enabled", repr(enabled), "a bool")
    return new(MsgType.CAUTERY_STATUS, header=_header(t, ""), enabled=bool(enabled), mode=_text("mode", mode),
               fault=_text("fault", fault))  # fmt: skip
