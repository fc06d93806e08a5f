"""Crash safety of the trial log: a writer process SIGKILLed mid-trial leaves a file whose messages up to the
last second are readable (and recoverable into a complete MCAP); the reader survives any truncation or
corruption of a file (Hypothesis) and returns an in-order prefix of what was written."""

from __future__ import annotations

import dataclasses
import io
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk

from runtime.trial_log import (
    LogReadError,
    LogTopic,
    MetadataName,
    TrialLog,
    TrialLogWriter,
    WriterSettings,
    log_timeline,
    recover,
)
from runtime.trial_log import builders as b

RATE_HZ = 200.0
RUN_S = 3.0

_CHILD = r"""
import sys, time
import numpy as np
from runtime.trial_log import LogTopic, TrialLogWriter, WriterSettings
from runtime.trial_log import builders as b

# chunks far larger than 3 s of data: only the periodic flush can make the last second readable
settings = WriterSettings(chunk_size=4 * 2**20)
w = TrialLogWriter(sys.argv[1], {"trial_id": "killed", "rate_hz": sys.argv[2]}, settings)
w.attach("calibration.json", b'{"format": 1}', "application/json")
print("ready", flush=True)
period = 1.0 / float(sys.argv[2])
next_t = time.monotonic()
i = 0
while True:
    i += 1
    w.log(LogTopic.JOINT_STATES, b.joint_state_msg(time.time(), np.full(7, i * 1e-4)))
    w.log(LogTopic.JOINT_COMMAND, b.joint_command_msg(np.full(7, i * 1e-4)))
    next_t += period
    time.sleep(max(0.0, next_t - time.monotonic()))
"""


def _contiguous_from_one(seqs: list[int]) -> bool:
    return seqs == list(range(1, len(seqs) + 1))


