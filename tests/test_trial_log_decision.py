"""A plan logged and read back for replay: the decision bit for bit (real ``runtime.planner`` result types,
real convergence rule), the inputs (exact depth frame, cloud, seed, model hashes, settings, attachments)
matched to the right plan, and a bitwise comparison that says where a re-run diverges."""

from __future__ import annotations

import re
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hardware.camera import CameraIntrinsics, DepthFrame
from runtime.planner import (
    GateResult,
    PlannerSettings,
    PlanResult,
    PlanStatus,
    PlanTimings,
    find_convergence,
)
from runtime.planner.settings import GateMode
from runtime.trial_log import (
    AttachmentName,
    InputMatch,
    LogReadError,
    LogTopic,
    TrialLog,
    TrialLogWriter,
    decision_differences,
    plan_messages,
)
from runtime.trial_log import builders as b

HASHES = MappingProxyType({r: f"{i:x}" * 64 for i, r in enumerate(("encoder", "decoder", "reward", "policy"))})
CALIB = b'{"format": 1, "T_base_task": "exact bytes"}'
MANIFEST = b'{"format_version": 1, "files": {}}'


def _plan(seed: int, status: PlanStatus, n: int = 12, t: int = 30) -> PlanResult:
    rng = np.random.default_rng(seed)
    start = np.array([0.0, -0.3, 0.05])
    targets = rng.uniform([-0.1, -0.45, 0.03], [0.1, -0.35, 0.1], (n, 3))
    decay = 0.5 ** np.arange(t + 1)[None, :, None]
    rollouts = (targets[:, None, :] + (start - targets)[:, None, :] * decay).astype(np.float32)
    rollouts += rng.normal(0, 1e-4, rollouts.shape).astype(np.float32)
    step_rewards = rng.normal(size=(n, t + 1)).astype(np.float32)
    returns = step_rewards.astype(np.float64).sum(axis=1)
    chosen = int(np.argmax(returns))
    conv = find_convergence(rollouts[chosen])
    assert conv.converged
    refused = status is PlanStatus.OOD_REFUSED
    gate = GateResult(score=9e-4 if refused else 1e-5, threshold=4e-4, accepted=not refused, mode=GateMode.ENFORCE)
    waypoints = None
    if status is PlanStatus.PLANNED:
        assert conv.index is not None
        waypoints = rollouts[chosen, : conv.index + 1].astype(np.float64)
    return PlanResult(
        status=status,
        rollouts=rollouts,
        step_rewards=step_rewards,
        returns=returns,
        chosen_index=chosen,
        chosen_trajectory=rollouts[chosen],
        convergence=conv,
        gate=gate,
        seed=seed,
        model_hashes=HASHES,
        timings=PlanTimings(0.01, 0.002, 0.2, 0.05, 0.27),
        settings=PlannerSettings(rollouts=n, horizon=t),
        waypoints=waypoints,
    )


def _frame(t: float, seed: int) -> DepthFrame:
    intr = CameraIntrinsics(80, 60, 53.3, 53.3, 40.2, 29.9, "brown_conrady", (0.0, 0.0, 0.0, 0.0, 0.0))
    depth = np.random.default_rng(seed).integers(1000, 5000, (60, 80), dtype=np.uint16)
    return DepthFrame(depth, 1e-4, intr, t, frame_number=seed, serial="D405-1")


def _log_inputs(w: TrialLogWriter, frame: DepthFrame, cloud: np.ndarray) -> None:
    t = frame.timestamp
    w.log(LogTopic.DEPTH_IMAGE, b.depth_image_msg(frame))
    w.log(LogTopic.DEPTH_CAMERA_INFO, b.camera_info_msg(frame.intrinsics, t))
    w.log(LogTopic.DEPTH_FRAME_INFO, b.depth_frame_info_msg(frame))
    w.log(LogTopic.CLOUD_RAW, b.pointcloud_msg(np.vstack([cloud, cloud * 0.5]), t))
    w.log(LogTopic.CLOUD, b.pointcloud_msg(cloud, t))


