"""Trial-log message builders: every builder through CDR, a real MCAP file, mcap's reader and mcap_ros2's
decoder (the Foxglove/rosbag2 path: the ros2msg schema parses and decodes our bytes), and back exactly through
our reader; Hypothesis on the builders' input validation and on exact round trips."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from scipy.spatial.transform import Rotation

from hardware.camera import CameraIntrinsics, DepthFrame
from hardware.ros_messages import decode, encode
from runtime.trial_log import InvalidLogInput, LogTopic, TrialLog, TrialLogWriter
from runtime.trial_log import builders as b

T0 = 1_700_000_000.25  # [s]
RNG = np.random.default_rng(7)


def _cdr(msg: Any) -> Any:
    """Encode and decode with the project's typestore."""
    return decode(msg.__msgtype__, encode(msg.__msgtype__, msg))


def _frame(h: int = 48, w: int = 64, t: float = T0) -> DepthFrame:
    intr = CameraIntrinsics(w, h, 42.66, 42.71, 31.3, 23.9, "brown_conrady", (0.01, -0.02, 0.001, 0.0, 0.003))
    depth = RNG.integers(0, 65535, size=(h, w), dtype=np.uint16)
    return DepthFrame(
        depth, 1e-4, intr, t, frame_number=12345, serial="230322270171", meta={"exposure": 8500.0}
    )


def _rigid(seed: int) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    T[:3, 3] = np.random.default_rng(seed).uniform(-1, 1, 3)
    return T


