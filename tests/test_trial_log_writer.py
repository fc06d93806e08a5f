"""Trial-log writer: metadata and attachments read back, rosbag2 compatibility (rosbags' rosbag2 MCAP
storage and bag-directory readers), the caller never waits for a stalled disk, drops are counted and
reported, flushing makes recent messages readable while the log is open, close is idempotent, I/O errors
surface."""

from __future__ import annotations

import hashlib
import logging
import threading
import time
from pathlib import Path
from typing import IO, Any, cast

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.rosbag2 import Reader as BagReader
from rosbags.rosbag2.storage_mcap import McapReader as Rosbag2McapStorage

from hardware.ros_messages import MsgType, encode, typestore
from runtime.trial_log import (
    AttachmentName,
    InvalidLogInput,
    LogTopic,
    MetadataName,
    TrialLog,
    TrialLogError,
    TrialLogWriter,
    UnknownTopic,
    WriterSettings,
    log_info,
)
from runtime.trial_log import builders as b

CELL_YAML = b"name: sim\nkind: sim\nrobot:\n  model: med7\n"
CALIB = b'{"format": 1, "T_base_camera": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}'


class StallableFile:
    """A real file whose ``write`` blocks while ``stall`` is set (up to 3 s: a stalled disk), or fails."""

    def __init__(self, path: Path) -> None:
        self._f = open(path, "xb")  # noqa: SIM115
        self.stall = threading.Event()
        self.blocked = threading.Event()
        self.fail = False
        self.closed = False

    def write(self, data: bytes) -> int:
        if self.closed:  # as a real file does
            raise ValueError("write to closed file")
        if self.fail:
            raise OSError(28, "No space left on device")
        give_up = time.monotonic() + 3.0  # a stalled disk, bounded so that a blocking log() fails, not hangs
        while self.stall.is_set() and time.monotonic() < give_up:
            self.blocked.set()
            time.sleep(0.002)
        self.blocked.clear()
        return self._f.write(data)

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        self.closed = True
        self._f.close()


def _on(disk: StallableFile, path: Path, settings: WriterSettings) -> TrialLogWriter:
    """A writer whose file is ``disk``."""
    return TrialLogWriter(path, {"trial_id": path.stem}, settings, stream=cast(IO[bytes], disk))


def _js(i: int) -> Any:
    return b.joint_state_msg(1000.0 + i * 0.005, np.full(7, i * 1e-3))


def _write_sample(path: Path, n: int = 50) -> None:
    with TrialLogWriter(path, {"trial_id": "t-1", "seed": "42"}) as w:
        w.attach(AttachmentName.CELL_CONFIG.value, CELL_YAML, "application/yaml")
        w.attach(AttachmentName.CALIBRATION.value, CALIB, "application/json")
        w.add_metadata(MetadataName.MODELS, {"encoder": "a" * 64, "policy": "b" * 64})
        for i in range(n):
            w.log(LogTopic.JOINT_STATES, _js(i), stamp_ns=10**18 + i * 5_000_000)
        w.log(LogTopic.TF_STATIC, b.transforms_msg(1000.0, [("base", "task", np.eye(4))]), stamp_ns=10**18)
        w.log(LogTopic.TRIAL_EVENTS, b.trial_event_msg(1000.0, "t-1", "done"), stamp_ns=10**18 + 10**9)
        # raw CDR bytes, as received from the wire
        raw = encode(MsgType.LBR_JOINT_POSITION_COMMAND, b.joint_command_msg(np.zeros(7)))
        w.log(LogTopic.JOINT_COMMAND, raw, stamp_ns=10**18 + 500_000_000)
        w.close("success", {"cut_registered": "true"})


