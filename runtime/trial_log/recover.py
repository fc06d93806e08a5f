"""``recover``: rewrite a killed trial's log as a complete MCAP (like ``mcap recover``).

Every record the reader can read (:func:`runtime.trial_log.reader.iter_records`: complete, CRC-checked
chunks up to the truncated end, past any corrupt record it could skip) is copied in file order into a new file
with chunk indexes, statistics and summary, plus a ``cautery.recovered`` metadata record (source, bytes kept,
why the source ended, the corrupt records skipped) and a fresh ``rosbag2`` record. Schemas and channels are
taken from the whole source first (a complete log repeats them in its summary), so the messages after a corrupt
chunk that held their channel record are kept too. The source's ``cautery.trial_end`` is copied when it
exists; a killed trial has none, so the recovered log still says it did not close cleanly.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.writer import IndexType, Writer

from runtime.trial_log.errors import LogReadError, TrialLogError
from runtime.trial_log.metadata import ROSBAG2_METADATA_KEY, MetadataName, rosbag2_metadata_yaml
from runtime.trial_log.reader import ScanProgress, iter_records
from runtime.trial_log.writer import LogCompression

__all__ = ["RecoverReport", "recover"]


@dataclass(frozen=True)
class RecoverReport:
    """What :func:`recover` kept.

    Attributes:
        source, output: the files.
        messages, attachments, metadata_records: records copied.
        source_truncated: the source ended in a partial or corrupt record.
        source_readable_bytes: bytes of the source that were readable [B].
        reason: why the source ended early ("" when it was complete).
        damaged: the corrupt records of the source that were skipped (their messages are not in the output).
        orphaned: messages whose channel the source no longer describes anywhere (not copied).
    """

    source: Path
    output: Path
    messages: int
    attachments: int
    metadata_records: int
    source_truncated: bool
    source_readable_bytes: int
    reason: str
    damaged: tuple[str, ...] = ()
    orphaned: int = 0


def recover(
    path: str | Path,
    out: str | Path,
    compression: LogCompression = LogCompression.ZSTD,
    chunk_size: int = 1024 * 1024,
) -> RecoverReport:
    """Copy the readable part of the log ``path`` into a new complete log ``out`` (which must not exist).

    Raises:
        LogReadError: ``path`` is not an MCAP file.
        TrialLogError: ``out`` exists or cannot be written.
    """
    src, dst = Path(path), Path(out)
    if src.resolve() == dst.resolve():
        raise TrialLogError(f"recover: output {dst} is the source; write to a new file")
    try:
        fin = open(src, "rb")
    except OSError as e:
        raise LogReadError(str(src), f"cannot open: {e.strerror or e}") from e
    try:
        fout = open(dst, "xb")
    except OSError as e:
        fin.close()
        raise TrialLogError(f"recover: cannot create {dst}: {e.strerror or e}") from e
    status = ScanProgress()
    source_schemas: dict[int, Schema] = {}  # every schema and channel the source holds, by id
    source_channels: dict[int, Channel] = {}
    orphaned = 0
    counts: dict[int, int] = {}
    schemas: dict[int, tuple[int, str]] = {}  # source id → (new id, type)
    channels: dict[int, tuple[int, Channel]] = {}
    n_msg = n_att = n_meta = 0
    start_ns: int | None = None
    end_ns = 0
    try:
        with fin, fout:
            for r in iter_records(fin, ScanProgress()):  # first pass: what the source describes, wherever it is
                if isinstance(r, Schema):
                    source_schemas.setdefault(r.id, r)
                elif isinstance(r, Channel):
                    source_channels.setdefault(r.id, r)
            fin.seek(0)
            w = Writer(fout, chunk_size=chunk_size, compression=compression.mcap(), index_types=IndexType.ALL)
            started = False

            def register_channel(cid: int) -> bool:
                ch = source_channels.get(cid)
                if ch is None:
                    return False
                sch = source_schemas.get(ch.schema_id)
                if sch is not None and ch.schema_id not in schemas:
                    schemas[ch.schema_id] = (w.register_schema(sch.name, sch.encoding, sch.data), sch.name)
                sid = schemas[ch.schema_id][0] if ch.schema_id in schemas else 0
                channels[cid] = (w.register_channel(ch.topic, ch.message_encoding, sid, dict(ch.metadata)), ch)
                return True

            for r in iter_records(fin, status):
                if isinstance(r, Header):
                    if not started:
                        w.start(profile=r.profile, library=f"{r.library}; recovered by runtime.trial_log")
                        started = True
                    continue
                if not started:
                    raise LogReadError(str(src), "no MCAP header record before the data")
                if isinstance(r, Channel):
                    if r.id not in channels:
                        register_channel(r.id)
                elif isinstance(r, Message):
                    if r.channel_id not in channels and not register_channel(r.channel_id):
                        orphaned += 1  # no channel record anywhere in the source: its topic is unknown
                        continue
                    cid = channels[r.channel_id][0]
                    w.add_message(cid, r.log_time, r.data, r.publish_time, r.sequence)
                    counts[r.channel_id] = counts.get(r.channel_id, 0) + 1
                    start_ns = r.log_time if start_ns is None else min(start_ns, r.log_time)
                    end_ns = max(end_ns, r.log_time)
                    n_msg += 1
                elif isinstance(r, Attachment):
                    w.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)
                    n_att += 1
                elif isinstance(r, Metadata) and r.name not in (
                    MetadataName.ROSBAG2.value,
                    MetadataName.RECOVERED.value,
                ):
                    w.add_metadata(r.name, dict(r.metadata))
                    n_meta += 1
            if not started:
                raise LogReadError(str(src), f"no MCAP header record ({status.reason})")
            w.add_metadata(
                MetadataName.RECOVERED.value,
                {
                    "source": str(src),
                    "source_size_bytes": str(status.size_bytes),
                    "source_readable_bytes": str(status.readable_bytes),
                    "source_truncated": str(status.truncated).lower(),
                    "reason": status.reason,
                    "messages": str(n_msg),
                    "source_damaged_records": str(len(status.damaged)),
                    "source_unread_messages": str(sum(status.unread.values())),
                    "damage": "; ".join(status.damaged)[:2000],
                    "orphaned_messages": str(orphaned),
                },
            )
            topics = {}
            for cid, (_, ch) in channels.items():
                msg_type = next((name for sid, (_, name) in schemas.items() if sid == ch.schema_id), "")
                topics[ch.topic] = (
                    msg_type,
                    ch.metadata.get("offered_qos_profiles", ""),
                    ch.metadata.get("topic_type_hash", ""),
                    counts.get(cid, 0),
                )
            bag = rosbag2_metadata_yaml(
                dst.name, start_ns or 0, end_ns, topics, custom_data={"recovered_from": src.name}
            )
            w.add_metadata(MetadataName.ROSBAG2.value, {ROSBAG2_METADATA_KEY: bag})
            w.finish()  # type: ignore[no-untyped-call]
    except BaseException:
        dst.unlink(missing_ok=True)  # no half-written recovery left behind
        raise
    return RecoverReport(
        src,
        dst,
        n_msg,
        n_att,
        n_meta,
        status.truncated,
        status.readable_bytes,
        status.reason,
        tuple(status.damaged),
        orphaned,
    )