def test_sigkill_leaves_every_message_older_than_a_second_readable(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(path), str(RATE_HZ)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(RUN_S)
        kill_ns = time.time_ns()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL

    log = TrialLog.open(path)
    assert log.truncated and not log.complete and not log.closed_cleanly and log.trial_end is None
    assert log.trial["trial_id"] == "killed"
    cal = log.attachment("calibration.json")
    assert cal is not None and cal.verified
    for topic in (LogTopic.JOINT_STATES, LogTopic.JOINT_COMMAND):
        msgs = list(log.messages(topic))
        seqs = [m.sequence for m in msgs]
        assert _contiguous_from_one(seqs), f"{topic.value}: gaps in {seqs[:5]}…{seqs[-5:]}"
        # nothing older than ~1 s before the kill is missing: the readable messages run up to kill - 1 s
        assert msgs[-1].log_time_ns >= kill_ns - 1_000_000_000, (kill_ns - msgs[-1].log_time_ns) * 1e-9
        assert len(msgs) >= RATE_HZ * (RUN_S - 1.0) * 0.8  # ~200 Hz for ~2 s at least, on a loaded machine
        for m in msgs[:: max(1, len(msgs) // 20)]:  # data intact: message i carries i * 1e-4
            values = m.msg.position if topic is LogTopic.JOINT_STATES else m.msg.joint_position
            assert abs(float(values[0]) - m.sequence * 1e-4) < 1e-12

    out = tmp_path / "recovered.mcap"
    report = recover(path, out)
    assert report.source_truncated and report.messages == log.message_count and report.attachments == 1
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == log.message_count
    rec = TrialLog.open(out)
    assert rec.complete and not rec.truncated and not rec.closed_cleanly  # honest: the trial never ended
    assert rec.metadata(MetadataName.RECOVERED) is not None and rec.trial["trial_id"] == "killed"
    assert [m.data for m in rec.messages(decode=False)] == [m.data for m in log.messages(decode=False)]


@pytest.fixture(scope="module")
def small_chunked_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    """A complete log of 400 messages in many small chunks, and its message count."""
    path = tmp_path_factory.mktemp("trunc") / "full.mcap"
    with TrialLogWriter(path, {"trial_id": "t"}, WriterSettings(chunk_size=4096)) as w:
        w.attach("calibration.json", b"{}", "application/json")
        for i in range(200):
            w.log(
                LogTopic.JOINT_STATES, b.joint_state_msg(1.0 + i * 0.005, [i * 1e-3] * 7), stamp_ns=10**18 + i
            )
            w.log(LogTopic.TRIAL_EVENTS, b.trial_event_msg(1.0, "t", f"s{i}"), stamp_ns=10**18 + i)
    return path, 400


def _check_prefix(path: Path, total: int) -> TrialLog | None:
    try:
        log = TrialLog.open(path)
    except LogReadError:
        return None
    by_topic: dict[str, list[int]] = {}
    for m in log.messages():
        by_topic.setdefault(m.topic, []).append(m.sequence)
    for topic, seqs in by_topic.items():
        if log.damaged:  # a skipped corrupt chunk leaves a gap; what is read is still in order
            assert seqs == sorted(set(seqs)), topic
        else:
            assert _contiguous_from_one(seqs), topic
    assert log.message_count == sum(len(s) for s in by_topic.values()) <= total
    return log


@given(frac=st.floats(0.0, 1.0))
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_any_truncation_reads_an_in_order_prefix(
    small_chunked_log: tuple[Path, int], tmp_path: Path, frac: float
) -> None:
    full, total = small_chunked_log
    data = full.read_bytes()
    cut = int(frac * len(data))
    p = tmp_path / f"cut_{cut}.mcap"
    p.write_bytes(data[:cut])
    log = _check_prefix(p, total)
    if cut >= 200:  # past the header and the first metadata record, the file opens
        assert log is not None
    if log is not None:
        assert log.truncated == (cut < len(data)) and log.complete == (cut == len(data))
        assert log.status.readable_bytes <= cut
        if cut == len(data):
            assert log.message_count == total and log.closed_cleanly


@given(offset=st.integers(8, 10_000_000), value=st.integers(0, 255))
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_a_corrupt_byte_never_crashes_the_reader(
    small_chunked_log: tuple[Path, int], tmp_path: Path, offset: int, value: int
) -> None:
    full, total = small_chunked_log
    data = full.read_bytes()
    buf = bytearray(data)
    i = offset % len(buf)
    buf[i] = value if value != buf[i] else (value + 1) % 256
    p = tmp_path / "corrupt.mcap"
    p.write_bytes(bytes(buf))
    _check_prefix(p, total)  # only LogReadError may escape; whatever is returned is an in-order prefix


def _chunks(path: Path) -> list[tuple[int, int]]:
    """(start offset, length) [B] of every chunk, from the file's own index (mcap's reader)."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return sorted((c.chunk_start_offset, c.chunk_length) for c in summary.chunk_indexes)


@pytest.mark.parametrize("where", ["data", "crc"])
def test_a_corrupt_chunk_is_skipped_and_named_and_the_rest_is_read(
    small_chunked_log: tuple[Path, int], tmp_path: Path, where: str
) -> None:
    """One bad sector in a complete log: the chunk it hits is lost, named with its offset — not everything after
    it (the reader used to stop there and call the log truncated, NOT closed cleanly)."""
    from runtime.trial_log import log_info

    full, total = small_chunked_log
    chunks = _chunks(full)
    start, length = chunks[len(chunks) // 2]
    buf = bytearray(full.read_bytes())
    # the compressed records near the chunk's end, or its CRC field (opcode, length, 3 × u64, then the u32 CRC)
    i = start + length - 20 if where == "data" else start + 9 + 24
    buf[i] ^= 0xFF
    p = tmp_path / "one_bad_chunk.mcap"
    p.write_bytes(bytes(buf))
    log = _check_prefix(p, total)
    assert log is not None
    assert log.complete and not log.truncated and log.closed_cleanly
    assert len(log.damaged) == 1 and f"at offset {start}" in log.damaged[0], log.damaged
    # what the read found is handed out read-only: no caller can clear the damage it was told of
    assert log.status.damaged == log.damaged and isinstance(log.status.damaged, tuple)
    with pytest.raises(dataclasses.FrozenInstanceError):
        log.status.truncated = True  # type: ignore[misc]
    with pytest.raises(TypeError):
        log.status.unread["x"] = 1  # type: ignore[index]
    assert 0 < total - log.message_count < total // 4  # one chunk's messages lost, not the rest of the log
    seqs = [m.sequence for m in log.messages(LogTopic.JOINT_STATES.value, decode=False)]
    assert seqs[0] == 1 and seqs[-1] == 200  # before and after the bad chunk
    info = log_info(p)
    assert info.damaged == log.damaged and "DAMAGED   1 corrupt record(s) skipped" in info.render()
    tl = log_timeline(p)  # the timeline says its messages are missing, too (it listed what it read, silently)
    assert tl.damaged == log.damaged and tl.to_dict()["damaged"] == list(log.damaged)
    assert f"DAMAGED: 1 corrupt record(s) skipped, their messages lost (the rest was read): {log.damaged[0]}" in (
        tl.render()
    )
    out = tmp_path / "recovered.mcap"
    report = recover(p, out)
    assert report.damaged == log.damaged and report.messages == log.message_count and report.orphaned == 0
    rec = TrialLog.open(out)
    assert rec.complete and not rec.damaged and rec.message_count == log.message_count
    assert rec.metadata(MetadataName.RECOVERED)["source_damaged_records"] == "1"


def test_a_corrupt_record_with_no_record_after_it_ends_the_read(
    small_chunked_log: tuple[Path, int], tmp_path: Path
) -> None:
    """A corrupt chunk whose length is hit too frames nothing after it. The read never goes on from a guessed
    offset: in a complete file it goes on from the next record the file's intact (CRC-checked) summary indexes;
    without one (a killed writer's file) it stops there, as truncated, and says why."""
    full, total = small_chunked_log
    chunks = _chunks(full)
    start, length = chunks[3]
    buf = bytearray(full.read_bytes())
    buf[start + length - 20] ^= 0xFF  # its records do not unpack
    buf[start + 1] ^= 0x01  # and its length is one byte off: no record header where it now ends
    p = tmp_path / "bad_length.mcap"
    p.write_bytes(bytes(buf))
    log = _check_prefix(p, total)
    assert log is not None and log.complete and not log.truncated
    assert len(log.damaged) == 1 and f"at offset {start}" in log.damaged[0] and "no record follows it" in log.damaged[0]
    assert f"read on from offset {chunks[4][0]}, the next record the file's intact summary indexes" in log.damaged[0]
    killed = tmp_path / "bad_length_killed.mcap"
    killed.write_bytes(bytes(buf[: chunks[-1][0]]))  # no summary: a killed writer's file
    log = _check_prefix(killed, total)
    assert log is not None and log.truncated and not log.complete
    assert f"at offset {start}" in log.status.reason and "no record follows it" in log.status.reason


def test_not_an_mcap_file_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "x.mcap"
    p.write_bytes(b"PK\x03\x04 definitely a zip")
    with pytest.raises(LogReadError, match="not an MCAP file"):
        TrialLog.open(p)
    with pytest.raises(LogReadError, match="cannot open"):
        TrialLog.open(tmp_path / "absent.mcap")


@given(offset=st.integers(8, 10_000_000), value=st.integers(0, 255), cut=st.floats(0.0, 1.0))
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_log_info_and_recover_survive_any_corrupt_or_cut_file(
    small_chunked_log: tuple[Path, int], tmp_path: Path, offset: int, value: int, cut: float
) -> None:
    """What ``cautery log info`` and ``cautery log recover`` do with a damaged file: a summary / a complete
    copy of the readable prefix, or a ``TrialLogError`` naming the file (exit status 2) — never a traceback."""
    from runtime.trial_log import TrialLogError, log_info

    full, total = small_chunked_log
    buf = bytearray(full.read_bytes())
    i = offset % len(buf)
    buf[i] = value if value != buf[i] else (value + 1) % 256
    p = tmp_path / "damaged.mcap"
    p.write_bytes(bytes(buf[: max(1, int(cut * len(buf)))]))
    try:
        info = log_info(p)
    except LogReadError as e:
        assert str(p) in str(e)
    else:
        assert 0 <= info.message_count <= total and info.readable_bytes <= info.size_bytes
        assert info.dropped >= -1
    out = tmp_path / "recovered.mcap"
    out.unlink(missing_ok=True)
    try:
        report = recover(p, out)
    except TrialLogError:
        assert not out.exists()  # no half-written recovery left behind
        return
    rec = TrialLog.open(out, any_format=True)  # a damaged header with the trial record cut off names no format
    assert rec.complete and rec.message_count == report.messages <= total


def _inserted(data: bytes, at: int, record: bytes) -> bytes:
    """``record`` inserted at offset ``at`` as a writer that wrote it would have: the data section's CRC
    recomputed, the footer's offsets moved past it and its summary CRC with them (a byte inserted later, with
    none of that, is damage — which those CRCs find)."""
    import struct
    import zlib

    new = bytearray(data[:at] + record + data[at:])
    end = _data_end(bytes(new))
    new[end + 9 : end + 13] = struct.pack("<I", zlib.crc32(bytes(new[:end])))
    footer = len(new) - 8 - 29
    summary_start, summary_offset_start = (v + len(record) for v in struct.unpack_from("<QQ", new, footer + 9))
    struct.pack_into("<QQ", new, footer + 9, summary_start, summary_offset_start)
    crc = zlib.crc32(bytes(new[footer : footer + 25]), zlib.crc32(bytes(new[summary_start:footer])))
    struct.pack_into("<I", new, footer + 25, crc)
    return bytes(new)


def _insert_after_header(path: Path, record: bytes, out: Path) -> None:
    import struct

    data = path.read_bytes()
    _, length = struct.unpack_from("<BQ", data, 8)  # the header record, right after the magic
    out.write_bytes(_inserted(data, 8 + 9 + length, record))


def test_a_private_record_is_skipped_as_the_spec_says_and_a_stray_message_is_damage(
    small_chunked_log: tuple[Path, int], tmp_path: Path
) -> None:
    import struct

    full, total = small_chunked_log
    private = tmp_path / "private.mcap"  # opcodes 0x80-0xFF are application records: readers skip them
    _insert_after_header(full, bytes([0x80]) + struct.pack("<Q", 4) + b"abcd", private)
    log = TrialLog.open(private)
    assert log.message_count == total and not log.damaged and not log.truncated
    # a message record outside any chunk in a chunked log is corruption (e.g. an index record whose opcode
    # flipped to 0x05): skipped and named, never read as a message
    body = struct.pack("<HIQQ", 1, 999, 10**18, 10**18) + b"\x00\x01\x00\x00garbage"
    data = full.read_bytes()
    start, _ = _chunks(full)[0]
    after = start + 9 + struct.unpack_from("<Q", data, start + 1)[0]  # just past the first chunk
    stray = tmp_path / "stray.mcap"
    stray.write_bytes(_inserted(data, after, bytes([0x05]) + struct.pack("<Q", len(body)) + body))
    log = TrialLog.open(stray)
    assert len(log.damaged) == 1 and "a message outside a chunk" in log.damaged[0], log.damaged
    assert log.message_count == total


def _data_end(data: bytes) -> int:
    """Offset [B] of the DataEnd record (where a killed writer's file would end: no summary after it)."""
    import struct

    offset = 8
    while offset < len(data):
        op, length = struct.unpack_from("<BQ", data, offset)
        if op == Opcode.DATA_END:
            return offset
        offset += 9 + length
    raise AssertionError("no DataEnd record")


def test_messages_on_a_channel_defined_in_a_corrupt_chunk_of_a_killed_log_are_counted(tmp_path: Path) -> None:
    """A channel's Schema and Channel records are in the chunk of its first message, and only a complete file
    repeats them in its summary. A killed writer's file whose first chunk is corrupt: the later messages of the
    channels defined there are read but have no topic — they used to vanish from ``log info``, the timeline and
    replay; they are counted per channel id, and said to be unreadable."""
    from runtime.trial_log import log_info

    full = tmp_path / "full.mcap"
    with TrialLogWriter(full, {"trial_id": "t"}, WriterSettings(chunk_size=4096)) as w:
        for i in range(60):  # topic A alone first, well over a chunk: A is defined in chunk 1, B is not
            w.log(LogTopic.JOINT_STATES, b.joint_state_msg(1.0 + i * 0.005, [i * 1e-3] * 7), stamp_ns=10**18 + i)
        for i in range(60, 260):
            w.log(LogTopic.JOINT_STATES, b.joint_state_msg(1.0 + i * 0.005, [i * 1e-3] * 7), stamp_ns=10**18 + i)
            w.log(LogTopic.TRIAL_EVENTS, b.trial_event_msg(1.0, "t", f"s{i}"), stamp_ns=10**18 + i)
    with open(full, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    ids = {ch.topic: cid for cid, ch in summary.channels.items()}
    a_id, b_id = ids[LogTopic.JOINT_STATES.value], ids[LogTopic.TRIAL_EVENTS.value]
    start, length = _chunks(full)[0]
    data = full.read_bytes()
    chunk1 = next(r for r in StreamReader(io.BytesIO(data), emit_chunks=True).records if isinstance(r, Chunk))
    in_chunk1 = breakup_chunk(chunk1, validate_crc=True)  # what chunk 1 holds, from the intact file
    defined = {r.id for r in in_chunk1 if isinstance(r, Channel)}
    a_in_chunk1 = sum(1 for r in in_chunk1 if isinstance(r, Message) and r.channel_id == a_id)
    assert defined == {a_id} and 0 < a_in_chunk1 < 260  # the construction: only A is defined in chunk 1
    buf = bytearray(data[: _data_end(data)])  # killed before DataEnd: no summary repeating the channels
    buf[start + length - 20] ^= 0xFF  # and chunk 1's compressed records are corrupt
    p = tmp_path / "killed_bad_first_chunk.mcap"
    p.write_bytes(bytes(buf))

    log = TrialLog.open(p)
    assert log.truncated and not log.complete
    assert len(log.damaged) == 1 and f"at offset {start}" in log.damaged[0], log.damaged
    lost = 260 - a_in_chunk1
    assert dict(log.orphaned) == {a_id: lost}
    assert LogTopic.JOINT_STATES.value not in log.topics and log.topics[LogTopic.TRIAL_EVENTS.value].count == 200
    assert log.message_count == 200 and b_id not in log.orphaned
    said = (
        f"{lost} message(s) on 1 channel(s) whose definition was in a corrupt record cannot be read "
        f"(channel id {a_id}: {lost})"
    )
    info = log_info(p)
    assert dict(info.orphaned) == {a_id: lost} and info.to_dict()["orphaned"] == {str(a_id): lost}
    assert said in info.render()
    tl = log_timeline(p)
    assert dict(tl.orphaned) == {a_id: lost} and said in tl.render()
    report = recover(p, tmp_path / "recovered.mcap")  # the same count recover calls orphaned
    assert report.orphaned == lost and report.messages == log.message_count


def _flipped(full: Path, dest: Path, at: int, mask: int) -> Path:
    buf = bytearray(full.read_bytes())
    buf[at] ^= mask
    dest.write_bytes(bytes(buf))
    return dest


def test_a_chunk_whose_opcode_byte_flipped_is_damage_not_a_record_to_skip(
    small_chunked_log: tuple[Path, int], tmp_path: Path
) -> None:
    """0x06 (chunk) with one bit flipped reads 0x46 — a reserved opcode no MCAP version we write has. It was
    skipped as a future record, silently: the chunk's messages gone, the log "complete, closed cleanly"."""
    from runtime.trial_log import log_info

    full, total = small_chunked_log
    start, _ = _chunks(full)[3]
    p = _flipped(full, tmp_path / "opcode.mcap", start, 0x40)
    log = _check_prefix(p, total)
    assert log is not None and log.complete and not log.truncated
    assert len(log.damaged) == 1 and "(opcode 0x46, " in log.damaged[0] and f"at offset {start}" in log.damaged[0]
    assert 0 < sum(log.unread.values()) == total - log.message_count  # the summary's counts say how many
    assert set(log.unread) <= {LogTopic.JOINT_STATES.value, LogTopic.TRIAL_EVENTS.value}
    rendered = log_info(p).render()
    assert "DAMAGED   1 corrupt record(s) skipped" in rendered and "summary counts were not read" in rendered
    assert "DAMAGED: " in log_timeline(p).render()


def test_a_chunk_length_that_runs_past_the_end_skips_to_the_next_indexed_record(
    small_chunked_log: tuple[Path, int], tmp_path: Path
) -> None:
    """A flipped bit in a chunk's length field of a complete file: the reader called everything after it a
    killed trial's lost end (TRUNCATED, NOT closed cleanly); the file's intact summary says where the next
    chunk starts, so one chunk is lost, not the rest of the log."""
    full, total = small_chunked_log
    chunks = _chunks(full)
    start, _ = chunks[len(chunks) // 2]
    p = _flipped(full, tmp_path / "length.mcap", start + 1 + 6, 0x01)  # a high byte of the u64 record length
    log = _check_prefix(p, total)
    assert log is not None and log.complete and not log.truncated and log.closed_cleanly
    assert len(log.damaged) == 1 and f"corrupt record at offset {start}" in log.damaged[0], log.damaged
    assert f"read on from the next record it indexes, at offset {chunks[len(chunks) // 2 + 1][0]}" in log.damaged[0]
    seqs = [m.sequence for m in log.messages(LogTopic.JOINT_STATES.value, decode=False)]
    assert seqs[-1] == 200 and 0 < total - log.message_count < total // 4
    assert sum(log.unread.values()) == total - log.message_count
    # without an intact summary there is nothing to resume from: the file reads as cut there
    data = bytearray(p.read_bytes())
    data[-12] ^= 0xFF  # inside the footer's summary CRC
    q = tmp_path / "length-no-summary.mcap"
    q.write_bytes(bytes(data))
    cut = TrialLog.open(q)
    assert cut.truncated and "runs" in cut.status.reason and cut.message_count < log.message_count


def test_a_changed_byte_no_record_checks_is_found_by_the_data_sections_crc(
    small_chunked_log: tuple[Path, int], tmp_path: Path
) -> None:
    """An attachment's bytes and a metadata record have no CRC of their own that the reader checks: the data
    section's CRC (the writer records it) finds a changed byte there."""
    from runtime.trial_log import log_info

    full, _ = small_chunked_log
    data = full.read_bytes()
    at = data.index(b'"trial_id"') if b'"trial_id"' in data else data.index(b"trial_id")
    p = _flipped(full, tmp_path / "metadata.mcap", at + 2, 0x01)  # the key's text: still a valid record
    log = TrialLog.open(p, any_format=True)
    assert log.complete and len(log.damaged) == 1 and "data section's CRC does not match" in log.damaged[0]
    rendered = log_info(p).render()
    # no record was skipped and every message was read: the damage is named without a loss it did not cause
    # (helper-59: "1 corrupt record(s) skipped, their messages lost" beside all 43563 messages read)
    assert "DAMAGED   1 sign(s) of damage where no record was skipped: the data section's CRC" in rendered, rendered
    assert "messages lost" not in rendered and log.message_count == TrialLog.open(full).message_count
    tl = log_timeline(p).render()
    assert "DAMAGED: 1 sign(s) of damage where no record was skipped" in tl and "missing below" not in tl
    assert TrialLog.open(full).damaged == ()


def test_a_recovered_file_says_what_its_source_had_lost(small_chunked_log: tuple[Path, int], tmp_path: Path) -> None:
    """``log recover`` of a damaged log wrote a complete file that read as intact (no DAMAGED anywhere); the
    loss is in its ``cautery.recovered`` record, and every reader shows it."""
    from runtime.replay import _log_damage
    from runtime.trial_log import log_info

    full, _ = small_chunked_log
    start, length = _chunks(full)[2]
    src = _flipped(full, tmp_path / "damaged.mcap", start + length - 20, 0xFF)
    out = tmp_path / "recovered.mcap"
    recover(src, out)
    rec = TrialLog.open(out)
    assert rec.complete and rec.damaged == ()
    assert rec.recovered_loss.startswith(f"recovered from {src}, which had 1 corrupt record(s)")
    info = log_info(out)
    assert f"RECOVERED {rec.recovered_loss}" in info.render() and info.to_dict()["recovered_loss"]
    assert f"RECOVERED: {rec.recovered_loss}" in log_timeline(out).render()
    assert rec.recovered_loss in _log_damage(rec)
    intact = tmp_path / "from-intact.mcap"
    recover(full, intact)
    assert TrialLog.open(intact).recovered_loss == ""


def test_a_changed_attachment_is_named_once_and_marked_in_the_summary(
    small_chunked_log: tuple[Path, int], tmp_path: Path
) -> None:
    """An attachment whose bytes no longer have the sha256 the writer recorded was listed as "UNVERIFIED" (the
    word for one without a record) in a log called clean; it is damage, named once (the data section's CRC,
    which it also breaks, is not counted a second time)."""
    from runtime.trial_log import log_info

    full, _ = small_chunked_log
    data = full.read_bytes()
    at = data.index(b"calibration.json") + len("calibration.json")
    at = data.index(b"{}", at)  # the attachment's two bytes, after its name and media type
    p = _flipped(full, tmp_path / "attachment.mcap", at, 0x01)
    log = TrialLog.open(p)
    assert len(log.damaged) == 1 and log.damaged[0].startswith("attachment calibration.json: its bytes' sha256")
    rendered = log_info(p).render()
    assert "sha256 MISMATCH (damaged)" in rendered and "DAMAGED" in rendered
    assert "sha256 ok" in log_info(full).render()


def _summary_record(data: bytes, opcode: int) -> int:
    """Offset [B] of the first record with ``opcode`` in the file's summary section."""
    import struct

    footer = len(data) - 8 - 29
    (pos,) = struct.unpack_from("<Q", data, footer + 9)
    while pos < footer:
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == opcode:
            return int(pos)
        pos += 9 + length
    raise AssertionError(f"no record 0x{opcode:02x} in the summary")


def test_a_damaged_summary_is_named_and_its_counts_are_not_believed(
    small_chunked_log: tuple[Path, int], tmp_path: Path
) -> None:
    """A flipped bit in the summary's per-channel counts read as "256 message(s) … were not read" (a loss that
    did not happen): the counts are compared only when the summary matches its CRC."""
    full, total = small_chunked_log
    data = full.read_bytes()
    import struct

    at = _summary_record(data, Opcode.STATISTICS) + 9 + 42 + 4 + 2  # the first channel's message count (u64)
    (count,) = struct.unpack_from("<Q", data, at)
    p = tmp_path / "summary.mcap"
    p.write_bytes(data[:at] + struct.pack("<Q", count + 128) + data[at + 8 :])  # one bit more: 128 "unread"
    log = TrialLog.open(p)
    assert log.message_count == total and dict(log.unread) == {}
    assert log.damaged == ("the file's summary does not match its CRC: its message counts are not compared "
                           "with the messages read",)  # fmt: skip
    # a writer that recorded no summary CRC: its counts cannot be known to be as written, so neither are they
    buf = bytearray(p.read_bytes())
    buf[len(buf) - 8 - 4 : len(buf) - 8] = b"\x00\x00\x00\x00"  # the footer's summary_crc
    q = tmp_path / "summary-no-crc.mcap"
    q.write_bytes(bytes(buf))
    log = TrialLog.open(q)
    assert log.message_count == total and dict(log.unread) == {} and log.damaged == ()


def test_a_data_end_whose_length_flipped_reads_on_from_the_summary(
    small_chunked_log: tuple[Path, int], tmp_path: Path
) -> None:
    """The data end record is the last record before the summary: with its length hit there was no indexed
    record left to read on from, and the whole file read as a killed trial's."""
    full, total = small_chunked_log
    end = _data_end(full.read_bytes())
    p = _flipped(full, tmp_path / "data-end.mcap", end + 1 + 6, 0x01)
    log = TrialLog.open(p)
    assert log.complete and not log.truncated and log.closed_cleanly and log.message_count == total
    assert len(log.damaged) == 1 and f"corrupt record at offset {end}" in log.damaged[0], log.damaged


def test_a_damaged_byte_in_the_format_record_is_damage_not_another_version(
    small_chunked_log: tuple[Path, int], tmp_path: Path
) -> None:
    """The trial record's 'cautery-trial-log/1' with its last byte flipped read as a log of another version
    (refused: "read it with the runtime version that wrote it"); the header names this format and the data
    section's CRC says a byte changed, so it is read, and the damage named."""
    full, total = small_chunked_log
    data = full.read_bytes()
    at = data.index(b"cautery-trial-log/1", data.index(b"log_format")) + len("cautery-trial-log/1") - 1
    p = _flipped(full, tmp_path / "format-byte.mcap", at, 0x01)
    log = TrialLog.open(p)
    assert log.log_format == "cautery-trial-log/1" and log.format_problem == "" and log.message_count == total
    assert any("log_format 'cautery-trial-log/0' is not the header's" in d for d in log.damaged), log.damaged
    assert any(d.startswith("the data section's CRC does not match") for d in log.damaged), log.damaged
    # ... also once recovered (the copy has no data CRC: its record says what its source lost) and in a killed
    # writer's file (no data end, so no CRC to check): both were refused as another version's
    out = tmp_path / "format-byte-recovered.mcap"
    recover(p, out)
    assert TrialLog.open(out).log_format == "cautery-trial-log/1"
    killed = tmp_path / "format-byte-killed.mcap"
    killed.write_bytes(p.read_bytes()[: _data_end(p.read_bytes())])
    cut = TrialLog.open(killed)
    assert cut.truncated and cut.log_format == "cautery-trial-log/1" and cut.message_count == total


def test_a_damaged_file_end_after_the_trial_ended_is_not_called_a_killed_trial(
    small_chunked_log: tuple[Path, int], tmp_path: Path
) -> None:
    """helper-59: the closing magic (or the footer) of a cleanly closed trial's log damaged — `log info` said
    "NOT closed cleanly (killed or crashed)" beside "outcome success". Its end record is read: the trial ended,
    the file's end is what is damaged. A log cut in the middle (a killed trial) still reads as killed."""
    from runtime.trial_log import log_info

    full, _ = small_chunked_log
    data = full.read_bytes()
    end = tmp_path / "magic.mcap"
    end.write_bytes(data[:-1] + bytes([data[-1] ^ 0xFF]))
    info = log_info(end)
    assert not info.closed_cleanly and info.trial_ended
    assert "the trial ended (its end record is intact), the file's end is damaged or cut" in info.render()
    assert "killed or crashed" not in info.render() and info.to_dict()["trial_ended"] is True
    killed = tmp_path / "killed.mcap"
    killed.write_bytes(data[: len(data) // 2])
    k = log_info(killed)
    assert not k.trial_ended and "NOT closed cleanly (killed or crashed)" in k.render()