def test_metadata_and_attachments_read_back(tmp_path: Path) -> None:
    path = tmp_path / "trial.mcap"
    _write_sample(path)
    log = TrialLog.open(path)
    assert log.closed_cleanly and log.profile == "ros2"
    assert log.trial["trial_id"] == "t-1" and log.trial["seed"] == "42" and log.trial["log_format"]
    end = log.trial_end
    assert end is not None and end["outcome"] == "success" and end["cut_registered"] == "true"
    assert end["messages"] == "53" and end["dropped"] == "0"
    assert log.metadata(MetadataName.MODELS) == {"encoder": "a" * 64, "policy": "b" * 64}
    cal = log.attachment(AttachmentName.CALIBRATION)
    assert cal is not None and cal.data == CALIB and cal.media_type == "application/json" and cal.verified
    assert cal.sha256 == hashlib.sha256(CALIB).hexdigest()
    assert log.attachments[AttachmentName.CELL_CONFIG.value].text() == CELL_YAML.decode()
    assert (
        log.topics["/lbr/joint_states"].count == 50 and log.topics["/lbr/command/joint_position"].count == 1
    )
    seqs = [m.sequence for m in log.messages(LogTopic.JOINT_STATES)]
    assert seqs == list(range(1, 51))
    first = log.first(LogTopic.JOINT_STATES)
    assert first is not None and first.log_time_ns == 10**18 and list(first.msg.position) == [0.0] * 7
    # the same through the real mcap reader (indexed, via the summary)
    with open(path, "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        assert summary is not None and summary.statistics is not None
        assert summary.statistics.message_count == 53 and summary.statistics.attachment_count == 2
        assert {a.name: a.data for a in r.iter_attachments()}[AttachmentName.CELL_CONFIG.value] == CELL_YAML
        names = [m.name for m in r.iter_metadata()]
    assert names[0] == "cautery.trial" and names[-2:] == ["cautery.trial_end", "rosbag2"]
    assert names.count("cautery.attachment") == 2


def test_rosbag2_storage_reader_reads_topics_qos_and_messages(tmp_path: Path) -> None:
    """rosbags' implementation of rosbag2's MCAP storage plugin reads the file: profile, channels, QoS."""
    path = tmp_path / "trial.mcap"
    _write_sample(path)
    storage = Rosbag2McapStorage(path)
    storage.open()
    try:
        conns = {c.topic: c for c in storage.connections}
        assert conns["/lbr/joint_states"].msgtype == "sensor_msgs/msg/JointState"
        qos = conns["/tf_static"].ext.offered_qos_profiles
        assert len(qos) == 1 and qos[0].durability == QosDurability.TRANSIENT_LOCAL
        assert qos[0].reliability == QosReliability.RELIABLE and qos[0].depth == 1
        js = conns["/lbr/joint_states"].ext.offered_qos_profiles[0]
        assert js.reliability == QosReliability.BEST_EFFORT
        got = [(c.topic, ts, raw) for c, ts, raw in storage.messages(list(conns.values()))]
    finally:
        storage.close()
    assert len(got) == 53
    js_msgs = [
        typestore().deserialize_cdr(raw, "sensor_msgs/msg/JointState") for t, _, raw in got if "joint_st" in t
    ]
    assert [round(float(m.position[0]), 6) for m in js_msgs] == [round(i * 1e-3, 6) for i in range(50)]


def test_embedded_rosbag2_metadata_makes_a_bag_directory(tmp_path: Path) -> None:
    """The ``rosbag2`` record is a valid metadata.yaml: a bag directory made of it and the file opens with
    rosbags' rosbag2 reader with the right counts and types."""
    bag = tmp_path / "bag"
    bag.mkdir()
    path = bag / "trial.mcap"
    _write_sample(path)
    rec = TrialLog.open(path).metadata(MetadataName.ROSBAG2)
    assert rec is not None
    (bag / "metadata.yaml").write_text(rec["serialized_metadata"])
    with BagReader(bag) as reader:
        assert reader.message_count == 53
        counts = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert counts["/lbr/joint_states"] == ("sensor_msgs/msg/JointState", 50)
        assert counts["/trial/events"] == ("cautery_msgs/msg/TrialEvent", 1)
        assert sum(1 for _ in reader.messages()) == 53
        assert reader.duration == 10**9 + 1  # first at 1e18, last at 1e18 + 1 s


def test_log_never_waits_for_a_stalled_disk(tmp_path: Path) -> None:
    path = tmp_path / "slow.mcap"
    disk = StallableFile(path)
    w = _on(disk, path, WriterSettings(flush_interval_s=0.05))
    disk.stall.set()
    w.log(LogTopic.JOINT_STATES, _js(0))
    assert disk.blocked.wait(2.0), "the writer thread never reached the disk"
    durations = []
    msgs = [_js(i) for i in range(1, 2001)]
    t_loop = time.perf_counter()
    for m in msgs:
        t0 = time.perf_counter()
        assert w.log(LogTopic.JOINT_STATES, m)
        durations.append(time.perf_counter() - t0)
        assert durations[-1] < 0.5, f"log() waited {durations[-1]:.3f} s for the stalled disk"
    loop = time.perf_counter() - t_loop
    assert disk.blocked.is_set(), "the disk was released early: the test proves nothing"
    # the disk stays stalled throughout: a log() that waited for it would take until the release
    assert max(durations) < 0.5 and loop < 1.0, (max(durations), loop)
    assert w.stats().queued >= 1900
    disk.stall.clear()
    report = w.close("success")
    assert report.complete and report.stats.total_written == 2001 and report.ok and report.problem is None
    assert TrialLog.open(path).topics["/lbr/joint_states"].count == 2001


def test_full_queue_drops_are_counted_and_reported(tmp_path: Path) -> None:
    path = tmp_path / "drops.mcap"
    disk = StallableFile(path)
    w = _on(disk, path, WriterSettings(max_queue=16, flush_interval_s=0.02))
    disk.stall.set()
    w.log(LogTopic.JOINT_STATES, _js(0))
    assert disk.blocked.wait(2.0)
    accepted = [w.log(LogTopic.JOINT_STATES, _js(i)) for i in range(1, 101)]
    assert accepted[:16] == [True] * 16 and not any(accepted[16:])
    st = w.stats()
    assert st.dropped == {"/lbr/joint_states": 84} and st.queue_high_water == 16
    disk.stall.clear()
    deadline = time.monotonic() + 3.0
    while w.stats().queued:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    assert w.log(LogTopic.JOINT_STATES, _js(101))  # room again; its sequence number is 102
    report = w.close("aborted")
    assert not report.ok and report.stats.total_dropped == 84 and report.problem == "84 message(s) dropped (queue full)"
    end = TrialLog.open(path).trial_end
    assert (
        end is not None and end["dropped"] == "84" and '"/lbr/joint_states": 84' in end["dropped_per_topic"]
    )
    info = log_info(path)
    (js,) = [t for t in info.topics if t.topic == "/lbr/joint_states"]
    assert (js.count, js.gaps, info.dropped) == (18, 84, 84)  # the sequence numbers show the drops too


def test_recent_messages_are_readable_while_the_log_is_open(tmp_path: Path) -> None:
    """Periodic flushing: within ~flush interval a logged message is on disk in a complete chunk."""
    path = tmp_path / "open.mcap"
    w = TrialLogWriter(path, {"trial_id": "live"}, WriterSettings(flush_interval_s=0.1))
    try:
        w.attach("calibration.json", CALIB, "application/json")
        for i in range(10):
            w.log(LogTopic.JOINT_STATES, _js(i))
        deadline = time.monotonic() + 3.0
        while True:
            log = TrialLog.open(path)
            if (
                log.topics.get("/lbr/joint_states") is not None
                and log.topics["/lbr/joint_states"].count == 10
            ):
                break
            assert time.monotonic() < deadline, "messages not flushed within 3 s"
            time.sleep(0.05)
        assert log.truncated and not log.complete and not log.closed_cleanly
        assert log.trial["trial_id"] == "live" and log.attachment("calibration.json") is not None
    finally:
        w.close()
    assert TrialLog.open(path).closed_cleanly


def test_close_is_idempotent_and_late_calls_are_counted(tmp_path: Path) -> None:
    path = tmp_path / "close.mcap"
    w = TrialLogWriter(path, {"a": "b"})
    w.log(LogTopic.TRIAL_EVENTS, b.trial_event_msg(1.0, "t", "preflight"))
    first = w.close("refused")
    assert w.close("other") is first and w.close() is first
    assert w.log(LogTopic.TRIAL_EVENTS, b.trial_event_msg(2.0, "t", "late")) is False
    assert w.stats().late == 1
    with pytest.raises(TrialLogError, match="closing"):
        w.attach("x.txt", b"x", "text/plain")
    log = TrialLog.open(path)
    assert log.trial_end is not None and log.trial_end["outcome"] == "refused" and log.message_count == 1


def test_context_manager_records_an_exception_as_the_outcome(tmp_path: Path) -> None:
    path = tmp_path / "exc.mcap"
    with pytest.raises(RuntimeError, match="boom"), TrialLogWriter(path) as w:
        w.log(LogTopic.TRIAL_EVENTS, b.trial_event_msg(1.0, "t", "capture"))
        raise RuntimeError("boom")
    log = TrialLog.open(path)
    assert log.closed_cleanly and log.trial_end is not None
    assert log.trial_end["outcome"] == "exception: RuntimeError"


def test_creation_refuses_overwrite_and_bad_paths(tmp_path: Path) -> None:
    path = tmp_path / "once.mcap"
    TrialLogWriter(path).close()
    with pytest.raises(TrialLogError, match="already exists"):
        TrialLogWriter(path)
    with pytest.raises(InvalidLogInput, match=r"\.mcap"):
        TrialLogWriter(tmp_path / "x.bag")
    with pytest.raises(TrialLogError, match="cannot create"):
        TrialLogWriter(tmp_path / "missing_dir" / "x.mcap")
    with pytest.raises(InvalidLogInput, match="metadata"):
        TrialLogWriter(tmp_path / "m.mcap", {"k": 1})  # type: ignore[dict-item]
    with pytest.raises(InvalidLogInput, match="max_queue"):
        WriterSettings(max_queue=3)


def test_wrong_topics_and_types_are_programming_errors(tmp_path: Path) -> None:
    with TrialLogWriter(tmp_path / "t.mcap") as w:
        with pytest.raises(UnknownTopic, match="'/nope'.*'/lbr/joint_states'"):
            w.log("/nope", _js(0))
        with pytest.raises(InvalidLogInput, match="sensor_msgs/msg/JointState"):
            w.log(LogTopic.JOINT_STATES, b.trial_event_msg(1.0, "t", "x"))
        with pytest.raises(InvalidLogInput, match="stamp_ns"):
            w.log(LogTopic.JOINT_STATES, _js(0), stamp_ns=-5)
        w.add_topic("/debug/point", "geometry_msgs/msg/PointStamped")
        assert w.log("/debug/point", b"\x00\x01\x00\x00" + bytes(36))  # raw CDR on an added topic
    assert (
        TrialLog.open(tmp_path / "t.mcap").topics["/debug/point"].msg_type == "geometry_msgs/msg/PointStamped"
    )


def test_unencodable_message_is_counted_not_fatal(tmp_path: Path) -> None:
    path = tmp_path / "enc.mcap"
    bad = _js(0)
    bad.name = [1, 2, 3]  # not strings: CDR encoding fails in the writer thread
    with TrialLogWriter(path) as w:
        w.log(LogTopic.JOINT_STATES, bad)
        w.log(LogTopic.JOINT_STATES, _js(1))
    log = TrialLog.open(path)
    assert log.topics["/lbr/joint_states"].count == 1
    assert log.trial_end is not None and log.trial_end["encode_errors"] == '{"/lbr/joint_states": 1}'
    assert "JointState" in log.trial_end["first_encode_error"]


def _on_a_full_disk(path: Path, settings: WriterSettings) -> TrialLogWriter:
    """A writer whose disk fills up at its first message: returned once the writer has noticed."""
    disk = StallableFile(path)
    w = _on(disk, path, settings)
    disk.fail = True
    w.log(LogTopic.JOINT_STATES, _js(0))
    deadline = time.monotonic() + 3.0
    while w.healthy:
        assert time.monotonic() < deadline, "the writer did not notice the failing disk"
        time.sleep(0.01)
    return w


def test_disk_errors_stop_the_writer_and_surface_at_close(tmp_path: Path) -> None:
    w = _on_a_full_disk(tmp_path / "full.mcap", WriterSettings(flush_interval_s=0.02))
    assert w.log(LogTopic.JOINT_STATES, _js(1))  # the caller is never blocked nor raised at
    with pytest.raises(TrialLogError, match="No space left"):
        w.close("success")
    report = w.close()  # a second call does not raise
    assert not report.complete and report.stats.error is not None and "No space" in report.stats.error
    assert not report.ok and report.problem is not None and "No space" in report.problem


def test_after_a_disk_error_the_writer_keeps_the_cause_and_says_it_once(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """A failed flush closes the file; the writer must not retry it on every poll (each retry failing on the
    closed file, burying the disk's error under 'write to closed file' and flooding the operator's stderr)."""
    with caplog.at_level(logging.ERROR, logger="runtime.trial_log.writer"):
        w = _on_a_full_disk(tmp_path / "full.mcap", WriterSettings(flush_interval_s=0.02, poll_interval_s=0.005))
        time.sleep(0.3)  # ~60 idle polls of the writer thread
        assert w.stats().error is not None and "No space left" in w.stats().error
        with pytest.raises(TrialLogError, match="No space left"):
            w.close("success")
    stopped = [r for r in caplog.records if "writer stopped" in r.getMessage()]
    assert len(stopped) == 1, [r.getMessage() for r in stopped]
