"""What a trial log reader accepts: only logs of this runtime's log format, and only messages logged for this
runtime's definition of their type — real files written by ``TrialLogWriter`` (or rewritten with ``mcap``'s
own writer) and read back; the CLI (``cautery log``, ``cautery replay``) as subprocesses."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import Writer

import runtime.trial_log.writer as writer_module
from hardware.ros_messages import typestore
from runtime.replay import replay_log
from runtime.trial_log import LOG_FORMAT, LogReadError, LogTopic, TrialLog, TrialLogWriter
from runtime.trial_log import builders as b
from runtime.trial_log.reader import log_format_problem, type_definition_problem
from runtime.trial_log.summary import log_info
from runtime.trial_log.timeline import log_timeline
from runtime.trial_log.topics import TOPICS

# The RIHS01 hash of every logged type in LOG_FORMAT "cautery-trial-log/1". A changed .msg (or a new ROS
# distribution's definition) changes its hash: the logs already written then hold bytes of the old layout, and
# this runtime refuses to decode them. Such a change must bump LOG_FORMAT and update this table with it.
PINNED_FORMAT = "cautery-trial-log/1"
PINNED_HASHES = {
    "sensor_msgs/msg/Image": "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",
    "sensor_msgs/msg/CameraInfo": "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275",
    "cautery_msgs/msg/DepthFrameInfo": "RIHS01_a12976a19bf967ca847d44ceee24a761261ad0b8e6b448af69f373d4863de9a4",
    "sensor_msgs/msg/PointCloud2": "RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5",
    "tf2_msgs/msg/TFMessage": "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
    "sensor_msgs/msg/JointState": "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
    "lbr_fri_idl/msg/LBRJointPositionCommand": (
        "RIHS01_e291f8c58a8214c80ae5760397b4e8d0d3c0441fac36abf9ac4a7d34d215462a"
    ),
    "lbr_fri_idl/msg/LBRState": "RIHS01_fd177ecc6baa43da48eb4def81ca8527febc5f5d5c9b6a0fcd8b27933377e3e0",
    "cautery_msgs/msg/Rollouts": "RIHS01_7d56aad5105f658c03e3c883e926e4914aa49da13e62794f793f64287fc906c1",
    "nav_msgs/msg/Path": "RIHS01_1957a5bb3cee5da65c4e52e52b65a93df227efce4c20f8458b36e73066ca334b",
    "cautery_msgs/msg/PlanSummary": "RIHS01_16c6591205bdfbe5bd32b51a71fe6c7a15b59c07b6b7df7e3ccbab9bd9cc72e4",
    "cautery_msgs/msg/GateResult": "RIHS01_25b0cce2d2642423b4bedcd467c9fba8228d535890c7860b2a74bd5fe9d523d1",
    "geometry_msgs/msg/PoseStamped": "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    "cautery_msgs/msg/SafetyEvent": "RIHS01_bec214305f489e179d4507e8a6ea2a754720122a00e405b6ac09d5e58a112e44",
    "cautery_msgs/msg/TrialEvent": "RIHS01_24da16559f52cd3688e17ecddea4fbcbfd63b5b10d6b137491f836f35274fe20",
    "cautery_msgs/msg/OperatorAction": "RIHS01_749978cd0bc6045153e7f0512384726b8e2a59853dcc25dfe21791a204e78bc4",
    "cautery_msgs/msg/CauteryCommand": "RIHS01_f7d2d0634d60ebe59ccb24bed245591dd9c699a8b13cda4a988c04d5d75d5d83",
    "cautery_msgs/msg/CauteryStatus": "RIHS01_9fc8a314e627571d421fe08c6a16146012bdad60b18837ae3e1341e2c02476f9",
    "cautery_msgs/msg/EStop": "RIHS01_96d925254e85d7e9cfcb69a5ddc0bb53138513e7d455eb0145f1c710283fcfe1",
    "cautery_msgs/msg/SimTruth": "RIHS01_f8242f8e46df391e1d0d30d570e1a35ef827027b9e53958e2cabee8578b60320",
    "cautery_msgs/msg/SimEvent": "RIHS01_161d582d146fc3b75b2f35bf5158543e708f09864c334a6136a0d8344ee00711",
}
OTHER_HASH = "RIHS01_" + "ab" * 32


def test_every_logged_type_still_has_the_definition_of_its_log_format() -> None:
    """A .msg changed without a new LOG_FORMAT would make every log already written misread or refused."""
    assert LOG_FORMAT == PINNED_FORMAT, "LOG_FORMAT changed: pin the new format's type hashes here"
    logged = {spec.msg_type for spec in TOPICS.values()}
    assert logged == set(PINNED_HASHES), "a logged type was added or removed: bump LOG_FORMAT, pin its hashes"
    changed = {t: typestore().hash_rihs01(t) for t in logged if typestore().hash_rihs01(t) != PINNED_HASHES[t]}
    assert not changed, f"definitions changed under {LOG_FORMAT}: {changed} — bump LOG_FORMAT and re-pin"


def _write_log(path: Path) -> Path:
    """A small closed trial log: trial events and joint states."""
    t0 = 1_700_000_000 * 10**9
    with TrialLogWriter(path, {"trial_id": "format-1", "cell": "sim"}) as w:
        for i in range(20):
            w.log(LogTopic.JOINT_STATES, b.joint_state_msg(1.0, np.full(7, 0.01 * i)), stamp_ns=t0 + i * 10**6)
        for i, state in enumerate(("preflight", "capture", "done")):
            w.log(LogTopic.TRIAL_EVENTS, b.trial_event_msg(1.0, "format-1", state), stamp_ns=t0 + i * 10**7)
        w.close("success")
    return path


def _rewrite(
    src: Path,
    dst: Path,
    *,
    library: str | None = None,
    trial: Callable[[dict[str, str]], dict[str, str]] | None = None,
    hashes: dict[str, str] | None = None,
) -> Path:
    """``src`` copied record by record with ``mcap``'s own reader and writer, changing the header's library,
    the ``cautery.trial`` record (``trial(entries)``), or the ``topic_type_hash`` of some topics."""
    with open(src, "rb") as fin, open(dst, "wb") as fout:
        reader = make_reader(fin)
        header = reader.get_header()
        w = Writer(fout)
        w.start(profile=header.profile, library=header.library if library is None else library)
        for m in reader.iter_metadata():
            entries = dict(m.metadata)
            if m.name == "cautery.trial" and trial is not None:
                entries = trial(entries)
            w.add_metadata(m.name, entries)
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            assert schema is not None
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                meta = dict(channel.metadata)
                if hashes and channel.topic in hashes:
                    meta["topic_type_hash"] = hashes[channel.topic]
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id], meta
                )
            w.add_message(channels[channel.id], message.log_time, message.data, message.publish_time, message.sequence)
        w.finish()
    return dst


@pytest.fixture(scope="module")
def good_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _write_log(tmp_path_factory.mktemp("format") / "good.mcap")


def _cli(module: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, timeout=120)


# --------------------------------------------------------------------------------------------- log format
def test_a_log_of_this_format_is_read(good_log: Path) -> None:
    log = TrialLog.open(good_log)
    assert log.log_format == LOG_FORMAT and log.format_problem == ""
    assert len(list(log.messages(LogTopic.JOINT_STATES))) == 20
    assert all(t.definition_problem == "" and t.type_hash.startswith("RIHS01_") for t in log.topics.values())


def test_a_log_of_another_format_is_refused_by_every_reader_but_info(
    good_log: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(writer_module, "LOG_FORMAT", "cautery-trial-log/99")  # a later runtime's writer
    path = _write_log(tmp_path / "later.mcap")
    monkeypatch.undo()
    why = "written in log format 'cautery-trial-log/99'; this runtime reads 'cautery-trial-log/1' only"
    with pytest.raises(LogReadError, match=why) as e:
        TrialLog.open(path)
    assert e.value.path == str(path)
    with pytest.raises(LogReadError, match=why):
        log_timeline(path)
    with pytest.raises(LogReadError, match=why):
        replay_log(path)
    info = log_info(path)  # still summarised, and flagged
    assert info.log_format == "cautery-trial-log/99" and why in info.format_problem
    assert f"FORMAT    {info.format_problem}" in info.render()
    assert info.to_dict()["format_problem"] == info.format_problem
    assert TrialLog.open(path, any_format=True).message_count == 23
    assert log_info(good_log).format_problem == "" and "FORMAT" not in log_info(good_log).render()

    cli = _cli("runtime.cli.log_cli", "timeline", str(path))
    assert cli.returncode == 2 and why in cli.stderr, cli.stderr
    cli = _cli("runtime.cli.log_cli", "info", str(path))
    assert cli.returncode == 0 and why in cli.stdout, cli.stderr


def test_another_programs_mcap_file_is_not_a_trial_log(good_log: Path, tmp_path: Path) -> None:
    path = _rewrite(good_log, tmp_path / "other.mcap", library="some recorder 2.0", trial=lambda m: {})
    with pytest.raises(LogReadError, match=r"not a trial log of this runtime: no cautery.trial record .*'some rec"):
        TrialLog.open(path)
    assert log_info(path).log_format is None


def test_the_trial_record_names_the_format_and_the_header_only_without_one(good_log: Path, tmp_path: Path) -> None:
    """The header has no checksum: a damaged byte in its library does not refuse a log whose record is intact;
    the header is read only when the record is gone (a damaged metadata record)."""
    damaged = _rewrite(good_log, tmp_path / "damaged-header.mcap", library="cautery-runtime (\x00autery-trial-log/1)")
    assert TrialLog.open(damaged).log_format == LOG_FORMAT
    later = _rewrite(good_log, tmp_path / "later.mcap", trial=lambda m: {**m, "log_format": "cautery-trial-log/2"})
    with pytest.raises(LogReadError, match="written in log format 'cautery-trial-log/2'"):
        TrialLog.open(later)
    no_format = {"trial": lambda m: {k: v for k, v in m.items() if k != "log_format"}}
    assert TrialLog.open(_rewrite(good_log, tmp_path / "no-record.mcap", **no_format)).log_format == LOG_FORMAT
    later_header = "cautery-runtime (cautery-trial-log/3); mcap-python 9"
    later = _rewrite(good_log, tmp_path / "later-header.mcap", library=later_header, **no_format)
    with pytest.raises(LogReadError, match="written in log format 'cautery-trial-log/3'"):
        TrialLog.open(later)


_FORMATS = st.one_of(st.none(), st.just(LOG_FORMAT), st.text(max_size=30))


@given(record=_FORMATS, header=_FORMATS, library=st.text(max_size=40))
def test_a_file_is_read_exactly_when_what_it_names_is_this_format(
    record: str | None, header: str | None, library: str
) -> None:
    problem = log_format_problem(record, header, library)
    found = record if record is not None else header
    assert (problem == "") == (found == LOG_FORMAT)
    if problem and found is not None:
        assert repr(found) in problem and repr(LOG_FORMAT) in problem
    elif problem:
        assert repr(library) in problem


# ------------------------------------------------------------------------------------- type definitions
def test_a_topic_logged_for_another_definition_is_not_decoded(good_log: Path, tmp_path: Path) -> None:
    topic = LogTopic.JOINT_STATES.value
    path = _rewrite(good_log, tmp_path / "old-joints.mcap", hashes={topic: OTHER_HASH})
    log = TrialLog.open(path)
    info = log.topics[topic]
    assert info.type_hash == OTHER_HASH
    ours = typestore().hash_rihs01("sensor_msgs/msg/JointState")
    for text in (topic, OTHER_HASH, ours, "definition changed"):
        assert text in info.definition_problem
    with pytest.raises(LogReadError, match="logged as sensor_msgs/msg/JointState with type hash RIHS01_abab") as e:
        list(log.messages(topic))
    assert e.value.path == str(path)
    raw = list(log.messages(topic, decode=False))  # the bytes are still there, undecoded
    assert len(raw) == 20 and raw[0].msg is None
    with pytest.raises(LogReadError, match="definition changed"):
        raw[0].decoded()
    with pytest.raises(LogReadError, match="definition changed"):
        log.last(topic)
    assert [m.msg.state for m in log.messages(LogTopic.TRIAL_EVENTS)] == ["preflight", "capture", "done"]
    rendered = log_info(path).render()
    assert "ANOTHER DEFINITION" in rendered and info.definition_problem in rendered


def test_a_channel_without_a_recorded_hash_is_decoded_by_its_type_name(good_log: Path, tmp_path: Path) -> None:
    topic = LogTopic.JOINT_STATES.value
    path = _rewrite(good_log, tmp_path / "no-hash.mcap", hashes={topic: ""})
    log = TrialLog.open(path)
    assert log.topics[topic].definition_problem == "" and len(list(log.messages(topic))) == 20


@given(logged=st.one_of(st.just(""), st.text(max_size=80)), msg_type=st.sampled_from(sorted(PINNED_HASHES)))
def test_a_definition_is_refused_exactly_when_a_recorded_hash_differs(logged: str, msg_type: str) -> None:
    problem = type_definition_problem("/t", msg_type, logged)
    assert (problem == "") == (logged in ("", PINNED_HASHES[msg_type]))
    assert type_definition_problem("/t", msg_type, PINNED_HASHES[msg_type]) == ""