@pytest.fixture(scope="module")
def every_kind(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """One log holding one message of every builder, and the inputs they were built from."""
    path = tmp_path_factory.mktemp("builders") / "every_kind.mcap"
    frame = _frame()
    cloud = RNG.uniform(-0.1, 0.1, (256, 3)).astype(np.float32)
    cloud_raw = RNG.uniform(-0.1, 0.1, (1000, 3)).astype(np.float32)
    R = RNG.uniform(-0.1, 0.1, (20, 31, 3)).astype(np.float32)
    rew = RNG.normal(size=(20, 31)).astype(np.float32)
    ret = RNG.normal(size=20)
    dm, ds = RNG.uniform(0, 0.01, 30), RNG.uniform(0, 0.01, 30)
    waypoints = R[3, :12].astype(np.float64)
    T_base_task, T_base_camera, T_flange_tcp = _rigid(1), _rigid(2), _rigid(3)
    q = RNG.uniform(-1, 1, 7)
    inputs: dict[str, Any] = {
        "frame": frame, "cloud": cloud, "cloud_raw": cloud_raw, "R": R, "rew": rew, "ret": ret, "dm": dm,
        "ds": ds, "waypoints": waypoints, "T_base_task": T_base_task, "T_base_camera": T_base_camera,
        "T_flange_tcp": T_flange_tcp, "q": q, "path": path,
    }  # fmt: skip
    msgs = [
        (LogTopic.DEPTH_IMAGE, b.depth_image_msg(frame)),
        (LogTopic.DEPTH_CAMERA_INFO, b.camera_info_msg(frame.intrinsics, frame.timestamp)),
        (LogTopic.DEPTH_FRAME_INFO, b.depth_frame_info_msg(frame)),
        (LogTopic.CLOUD_RAW, b.pointcloud_msg(cloud_raw, frame.timestamp)),
        (LogTopic.CLOUD, b.pointcloud_msg(cloud, frame.timestamp)),
        (
            LogTopic.TF_STATIC,
            b.transforms_msg(
                T0,
                [
                    ("base", "task", T_base_task),
                    ("base", "camera", T_base_camera),
                    ("flange", "tcp", T_flange_tcp),
                ],
            ),
        ),  # fmt: skip
        (LogTopic.TF, b.transforms_msg(T0, [("base", "flange", _rigid(4))])),
        (LogTopic.JOINT_STATES, b.joint_state_msg(T0, q, q * 0.1, q * 3.0)),
        (LogTopic.JOINT_COMMAND, b.joint_command_msg(q)),
        (
            LogTopic.ROLLOUTS,
            b.rollouts_msg(T0 + 1, "plan-1", 2**63 + 5, R, ret, 3, 11, dm, ds, "planned", rew),
        ),
        (LogTopic.GATE, b.gate_msg(T0 + 1, "plan-1", 1.5e-5, 4e-5, True, "enforce", False)),
        (
            LogTopic.PLAN_SUMMARY,
            b.plan_summary_msg(
                T0 + 1,
                "plan-1",
                "planned",
                2**63 + 5,
                20,
                30,
                3,
                11,
                float(ret[3]),
                waypoints[-1],
                frame.timestamp,
                {"encoder": "ab" * 32, "policy": "cd" * 32},
                {"rollouts": 20, "gate": "enforce"},
                0.35,
                0.042,
            ),
        ),  # fmt: skip
        (LogTopic.PLAN, b.path_msg(waypoints, T0 + 1)),
        (LogTopic.TCP_REFERENCE, b.pose_msg(T0 + 2, T_base_task)),
        (
            LogTopic.SAFETY_EVENTS,
            b.safety_event_msg(T0 + 2, "tool_speed", "tcp speed 0.3 m/s > 0.1", 0.3, 0.1, "approach"),
        ),  # fmt: skip
        (LogTopic.TRIAL_EVENTS, b.trial_event_msg(T0 + 2, "trial-7", "approach", "go")),
        (LogTopic.OPERATOR_ACTIONS, b.operator_action_msg(T0 + 2, "confirm", "typed yes")),
        (LogTopic.CAUTERY_STATUS, b.cautery_status_msg(T0 + 2, True, "cut")),
    ]
    with TrialLogWriter(path, {"trial_id": "trial-7"}) as w:
        for i, (topic, msg) in enumerate(msgs):
            assert w.log(topic, msg, stamp_ns=1_700_000_000_000_000_000 + i)
    inputs["topics"] = [t.value for t, _ in msgs]
    return inputs


def _mcap_ros2_messages(path: Path) -> dict[str, tuple[str, Any]]:
    """{topic: (schema name, message decoded by mcap_ros2 from the file's ros2msg schema)}."""
    out: dict[str, tuple[str, Any]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, _message, decoded in reader.iter_decoded_messages():
            assert schema is not None and schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            assert "offered_qos_profiles" in channel.metadata and "topic_type_hash" in channel.metadata
            out[channel.topic] = (schema.name, decoded)
    return out


def test_every_builder_decodes_with_mcap_and_mcap_ros2(every_kind: dict[str, Any]) -> None:
    """The real mcap reader + mcap_ros2 decoder (the Foxglove / rosbag2 path) decode every message to the
    values the builders were given."""
    k = every_kind
    got = _mcap_ros2_messages(k["path"])
    assert sorted(got) == sorted(k["topics"])
    types = {name: t for name, (t, _) in got.items()}
    assert types["/perception/cloud"] == "sensor_msgs/msg/PointCloud2"
    assert types["/planner/rollouts"] == "cautery_msgs/msg/Rollouts"
    frame: DepthFrame = k["frame"]

    img = got["/camera/depth/image_raw"][1]
    assert (img.encoding, img.height, img.width, img.step, img.is_bigendian) == ("16UC1", 48, 64, 128, 0)
    assert bytes(img.data) == frame.depth.astype("<u2").tobytes()
    info = got["/camera/depth/camera_info"][1]
    assert list(info.k) == [42.66, 0.0, 31.3, 0.0, 42.71, 23.9, 0.0, 0.0, 1.0]
    assert list(info.d) == list(frame.intrinsics.coeffs) and info.distortion_model == "plumb_bob"
    finfo = got["/camera/depth/frame_info"][1]
    assert (finfo.depth_scale, finfo.timestamp, finfo.serial) == (1e-4, T0, "230322270171")

    for topic, pts in (("/perception/cloud", k["cloud"]), ("/perception/cloud_raw", k["cloud_raw"])):
        pc = got[topic][1]
        assert [f.name for f in pc.fields] == ["x", "y", "z"] and [f.datatype for f in pc.fields] == [7, 7, 7]
        assert (pc.width, pc.height, pc.point_step, pc.header.frame_id) == (len(pts), 1, 12, "task")
        assert bytes(pc.data) == pts.astype("<f4").tobytes()

    tf = got["/tf_static"][1]
    assert [(t.header.frame_id, t.child_frame_id) for t in tf.transforms] == [
        ("base", "task"), ("base", "camera"), ("flange", "tcp")
    ]  # fmt: skip
    t0 = tf.transforms[0].transform
    q = Rotation.from_matrix(k["T_base_task"][:3, :3]).as_quat()
    np.testing.assert_allclose([t0.rotation.x, t0.rotation.y, t0.rotation.z, t0.rotation.w], q, atol=1e-15)
    assert [t0.translation.x, t0.translation.y, t0.translation.z] == k["T_base_task"][:3, 3].tolist()

    js = got["/lbr/joint_states"][1]
    assert list(js.name) == [f"A{i}" for i in range(1, 8)] and list(js.position) == k["q"].tolist()
    assert list(js.effort) == (k["q"] * 3.0).tolist()
    assert list(got["/lbr/command/joint_position"][1].joint_position) == k["q"].tolist()

    ro = got["/planner/rollouts"][1]
    assert (ro.plan_id, ro.seed, ro.n_rollouts, ro.n_points, ro.chosen, ro.truncation_index) == (
        "plan-1", 2**63 + 5, 20, 31, 3, 11
    )  # fmt: skip
    assert np.array(ro.positions, dtype=np.float32).tobytes() == k["R"].tobytes()
    assert list(ro.returns) == k["ret"].tolist() and ro.status == "planned"
    gate = got["/planner/gate"][1]
    assert (gate.score, gate.threshold, gate.accepted, gate.mode, gate.refuses) == (
        1.5e-5, 4e-5, True, "enforce", False
    )  # fmt: skip
    summ = got["/planner/summary"][1]
    assert list(summ.model_roles) == ["encoder", "policy"] and summ.distance_from_tool == 0.042
    assert (summ.end_point.x, summ.end_point.y, summ.end_point.z) == tuple(k["waypoints"][-1])
    path = got["/planner/plan"][1]
    assert [[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in path.poses] == (
        k["waypoints"].tolist()
    )
    assert got["/safety/events"][1].value == 0.3 and got["/trial/events"][1].state == "approach"
    assert got["/operator/actions"][1].action == "confirm" and got["/cautery/status"][1].enabled is True


def test_our_reader_gives_back_the_exact_inputs(every_kind: dict[str, Any]) -> None:
    """The inverse builders rebuild the depth frame, clouds, path bit for bit; transforms to round-off."""
    k = every_kind
    log = TrialLog.open(k["path"])
    assert log.complete and not log.truncated and log.closed_cleanly
    m = {t: log.first(t) for t in k["topics"]}
    assert all(v is not None for v in m.values())
    frame: DepthFrame = k["frame"]
    back = b.depth_frame_from_msgs(
        m["/camera/depth/image_raw"].msg,
        m["/camera/depth/camera_info"].msg,
        m["/camera/depth/frame_info"].msg,
    )
    assert back.depth.dtype == np.uint16 and np.array_equal(back.depth, frame.depth)
    assert back.intrinsics == frame.intrinsics and back.timestamp == frame.timestamp
    assert (back.depth_scale, back.frame_number, back.serial, back.meta) == (
        frame.depth_scale, frame.frame_number, frame.serial, frame.meta
    )  # fmt: skip
    for topic, pts in (("/perception/cloud", k["cloud"]), ("/perception/cloud_raw", k["cloud_raw"])):
        got = b.points_from_pointcloud(m[topic].msg)
        assert got.dtype == np.float32 and got.tobytes() == pts.tobytes()
    assert b.positions_from_path(m["/planner/plan"].msg).tobytes() == k["waypoints"].tobytes()
    for tr, name in zip(
        m["/tf_static"].msg.transforms, ("T_base_task", "T_base_camera", "T_flange_tcp"), strict=True
    ):
        np.testing.assert_allclose(b.matrix_from_transform(tr), k[name], atol=1e-14)
    assert b.stamp_ns(m["/camera/depth/image_raw"].msg.header.stamp) == 1_700_000_000_250_000_000


# -- Hypothesis: exact round trips -----------------------------------------------------------------------
_f32 = st.floats(-1e3, 1e3, allow_nan=False, width=32)


@given(hnp.arrays(np.float32, st.tuples(st.integers(0, 300), st.just(3)), elements=_f32))
@settings(max_examples=60, deadline=None)
def test_pointcloud_round_trip_is_bit_exact(points: np.ndarray) -> None:
    back = b.points_from_pointcloud(_cdr(b.pointcloud_msg(points, 3.0)))
    assert back.shape == points.shape and back.tobytes() == points.tobytes()


@given(
    offsets=st.tuples(st.integers(0, 40), st.integers(0, 40), st.integers(0, 40)),
    step=st.integers(0, 40),
    width=st.integers(0, 8),
    height=st.integers(0, 3),
    nbytes=st.integers(0, 400),
    datatype=st.sampled_from([7, 7, 7, 8]),
)
@settings(max_examples=300, deadline=None)
def test_any_pointcloud_layout_decodes_or_is_refused(
    offsets: tuple[int, int, int], step: int, width: int, height: int, nbytes: int, datatype: int
) -> None:
    """A logged PointCloud2 of any layout (offsets, point_step, size, data length) decodes into (N, 3) float32
    read from inside each point, or is refused with InvalidLogInput — never a numpy ValueError."""
    from hardware.ros_messages import new

    fields = [
        new("sensor_msgs/msg/PointField", name=c, offset=o, datatype=datatype, count=1)
        for c, o in zip("xyz", offsets, strict=True)
    ]
    data = np.arange(nbytes, dtype=np.uint8)
    msg = new("sensor_msgs/msg/PointCloud2", height=height, width=width, fields=fields, point_step=step,
              row_step=step * width, data=data, is_dense=True)  # fmt: skip
    try:
        pts = b.points_from_pointcloud(_cdr(msg))
    except InvalidLogInput:
        return
    n = width * height
    assert datatype == 7 and pts.shape == (n, 3) and pts.dtype == np.float32
    for j, o in enumerate(offsets):  # each coordinate is the 4 bytes at its offset inside point i
        for i in range(n):
            assert o + 4 <= step and pts[i, j].tobytes() == data[i * step + o : i * step + o + 4].tobytes()


@given(
    n=st.integers(1, 6),
    p=st.integers(2, 9),
    seed=st.integers(0, 2**64 - 1),
    data=st.data(),
)
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_rollouts_round_trip_is_bit_exact(n: int, p: int, seed: int, data: st.DataObject) -> None:
    R = data.draw(hnp.arrays(np.float32, (n, p, 3), elements=_f32))
    rew = data.draw(hnp.arrays(np.float32, (n, p), elements=_f32))
    ret = data.draw(hnp.arrays(np.float64, (n,), elements=st.floats(-1e6, 1e6)))
    dm = data.draw(hnp.arrays(np.float64, (p - 1,), elements=st.floats(0, 1)))
    chosen = data.draw(st.integers(0, n - 1))
    k = data.draw(st.none() | st.integers(1, p - 1))
    m = _cdr(b.rollouts_msg(1.0, "p", seed, R, ret, chosen, k, dm, dm, "planned", step_rewards=rew))
    assert np.asarray(m.positions, np.float32).reshape(n, p, 3).tobytes() == R.tobytes()
    assert np.asarray(m.step_rewards, np.float32).tobytes() == rew.tobytes()
    assert (
        np.asarray(m.returns).tobytes() == ret.tobytes()
        and np.asarray(m.mean_deltas).tobytes() == dm.tobytes()
    )
    assert (m.seed, m.chosen, m.truncation_index) == (seed, chosen, -1 if k is None else k)


@given(
    h=st.integers(1, 12),
    w=st.integers(1, 12),
    t=st.floats(0, 2e9),
    scale=st.floats(1e-6, 0.01),
    data=st.data(),
)
@settings(max_examples=40, deadline=None)
def test_depth_frame_round_trip_is_exact(h: int, w: int, t: float, scale: float, data: st.DataObject) -> None:
    depth = data.draw(hnp.arrays(np.uint16, (h, w)))
    fx = data.draw(st.floats(1.0, 2000.0))
    ppx, ppy = data.draw(st.floats(0, w)), data.draw(st.floats(0, h))
    model = data.draw(st.sampled_from(["none", "brown_conrady", "inverse_brown_conrady"]))
    coeffs = tuple(data.draw(st.lists(st.floats(-1, 1), min_size=5, max_size=5)))
    frame = DepthFrame(
        depth, scale, CameraIntrinsics(w, h, fx, fx * 1.001, ppx, ppy, model, coeffs), t, 7, "s"
    )
    back = b.depth_frame_from_msgs(
        _cdr(b.depth_image_msg(frame)),
        _cdr(b.camera_info_msg(frame.intrinsics, t)),
        _cdr(b.depth_frame_info_msg(frame)),
    )
    assert np.array_equal(back.depth, depth) and back.intrinsics == frame.intrinsics
    assert back.timestamp == t and back.depth_scale == scale


# -- Hypothesis: validation ------------------------------------------------------------------------------
_bad_shape = hnp.array_shapes(min_dims=1, max_dims=3, max_side=5).filter(lambda s: len(s) != 2 or s[1] != 3)


@given(shape=_bad_shape)
@settings(max_examples=40, deadline=None)
def test_cloud_and_path_of_wrong_shape_are_refused(shape: tuple[int, ...]) -> None:
    a = np.zeros(shape)
    for build in (lambda: b.pointcloud_msg(a, 1.0), lambda: b.path_msg(a, 1.0)):
        with pytest.raises(InvalidLogInput, match=r"shape .*expected shape \(N, 3\)"):
            build()


@given(n=st.integers(1, 50), data=st.data())
@settings(max_examples=40, deadline=None)
def test_non_finite_values_are_refused_naming_the_first(n: int, data: st.DataObject) -> None:
    a = np.zeros((n, 3))
    i, j = data.draw(st.integers(0, n - 1)), data.draw(st.integers(0, 2))
    a[i, j] = data.draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    with pytest.raises(InvalidLogInput, match=rf"1 NaN/inf value\(s\), first at index \[{i}, {j}\]"):
        b.pointcloud_msg(a, 1.0)
    R = np.zeros((n, 4, 3), np.float32)
    R[i, 1, j] = a[i, j]
    with pytest.raises(InvalidLogInput, match="rollouts: 1 NaN/inf"):
        b.rollouts_msg(1.0, "p", 0, R, np.zeros(n), 0, None, np.zeros(3), np.zeros(3), "planned")
    with pytest.raises(InvalidLogInput, match="returns: 1 NaN/inf"):
        b.rollouts_msg(
            1.0, "p", 0, np.zeros((n, 4, 3), np.float32), a[:, j], 0, None, np.zeros(3), np.zeros(3), "x"
        )


@given(n=st.integers(1, 5), p=st.integers(2, 6), data=st.data())
@settings(max_examples=40, deadline=None)
def test_rollouts_consistency_is_checked(n: int, p: int, data: st.DataObject) -> None:
    R, ret, d = np.zeros((n, p, 3), np.float32), np.zeros(n), np.zeros(p - 1)
    bad_chosen = data.draw(st.integers(n, n + 5) | st.integers(-5, -1))
    with pytest.raises(
        InvalidLogInput, match=rf"chosen: {bad_chosen}; expected an int within \[0, {n - 1}\]"
    ):
        b.rollouts_msg(1.0, "p", 0, R, ret, bad_chosen, None, d, d, "planned")
    bad_k = data.draw(st.integers(p, p + 5) | st.integers(-5, 0))
    with pytest.raises(
        InvalidLogInput, match=rf"truncation_index: {bad_k}; expected an int within \[1, {p - 1}\]"
    ):
        b.rollouts_msg(1.0, "p", 0, R, ret, 0, bad_k, d, d, "planned")
    with pytest.raises(InvalidLogInput, match=rf"returns: shape \({n + 1},\)"):
        b.rollouts_msg(1.0, "p", 0, R, np.zeros(n + 1), 0, None, d, d, "planned")
    with pytest.raises(InvalidLogInput, match=rf"mean_deltas: shape \({p},\); expected shape \({p - 1},\)"):
        b.rollouts_msg(1.0, "p", 0, R, ret, 0, None, np.zeros(p), d, "planned")
    with pytest.raises(InvalidLogInput, match="step_rewards: shape"):
        b.rollouts_msg(1.0, "p", 0, R, ret, 0, None, d, d, "planned", step_rewards=np.zeros((n, p + 1)))
    with pytest.raises(InvalidLogInput, match="seed"):
        b.rollouts_msg(1.0, "p", 2**64, R, ret, 0, None, d, d, "planned")


def test_rollouts_refuse_values_float32_cannot_hold() -> None:
    R = np.zeros((2, 3, 3))
    R[1, 2, 0] = 0.1  # not a float32
    with pytest.raises(InvalidLogInput, match="float32 cannot hold exactly"):
        b.rollouts_msg(1.0, "p", 0, R, np.zeros(2), 0, None, np.zeros(2), np.zeros(2), "planned")
    R[1, 2, 0] = 0.5  # exactly representable: accepted
    m = b.rollouts_msg(1.0, "p", 0, R, np.zeros(2), 0, None, np.zeros(2), np.zeros(2), "planned")
    assert m.positions.dtype == np.float32


@given(seed=st.integers(0, 1000), eps=st.floats(1e-4, 0.5))
@settings(max_examples=30, deadline=None)
def test_non_rigid_transforms_are_refused(seed: int, eps: float) -> None:
    T = _rigid(seed)
    S = T.copy()
    S[:3, :3] *= 1.0 + eps  # scaled
    with pytest.raises(InvalidLogInput, match="proper rotation"):
        b.transforms_msg(1.0, [("base", "task", S)])
    M = T.copy()
    M[:3, 0] *= -1.0  # a reflection
    with pytest.raises(InvalidLogInput, match="det"):
        b.pose_msg(1.0, M)
    L = T.copy()
    L[3, 0] = eps
    with pytest.raises(InvalidLogInput, match="last row"):
        b.transforms_msg(1.0, [("base", "task", L)])
    assert len(b.transforms_msg(1.0, [("base", "task", T)]).transforms) == 1


def test_other_validations_name_the_argument() -> None:
    with pytest.raises(InvalidLogInput, match="threshold"):
        b.gate_msg(1.0, "p", 0.1, 0.0, False, "enforce", True)
    with pytest.raises(InvalidLogInput, match="accepted"):
        b.gate_msg(1.0, "p", 0.5, 0.1, True, "enforce", False)
    nan_gate = _cdr(b.gate_msg(1.0, "p", math.nan, 0.1, False, "enforce", True))  # a NaN score is logged
    assert math.isnan(nan_gate.score) and nan_gate.refuses
    with pytest.raises(InvalidLogInput, match="position: shape \\(6,\\)"):
        b.joint_state_msg(1.0, np.zeros(6))
    with pytest.raises(InvalidLogInput, match="q: 1 NaN/inf"):
        b.joint_command_msg([0, 0, 0, math.nan, 0, 0, 0])
    with pytest.raises(InvalidLogInput, match="t: "):
        b.trial_event_msg(-1.0, "t", "x")
    with pytest.raises(InvalidLogInput, match="t: nan"):
        b.pointcloud_msg(np.zeros((1, 3)), math.nan)
    with pytest.raises(InvalidLogInput, match="frame"):
        b.depth_image_msg(np.zeros((2, 2), np.uint16))  # type: ignore[arg-type]
    with pytest.raises(InvalidLogInput, match="planning_time"):
        b.plan_summary_msg(1.0, "p", "planned", 0, 2, 3, 0, 1, 0.0, np.zeros(3), 1.0, {}, {}, -1.0)
    with pytest.raises(InvalidLogInput, match="truncation_index"):
        b.plan_summary_msg(1.0, "p", "planned", 0, 2, 3, 0, 4, 0.0, np.zeros(3), 1.0, {}, {}, 0.1)
    with pytest.raises(InvalidLogInput, match="settings"):
        b.settings_json({"x": object()})
    assert b.settings_json('{"b": 1, "a": [1.5, "x"]}') == '{"a": [1.5, "x"], "b": 1}'