@pytest.fixture(scope="module")
def two_plans(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """A log with a planned plan p1 on frame A, then an OOD-refused re-plan p2 on frame B."""
    path = tmp_path_factory.mktemp("decision") / "trial.mcap"
    rng = np.random.default_rng(3)
    fa, fb = _frame(1000.125, 1), _frame(1010.5, 2)
    ca = rng.uniform(-0.1, 0.1, (256, 3)).astype(np.float32)
    cb = rng.uniform(-0.1, 0.1, (256, 3)).astype(np.float32)
    p1, p2 = _plan(11, PlanStatus.PLANNED), _plan(2**64 - 3, PlanStatus.OOD_REFUSED)
    with TrialLogWriter(path, {"trial_id": "replay-me"}) as w:
        w.attach(AttachmentName.CALIBRATION.value, CALIB, "application/json")
        w.attach(AttachmentName.MODEL_MANIFEST.value, MANIFEST, "application/json")
        _log_inputs(w, fa, ca)
        for topic, msg in plan_messages(p1, t=1001.0, plan_id="p1", input_stamp=fa.timestamp, distance_from_tool=0.05):
            w.log(topic, msg)
        _log_inputs(w, fb, cb)
        for topic, msg in plan_messages(p2, t=1011.0, plan_id="p2", input_stamp=fb.timestamp):
            w.log(topic, msg)
    return {"path": path, "fa": fa, "fb": fb, "ca": ca, "cb": cb, "p1": p1, "p2": p2}


def test_decisions_are_read_back_bit_for_bit(two_plans: dict[str, object]) -> None:
    log = TrialLog.open(two_plans["path"])  # type: ignore[arg-type]
    d1, d2 = log.decisions()
    p1, p2 = two_plans["p1"], two_plans["p2"]
    assert isinstance(p1, PlanResult) and isinstance(p2, PlanResult)
    assert decision_differences(d1, p1) == [] and decision_differences(d2, p2) == []
    assert (d1.plan_id, d1.status, d1.seed, d1.chosen) == ("p1", "planned", 11, p1.chosen_index)
    assert d1.truncation_index == p1.truncation_index and d1.waypoints is not None and p1.waypoints is not None
    assert d1.waypoints.tobytes() == p1.waypoints.tobytes()
    assert d1.plan_path is not None and d1.plan_path.tobytes() == p1.waypoints.tobytes()
    assert d1.step_rewards is not None and d1.step_rewards.tobytes() == p1.step_rewards.tobytes()
    assert d1.gate is not None and (d1.gate.accepted, d1.gate.refuses, d1.gate.mode) == (
        True,
        False,
        "enforce",
    )
    s1 = d1.summary
    assert s1 is not None and s1.model_hashes == dict(HASHES) and s1.distance_from_tool == 0.05
    assert s1.end_point is not None and s1.end_point.tolist() == p1.waypoints[-1].tolist()
    assert s1.settings["rollouts"] == 12 and s1.settings["gate"] == "enforce"
    assert s1.settings["convergence"] == {
        "mean_threshold": 0.005,
        "std_threshold": 0.001,
        "max_step": 0.015,
        "settle_steps": 2,
    }
    assert s1.predicted_return == p1.predicted_return and s1.planning_time == 0.27
    # the refused plan: its rollouts are kept, nothing is to be executed
    assert (d2.status, d2.seed, d2.truncation_index, d2.waypoints, d2.plan_path) == (
        "ood_refused", 2**64 - 3, None, None, None
    )  # fmt: skip
    assert d2.gate is not None and d2.gate.refuses and d2.gate.score == 9e-4
    assert d2.summary is not None and d2.summary.end_point is None and d2.summary.distance_from_tool is None


def test_planner_inputs_are_the_exact_ones_of_each_plan(two_plans: dict[str, object]) -> None:
    log = TrialLog.open(two_plans["path"])  # type: ignore[arg-type]
    for plan_id, frame_key, cloud_key in (("p1", "fa", "ca"), ("p2", "fb", "cb")):
        inp = log.planner_inputs(plan_id)
        frame, cloud = two_plans[frame_key], two_plans[cloud_key]
        assert isinstance(frame, DepthFrame) and isinstance(cloud, np.ndarray)
        assert inp.plan_id == plan_id and inp.matched_by is InputMatch.INPUT_STAMP
        assert inp.cloud is not None and inp.cloud.dtype == np.float32 and inp.cloud.tobytes() == cloud.tobytes()
        assert inp.cloud_raw is not None and inp.cloud_raw.shape == (512, 3)
        d = inp.depth_frame
        assert d is not None and np.array_equal(d.depth, frame.depth) and d.intrinsics == frame.intrinsics
        assert (d.timestamp, d.depth_scale, d.frame_number, d.serial) == (
            frame.timestamp, frame.depth_scale, frame.frame_number, frame.serial
        )  # fmt: skip
        assert inp.model_hashes == dict(HASHES) and inp.settings["horizon"] == 30
        assert inp.calibration is not None and inp.calibration.data == CALIB and inp.calibration.verified
        assert inp.model_manifest is not None and inp.model_manifest.data == MANIFEST and inp.cell_config is None
    assert log.planner_inputs().plan_id == "p1" and log.planner_inputs("p2").seed == 2**64 - 3
    with pytest.raises(LogReadError, match=r"no plan 'p9'.*\['p1', 'p2'\]"):
        log.planner_inputs("p9")


def test_a_diverging_rerun_is_located(two_plans: dict[str, object]) -> None:
    (d1, _) = TrialLog.open(two_plans["path"]).decisions()  # type: ignore[arg-type]
    p1 = two_plans["p1"]
    assert isinstance(p1, PlanResult)
    rollouts = p1.rollouts.copy()
    rollouts[4, 17, 2] = np.nextafter(rollouts[4, 17, 2], np.float32(1))  # one ulp
    returns = p1.returns.copy()
    returns[0] += 1e-12
    changed = PlanResult(**{**p1.__dict__, "rollouts": rollouts, "returns": returns})
    diffs = decision_differences(d1, changed)
    assert len(diffs) == 2
    assert diffs[0].startswith("rollouts: 1 of 1116 values differ bit-wise, first at (4, 17, 2)")
    assert diffs[1].startswith("returns: 1 of 12 values differ bit-wise, first at (0,)")
    other = _plan(12, PlanStatus.PLANNED)
    assert any(d.startswith("seed: 11 logged, 12 now") for d in decision_differences(d1, other))


def test_without_a_summary_the_latest_inputs_before_the_plan_are_used(tmp_path: Path) -> None:
    path = tmp_path / "nosummary.mcap"
    p = _plan(5, PlanStatus.PLANNED)
    frame = _frame(500.0, 9)
    cloud = np.zeros((256, 3), np.float32)
    with TrialLogWriter(path) as w:
        _log_inputs(w, frame, cloud)
        for topic, msg in plan_messages(p, t=501.0, plan_id="only", input_stamp=frame.timestamp):
            if topic is not LogTopic.PLAN_SUMMARY:
                w.log(topic, msg)
    inp = TrialLog.open(path).planner_inputs()
    assert inp.matched_by is InputMatch.LATEST_BEFORE and inp.seed == 5 and inp.model_hashes == {}
    assert inp.depth_frame is not None and np.array_equal(inp.depth_frame.depth, frame.depth)
    with TrialLogWriter(tmp_path / "empty.mcap"):
        pass
    with pytest.raises(LogReadError, match=r"no plan in the log \(/planner/rollouts is empty"):
        TrialLog.open(tmp_path / "empty.mcap").planner_inputs()
    with pytest.raises(LogReadError, match=r"no plan 'other' on /planner/rollouts; plans: \['only'\]"):
        TrialLog.open(path).planner_inputs("other")


# ------------------------------------------------------------------------------------------- decoder
_ROLLOUT_FIELDS = st.fixed_dictionaries(
    {
        "n_rollouts": st.integers(0, 4),
        "n_points": st.integers(0, 4),
        "n_positions": st.integers(0, 40),
        "n_rewards": st.integers(0, 16),
        "n_returns": st.integers(0, 5),
        "n_mean": st.integers(0, 5),
        "n_std": st.integers(0, 5),
        "chosen": st.integers(0, 5),
        "truncation_index": st.integers(-3, 5),
    }
)


@given(f=_ROLLOUT_FIELDS)
@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_any_logged_rollouts_message_decodes_consistently_or_is_refused(tmp_path: Path, f: dict[str, int]) -> None:
    """Whatever a (buggy or foreign) writer put in the fields, ``decisions()`` returns a decision whose arrays
    fit N and T + 1 and whose chosen/truncation indices are inside them — or raises ``LogReadError``; never an
    IndexError/ValueError deep in replay."""
    from hardware.ros_messages import new

    msg = new(
        "cautery_msgs/msg/Rollouts",
        plan_id="fuzz",
        seed=1,
        n_rollouts=f["n_rollouts"],
        n_points=f["n_points"],
        positions=np.zeros(f["n_positions"], np.float32),
        step_rewards=np.zeros(f["n_rewards"], np.float32),
        returns=np.zeros(f["n_returns"]),
        chosen=f["chosen"],
        truncation_index=f["truncation_index"],
        mean_deltas=np.zeros(f["n_mean"]),
        std_deltas=np.zeros(f["n_std"]),
        status="planned",
    )
    path = tmp_path / "fuzz.mcap"
    path.unlink(missing_ok=True)
    with TrialLogWriter(path) as w:
        w.log(LogTopic.ROLLOUTS, msg)
    try:
        (d,) = TrialLog.open(path).decisions()
    except LogReadError as e:  # names the file, the topic and the plan
        assert str(path) in str(e) and "/planner/rollouts: plan 'fuzz'" in str(e), str(e)
        return
    n, p = f["n_rollouts"], f["n_points"]
    assert n >= 1 and p >= 2 and d.rollouts.shape == (n, p, 3) and d.returns.shape == (n,)
    assert d.mean_deltas.shape == d.std_deltas.shape == (p - 1,)
    assert 0 <= d.chosen < n and d.chosen_trajectory.shape == (p, 3)
    if d.truncation_index is not None:
        assert 1 <= d.truncation_index <= p - 1
        assert d.waypoints is not None and d.waypoints.shape == (d.truncation_index + 1, 3)


def test_a_logged_message_that_does_not_decode_names_the_file_the_topic_and_the_message(tmp_path: Path) -> None:
    """Bytes that are not a message of the topic's type (a foreign or damaged writer) are refused by the reader
    naming the log file, the topic, the message's sequence number and its type — a researcher with a folder
    of logs learns which one."""
    path = tmp_path / "trial-bad-summary.mcap"
    p = _plan(3, PlanStatus.PLANNED)
    with TrialLogWriter(path) as w:
        for topic, msg in plan_messages(p, t=10.0, plan_id="p1", input_stamp=9.0):
            w.log(topic, b"\x00\x01\x00\x00garbage" if topic is LogTopic.PLAN_SUMMARY else msg)
    log = TrialLog.open(path)
    what = "/planner/summary: message #1 (cautery_msgs/msg/PlanSummary) does not decode"
    pattern = re.escape(f"trial log {path}: {what}")
    with pytest.raises(LogReadError, match=pattern):
        log.planner_inputs()
    with pytest.raises(LogReadError, match=pattern):
        log.decisions()
    (raw,) = log.messages(LogTopic.PLAN_SUMMARY, decode=False)
    with pytest.raises(LogReadError, match=pattern):
        raw.decoded()


def test_a_plan_lost_in_a_damaged_record_is_not_blamed_on_the_trial(tmp_path: Path) -> None:
    """The chunk that held the plan fails its CRC: "no plan … the trial ended before planning" blamed the trial;
    the file's summary counts the plan, so the message says the file lost it, and names the damage."""
    from mcap.reader import make_reader

    from runtime.trial_log import WriterSettings

    path = tmp_path / "plan.mcap"
    frame = _frame(100.0, 1)
    with TrialLogWriter(path, {"trial_id": "lost-plan"}, WriterSettings(chunk_size=4096)) as w:
        _log_inputs(w, frame, np.zeros((256, 3), np.float32))
        plan = _plan(3, PlanStatus.PLANNED)
        for topic, msg in plan_messages(plan, t=101.0, plan_id="p", input_stamp=frame.timestamp):
            w.log(topic, msg)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    rollouts_channel = next(c.id for c in summary.channels.values() if c.topic == LogTopic.ROLLOUTS.value)
    chunk = next(ci for ci in summary.chunk_indexes if rollouts_channel in ci.message_index_offsets)
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length - 20] ^= 0xFF  # inside its compressed records
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    lost = r"summary counts 1 plan\(s\) there, lost in a damaged record: 1 corrupt"
    with pytest.raises(LogReadError, match=lost) as e:
        TrialLog.open(bad).planner_inputs()
    assert "the trial ended before planning" not in str(e.value)
    with pytest.raises(LogReadError, match="the trial ended before planning, or the log was cut before the plan"):
        empty = tmp_path / "empty.mcap"
        with TrialLogWriter(empty, {"trial_id": "no-plan"}) as w:
            _log_inputs(w, frame, np.zeros((256, 3), np.float32))
        TrialLog.open(empty).planner_inputs()
