"""Reading a trial log back: messages by topic (decoded), attachments, metadata — also of a killed trial.

:meth:`TrialLog.open` reads the file record by record from the start (it does not need the summary): each
record's length is checked against the file size before it is read, and every chunk's CRC is checked when it
is unpacked. A file whose writer was killed ends in a partial record (or a partial chunk): everything before
it is returned and :attr:`TrialLog.truncated` is True. A record that does not unpack (a flipped bit, a bad
sector: its CRC or its compression fails) but whose length frames it — the next record's header follows it —
is skipped and named in :attr:`TrialLog.damaged` (its messages are lost; everything after it is read); only
when no record header follows does the read stop there, as truncated. A channel is defined (Schema and Channel
records) in the chunk of its first message, and repeated in the summary of a complete file only: in a killed
writer's file, the later messages of a channel whose defining chunk is corrupt are read but cannot be given a
topic or a type — they are counted per channel id in :attr:`TrialLog.orphaned` (``recover``'s ``orphaned``)
and named by :func:`damage_summary`, never dropped silently. A complete file ends with the footer and
the closing magic. Messages come in file order (the order of the writer's ``log()`` calls), decoded with
:func:`hardware.ros_messages.decode` (the project's typestore), or raw.

What this runtime reads is checked, not assumed. :meth:`TrialLog.open` refuses a file that is not a trial log
of this log format (:data:`~runtime.trial_log.metadata.LOG_FORMAT`: the ``cautery.trial`` record's
``log_format``, and the one the header's library names) — a log of another version of the runtime, or another
program's MCAP file, would be read as if its layout were ours (``any_format=True`` opens it anyway, for
``cautery log info``, which says so). And a channel whose recorded ``topic_type_hash`` (RIHS01, as rosbag2
records it) is not the hash of this runtime's definition of its type is refused when its messages are
decoded (:attr:`TopicInfo.definition_problem`): the bytes were written for another definition, and decoding
them with ours would misread them, silently when the sizes happen to fit. Its raw bytes can still be read.

:func:`runtime.trial_log.decision.decisions` and :func:`~runtime.trial_log.decision.planner_inputs` (also
:meth:`TrialLog.decisions`, :meth:`TrialLog.planner_inputs`) give replay the plan's inputs and its decision.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import re
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType, TracebackType
from typing import IO, TYPE_CHECKING, Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)
from mcap.stream_reader import breakup_chunk

from hardware.errors import MessageError
from hardware.ros_messages import decode, typestore
from runtime.trial_log.errors import LogReadError
from runtime.trial_log.metadata import LOG_FORMAT, MetadataName

if TYPE_CHECKING:
    from collections.abc import Mapping

    from runtime.trial_log.decision import LoggedDecision, PlannerInputs

__all__ = [
    "MCAP_MAGIC",
    "LogMessage",
    "LoggedAttachment",
    "TopicInfo",
    "ScanProgress",
    "ScanStatus",
    "TrialLog",
    "damage_summary",
    "skipped_records",
    "unread_summary",
    "log_format_problem",
    "type_definition_problem",
    "iter_records",
]

MCAP_MAGIC = b"\x89MCAP0\r\n"
_RECORD_HEAD = struct.Struct("<BQ")
_LIBRARY_FORMAT = re.compile(r"cautery-runtime \(([^)]*)\)")
"""The writer's header library: ``cautery-runtime (<log format>); mcap-python <version>``."""


@dataclass(frozen=True, eq=False)
class LogMessage:
    """One logged message.

    Attributes:
        topic: the channel's topic.
        msg_type: its ROS 2 type (the channel's schema name).
        log_time_ns, publish_time_ns: MCAP times [ns since the epoch].
        sequence: the writer's per-topic counter (1, 2, ...; a gap means drops).
        data: the CDR bytes.
        msg: the decoded message (``decode=True``), else None.
        log_path: the log file it was read from (named by a decode error; "" when unknown).
        definition_problem: why its bytes must not be decoded with this runtime's definition of ``msg_type``
            (:attr:`TopicInfo.definition_problem`), "" when they may.
    """

    topic: str
    msg_type: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes = field(repr=False)
    msg: Any = field(default=None, repr=False)
    log_path: str = field(default="", repr=False)
    definition_problem: str = field(default="", repr=False)

    def decoded(self) -> Any:
        """The message (decoding now if it was read raw); ``LogReadError`` naming the log file, the topic and
        the message's sequence number when the bytes do not decode, or were logged for another definition of
        the type (:attr:`definition_problem`)."""
        if self.msg is not None:
            return self.msg
        if self.definition_problem:
            raise LogReadError(self.log_path or "<unknown file>", self.definition_problem)
        return _decode(self.log_path, self.topic, self.msg_type, self.sequence, self.data)


@dataclass(frozen=True, eq=False)
class LoggedAttachment:
    """An attachment and its integrity.

    Attributes:
        name, media_type: as attached.
        data: the bytes.
        log_time_ns: when it was attached [ns since the epoch].
        sha256: of ``data`` as read.
        recorded_sha256: as recorded by the writer (``cautery.attachment``), or None.
    """

    name: str
    media_type: str
    data: bytes = field(repr=False)
    log_time_ns: int
    sha256: str
    recorded_sha256: str | None

    @property
    def verified(self) -> bool:
        """The bytes read are those the writer attached."""
        return self.recorded_sha256 is not None and self.recorded_sha256 == self.sha256

    def text(self) -> str:
        return self.data.decode("utf-8")


@dataclass(frozen=True)
class TopicInfo:
    """One channel of the log.

    Attributes:
        topic, msg_type: the channel.
        count: readable messages.
        first_ns, last_ns: first and last log time [ns] (0 when no message).
        qos: the ``offered_qos_profiles`` YAML.
        message_encoding, schema_encoding: ``cdr`` and ``ros2msg`` for our logs.
        type_hash: the channel's recorded ``topic_type_hash`` (RIHS01; "" when it has none).
        definition_problem: why its messages are not decoded — the recorded hash is not the hash of this
            runtime's definition of ``msg_type`` (a log of another version of the message); "" when they are
            (also when no hash was recorded: then they are decoded by the type's name alone).
    """

    topic: str
    msg_type: str
    count: int
    first_ns: int
    last_ns: int
    qos: str
    message_encoding: str
    schema_encoding: str
    type_hash: str = ""
    definition_problem: str = ""


@dataclass(frozen=True)
class ScanStatus:
    """How a linear read of the file ended (what :attr:`TrialLog.status` holds; read-only).

    Attributes:
        complete: the footer and the closing magic were read.
        truncated: the file ends in a partial or corrupt record (a killed writer).
        readable_bytes: offset just past the last complete record [B].
        size_bytes: file size [B].
        reason: why reading stopped early ("" when complete).
        damaged: the corrupt records skipped, each named with its offset, size and error (their messages are
            lost; the read went on after them) — or, when no record's own check failed, what showed the damage
            (the data section's CRC, messages the summary counts that were not read).
        unread: ``{topic: messages}`` a complete file's summary counts that were not read (in a corrupt record;
            the topic is "channel id N" when its definition was lost too); empty when every one was read.
    """

    complete: bool = False
    truncated: bool = False
    readable_bytes: int = 0
    size_bytes: int = 0
    reason: str = ""
    damaged: tuple[str, ...] = ()
    unread: Mapping[str, int] = field(default_factory=lambda: MappingProxyType({}))

    def __post_init__(self) -> None:
        object.__setattr__(self, "damaged", tuple(self.damaged))
        object.__setattr__(self, "unread", MappingProxyType(dict(self.unread)))


@dataclass
class ScanProgress:
    """What :func:`iter_records` fills in as it reads (the fields of :class:`ScanStatus`, mutable); the
    reader hands out its frozen :meth:`result`."""

    complete: bool = False
    truncated: bool = False
    readable_bytes: int = 0
    size_bytes: int = 0
    reason: str = ""
    damaged: list[str] = field(default_factory=list)
    unread: dict[str, int] = field(default_factory=dict)

    def result(self) -> ScanStatus:
        """The read's outcome as it stands, frozen."""
        return ScanStatus(
            self.complete, self.truncated, self.readable_bytes, self.size_bytes, self.reason,
            tuple(self.damaged), dict(self.unread),
        )  # fmt: skip


_DATA_CRC_MISMATCH = "the data section's CRC does not match"
_SKIPPED = "corrupt record"
"""How :func:`iter_records` names a record it skipped (its messages lost); every other damage entry is a sign of
changed bytes that cost no record (a CRC, a summary, an attachment's hash, a format byte)."""
_FOOTER_BYTES = _RECORD_HEAD.size + 20  # opcode, length, summary_start, summary_offset_start, summary_crc
_DATA_END_BYTES = _RECORD_HEAD.size + 4  # opcode, length, data_section_crc


def _parse(op: int, body: bytes) -> Any:
    s = ReadDataStream(io.BytesIO(body))
    if op == Opcode.HEADER:
        return Header.read(s)
    if op == Opcode.FOOTER:
        return Footer.read(s)
    if op == Opcode.SCHEMA:
        return Schema.read(s)
    if op == Opcode.CHANNEL:
        return Channel.read(s)
    if op == Opcode.MESSAGE:
        return Message.read(s, len(body))
    if op == Opcode.CHUNK:
        return Chunk.read(s)
    if op == Opcode.ATTACHMENT:
        return Attachment.read(s)
    if op == Opcode.METADATA:
        return Metadata.read(s)
    if op == Opcode.STATISTICS:
        return Statistics.read(s)
    if op == Opcode.DATA_END:
        return DataEnd.read(s)
    if 0x10 <= op <= 0x7F:
        raise ValueError(f"opcode 0x{op:02x} is no record of the MCAP versions this runtime writes (a damaged byte)")
    return None  # indexes, summary offsets, private records: not needed for a linear read


def _framed_at(stream: IO[bytes], offset: int, size: int) -> bool:
    """A record header (an opcode other than the reserved 0x00, a length within the file) starts at ``offset``
    — or the file ends there; the stream is left at ``offset``. (Unknown opcodes are valid records: the MCAP
    specification has readers skip them.)"""
    if offset >= size:
        return True
    stream.seek(offset)
    head = stream.read(_RECORD_HEAD.size)
    stream.seek(offset)
    if len(head) < _RECORD_HEAD.size:
        return False
    op, length = _RECORD_HEAD.unpack(head)
    return bool(op != 0x00 and offset + _RECORD_HEAD.size + length <= size)


def _summary_offsets(stream: IO[bytes], size: int) -> list[int] | None:
    """The data-section offsets an intact summary indexes — every chunk, attachment and metadata record, and
    the data end — sorted; None when the file does not end in a footer, the closing magic and a summary whose
    CRC matches (a summary that cannot be trusted is not used). The stream's position is not kept."""
    if size < 8 + _FOOTER_BYTES + 8:
        return None
    stream.seek(size - 8)
    if stream.read(8) != MCAP_MAGIC:
        return None
    at = size - 8 - _FOOTER_BYTES
    stream.seek(at)
    raw = stream.read(_FOOTER_BYTES)
    op, length = _RECORD_HEAD.unpack_from(raw)
    if op != Opcode.FOOTER or length != 20:
        return None
    footer = Footer.read(ReadDataStream(io.BytesIO(raw[_RECORD_HEAD.size :])))
    summary_start = footer.summary_start
    if summary_start < 8 + _DATA_END_BYTES or not _summary_intact(stream, at, raw[: _RECORD_HEAD.size], footer):
        return None
    stream.seek(summary_start)
    summary = stream.read(at - summary_start)
    offsets = {summary_start - _DATA_END_BYTES, summary_start}  # the data end; the summary (a damaged data end)
    pos = 0
    while pos + _RECORD_HEAD.size <= len(summary):
        op, length = _RECORD_HEAD.unpack_from(summary, pos)
        body = summary[pos + _RECORD_HEAD.size : pos + _RECORD_HEAD.size + length]
        rs = ReadDataStream(io.BytesIO(body))
        try:
            if op == Opcode.CHUNK_INDEX:
                offsets.add(ChunkIndex.read(rs).chunk_start_offset)
            elif op == Opcode.ATTACHMENT_INDEX:
                offsets.add(AttachmentIndex.read(rs).offset)
            elif op == Opcode.METADATA_INDEX:
                offsets.add(MetadataIndex.read(rs).offset)
        except Exception:  # noqa: BLE001 - the CRC matched: a record this reader cannot parse is not an index
            pass
        pos += _RECORD_HEAD.size + length
    return sorted(o for o in offsets if 8 <= o <= summary_start)


def _summary_intact(stream: IO[bytes], footer_at: int, footer_head: bytes, footer: Footer) -> bool | None:
    """Whether the summary section ``[summary_start, footer_at)`` matches the footer's CRC (which covers it and
    the footer's opcode, length, summary_start and summary_offset_start); None when it cannot be told (no
    summary, or a writer that recorded no CRC). The stream's position is kept."""
    if footer.summary_start == 0 or footer.summary_crc == 0:
        return None
    if not 8 <= footer.summary_start <= footer_at:
        return False
    pos = stream.tell()
    try:
        stream.seek(footer.summary_start)
        summary = stream.read(footer_at - footer.summary_start)
    finally:
        stream.seek(pos)
    fields = struct.pack("<QQ", footer.summary_start, footer.summary_offset_start)
    return zlib.crc32(footer_head + fields, zlib.crc32(summary)) == footer.summary_crc


def _resume_at(stream: IO[bytes], size: int, offset: int) -> int | None:
    """Where to read on after a record at ``offset`` whose length leads nowhere: the next record the file's
    intact summary indexes (:func:`_summary_offsets`) that is framed; None without such a summary."""
    offsets = _summary_offsets(stream, size)
    if offsets is None:
        return None
    return next((o for o in offsets if o > offset and _framed_at(stream, o, size)), None)


def iter_records(stream: IO[bytes], status: ScanProgress) -> Iterator[Any]:
    """The records of an MCAP stream in file order, chunks unpacked (CRC-checked); never reads past the end.

    Yields ``Header``, ``Schema``, ``Channel``, ``Message``, ``Attachment``, ``Metadata``, ``DataEnd``,
    ``Statistics``, then ``Footer``. ``status`` is filled in when the generator ends: complete, or truncated
    with the reason, and the corrupt records it skipped (module docstring). A complete file is checked
    against itself too: the data section's CRC (when its writer recorded one) and the messages its summary
    counts per channel; what does not match is named in ``status.damaged``.
    """
    stream.seek(0, io.SEEK_END)
    size = stream.tell()
    stream.seek(0)
    status.size_bytes = size
    magic = stream.read(8)
    if magic != MCAP_MAGIC:
        raise LogReadError(getattr(stream, "name", "<stream>"), "not an MCAP file (bad magic)")
    offset = 8
    status.readable_bytes = offset
    chunked = False  # a chunk was read: every message of this file is in one
    crc: int | None = zlib.crc32(magic)  # of the data section's bytes as read (None: some were skipped)
    in_data = True  # before the data end record
    read: dict[int, int] = {}  # messages read per channel id
    topics: dict[int, str] = {}
    stats: Statistics | None = None
    while True:
        record_at = offset
        head = stream.read(_RECORD_HEAD.size)
        if len(head) < _RECORD_HEAD.size:
            status.truncated = True
            status.reason = "file ends without a footer" if not head else "file ends inside a record header"
            return
        op, length = _RECORD_HEAD.unpack(head)
        end = offset + _RECORD_HEAD.size + length
        if end > size:
            what = f"record (opcode 0x{op:02x}) at offset {offset} runs {end - size} B past the end"
            resume = _resume_at(stream, size, offset)
            if resume is None:
                status.truncated = True
                status.reason = what
                return
            status.damaged.append(
                f"{_SKIPPED} at offset {offset}: its length ({length} B) runs {end - size} B past the end of "
                f"a file that ends in an intact summary; read on from the next record it indexes, at offset "
                f"{resume} ({resume - offset} B skipped)"
            )
            stream.seek(resume)
            offset, crc = resume, None
            continue
        body = stream.read(length)
        if in_data and crc is not None and op != Opcode.DATA_END:
            crc = zlib.crc32(body, zlib.crc32(head, crc))
        try:
            if op == 0x00:
                raise ValueError("opcode 0x00 is reserved (never a record)")
            if op == Opcode.MESSAGE and chunked:
                raise ValueError("a message outside a chunk in a chunked log")
            record = _parse(op, body)
            chunked = chunked or isinstance(record, Chunk)
            records = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
        except Exception as e:  # any failure to unpack a record is corruption (zstd, lz4, struct, utf-8, ...)
            what = f"{_SKIPPED} (opcode 0x{op:02x}, {length} B) at offset {offset}: {type(e).__name__}: {e}"
            if not _framed_at(stream, end, size):  # its length leads nowhere: the framing is lost from here
                resume = _resume_at(stream, size, offset)
                if resume is None:
                    status.truncated = True
                    status.reason = f"{what}; no record follows it"
                    return
                status.damaged.append(f"{what}; no record follows it: read on from offset {resume}, the next "
                                      "record the file's intact summary indexes")
                stream.seek(resume)
                offset, crc = resume, None
                continue
            status.damaged.append(what)
            offset = end
            continue
        offset = end
        status.readable_bytes = offset
        for r in records:
            if isinstance(r, Message):
                read[r.channel_id] = read.get(r.channel_id, 0) + 1
            elif isinstance(r, Channel):
                topics.setdefault(r.id, r.topic)
            elif isinstance(r, DataEnd):
                in_data = False
                if r.data_section_crc and crc is not None and crc != r.data_section_crc and not status.damaged:
                    status.damaged.append(  # the only sign of it: no record's own check failed
                        f"{_DATA_CRC_MISMATCH} (recorded 0x{r.data_section_crc:08x}, read "
                        f"0x{crc:08x}): a byte of it changed after it was written, where no record's own check "
                        "saw it (a metadata record, an attachment, a record's header)"
                    )
            elif isinstance(r, Statistics):
                stats = r
            if r is not None:
                yield r
        if isinstance(record, Footer):
            if stream.read(8) == MCAP_MAGIC:
                status.complete = True
                status.readable_bytes = offset + 8
            else:
                status.truncated = True
                status.reason = "footer without the closing magic"
            intact = _summary_intact(stream, record_at, head, record) if stats is not None else None
            if intact is False:
                status.damaged.append(
                    "the file's summary does not match its CRC: its message counts are not compared with the "
                    "messages read"
                )
            elif intact and stats is not None:  # counts only from a summary known to be as written
                for c, n in sorted(stats.channel_message_counts.items()):
                    if n > read.get(c, 0):
                        status.unread[topics.get(c, f"channel id {c}")] = n - read.get(c, 0)
                if status.unread and not status.damaged:
                    status.damaged.append(  # the only sign of it: no record's own check failed
                        f"{unread_summary(status.unread)}: a record of the data section was lost where no check "
                        "saw it"
                    )
            return


def _decode(log_path: str, topic: str, msg_type: str, seq: int, data: bytes) -> Any:
    """``data`` decoded as ``msg_type``; ``LogReadError`` naming the file, the topic and the message."""
    try:
        return decode(msg_type, data)
    except MessageError as e:
        detail = f"{topic}: message #{seq} ({msg_type}) does not decode: {e}"
        raise LogReadError(log_path or "<unknown file>", detail) from e


def type_definition_problem(topic: str, msg_type: str, logged_hash: str) -> str:
    """Why messages of ``topic``, logged as ``msg_type`` with type hash ``logged_hash`` (RIHS01), must not be
    decoded with this runtime's definition of the type; "" when they may (the hashes agree, no hash was
    recorded, or the type is not one this runtime knows — its decode then fails on its own, naming it)."""
    if not logged_hash:
        return ""
    try:
        ours = typestore().hash_rihs01(msg_type)
    except KeyError:
        return ""
    if ours == logged_hash:
        return ""
    return (
        f"{topic}: logged as {msg_type} with type hash {logged_hash}, but this runtime's {msg_type} hashes "
        f"{ours}: the message's definition changed since the log was written, and its bytes would be misread "
        "(read the log with the runtime version that wrote it)"
    )


def log_format_problem(log_format: str | None, header_format: str | None, library: str) -> str:
    """Why a file is not a trial log this runtime reads; "" when it is.

    Args:
        log_format: the ``cautery.trial`` record's ``log_format`` (None without one): the file's format.
        header_format: the log format the header's library names (``cautery-runtime (<format>); …``; None when
            it names none): the file's format when it has no such record.
        library: the header's library, quoted when neither names a format.
    """
    found = log_format if log_format is not None else header_format
    if found is None:
        return (
            f"not a trial log of this runtime: no {MetadataName.TRIAL.value} record with a log_format, and the "
            f"header's library is {library!r} (a trial log's is 'cautery-runtime ({LOG_FORMAT}); …')"
        )
    if found != LOG_FORMAT:
        return (
            f"written in log format {found!r}; this runtime reads {LOG_FORMAT!r} only (read it with the runtime "
            "version that wrote it; `cautery log info` still summarises it)"
        )
    return ""


def unread_summary(unread: Mapping[str, int]) -> str:
    """``{topic: messages}`` not read as one phrase: "N message(s) the file's summary counts were not read
    (topic: n, …)"."""
    per = ", ".join(f"{t}: {n}" for t, n in sorted(unread.items()))
    return f"{sum(unread.values())} message(s) the file's summary counts were not read ({per})"


def skipped_records(damaged: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """The entries of a log's ``damaged`` that name a record the read skipped (its messages lost); the others
    are signs of changed bytes that cost no record (a CRC, a summary, an attachment's hash, a format byte)."""
    return tuple(d for d in damaged if d.startswith(_SKIPPED))


def damage_summary(
    damaged: tuple[str, ...] | list[str],
    orphaned: Mapping[int, int] | None = None,
    unread: Mapping[str, int] | None = None,
) -> str:
    """One line naming a log's damage ("" when there is none): how many corrupt records were skipped, and the
    first; how many messages on how many channels cannot be read because their channel's definition was in
    one of them (``orphaned``, ``{channel id: messages}``: :attr:`TrialLog.orphaned`); and how many messages the
    file's summary counts were not read (``unread``: :attr:`TrialLog.unread`)."""
    parts = []
    skipped = skipped_records(damaged)
    other = [d for d in damaged if d not in skipped]
    if skipped:
        more = " …" if len(skipped) > 1 else ""
        parts.append(
            f"{len(skipped)} corrupt record(s) skipped, their messages lost (the rest was read): {skipped[0]}{more}"
        )
    if other:  # changed bytes no record's check saw, a summary that does not match: nothing skipped for them
        more = " …" if len(other) > 1 else ""
        parts.append(f"{len(other)} sign(s) of damage where no record was skipped: {other[0]}{more}")
    if unread and not (len(other) == 1 and other[0].startswith(unread_summary(unread))):
        parts.append(unread_summary(unread))
    if orphaned:
        per = ", ".join(f"channel id {cid}: {n}" for cid, n in sorted(orphaned.items()))
        parts.append(
            f"{sum(orphaned.values())} message(s) on {len(orphaned)} channel(s) whose definition was in a corrupt "
            f"record cannot be read ({per})"
        )
    return "; ".join(parts)


class TrialLog:
    """A trial log opened for reading (use :meth:`open`; a context manager)."""

    def __init__(self, path: Path, *, any_format: bool = False) -> None:
        self._path = path
        with self._open_file() as f:
            self._scan(f)
        self.status: ScanStatus = self._progress.result()
        """How the read ended: complete, truncated, the damage found (frozen)."""
        del self._progress
        if not any_format and self.format_problem:
            raise LogReadError(str(path), self.format_problem)

    def _open_file(self) -> IO[bytes]:
        try:
            return open(self._path, "rb")
        except OSError as e:
            raise LogReadError(str(self._path), f"cannot open: {e.strerror or e}") from e

    @classmethod
    def open(cls, path: str | Path, *, any_format: bool = False) -> TrialLog:
        """Open and index ``path`` (one linear read).

        Args:
            path: the ``.mcap`` file.
            any_format: open a file that is not a trial log of this runtime's log format too (to summarise it:
                :attr:`format_problem` says what it is); by default that is refused.
        Raises:
            LogReadError: not an MCAP file; or (unless ``any_format``) not a trial log of
                :data:`~runtime.trial_log.metadata.LOG_FORMAT` (:attr:`format_problem`).
        """
        return cls(Path(path), any_format=any_format)

    def _scan(self, f: IO[bytes]) -> None:
        scan = self._progress = ScanProgress()
        self._header: Header | None = None
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        counts: dict[int, list[int]] = {}
        metas: list[tuple[str, dict[str, str]]] = []
        attachments: list[Attachment] = []
        for r in iter_records(f, scan):
            if isinstance(r, Message):
                c = counts.get(r.channel_id)
                if c is None:
                    counts[r.channel_id] = [1, r.log_time, r.log_time]
                else:
                    c[0] += 1
                    c[1] = min(c[1], r.log_time)
                    c[2] = max(c[2], r.log_time)
            elif isinstance(r, Schema):
                self._schemas.setdefault(r.id, r)
            elif isinstance(r, Channel):
                self._channels.setdefault(r.id, r)
            elif isinstance(r, Metadata):
                metas.append((r.name, dict(r.metadata)))
            elif isinstance(r, Attachment):
                attachments.append(r)
            elif isinstance(r, Header):
                self._header = r
        if self._header is None:
            raise LogReadError(str(self._path), f"no MCAP header record ({scan.reason})")
        self._metadata_records = tuple((n, MappingProxyType(m)) for n, m in metas)
        recorded = {
            m["name"]: m.get("sha256") for n, m in metas if n == MetadataName.ATTACHMENT.value and "name" in m
        }
        self._attachments = {
            a.name: LoggedAttachment(
                a.name,
                a.media_type,
                a.data,
                a.log_time,
                hashlib.sha256(a.data).hexdigest(),
                recorded.get(a.name),
            )
            for a in attachments
        }
        changed = [
            f"attachment {a.name}: its bytes' sha256 {a.sha256[:16]}… is not the {a.recorded_sha256[:16]}… the "
            "writer recorded: changed after it was written"
            for a in self._attachments.values()
            if a.recorded_sha256 is not None and a.recorded_sha256 != a.sha256
        ]
        if changed:  # they explain a data section CRC that does not match: not a second damage
            scan.damaged[:] = [d for d in scan.damaged if not d.startswith(_DATA_CRC_MISMATCH)]
            scan.damaged.extend(changed)
        self._orphaned = MappingProxyType(
            {cid: c[0] for cid, c in sorted(counts.items()) if cid not in self._channels}
        )
        topics: dict[str, TopicInfo] = {}
        self._definition_problems: dict[int, str] = {}
        for cid, ch in sorted(self._channels.items()):
            sch = self._schemas.get(ch.schema_id)
            n, first, last = counts.get(cid, [0, 0, 0])
            msg_type = sch.name if sch is not None else ""
            type_hash = ch.metadata.get("topic_type_hash", "")
            problem = type_definition_problem(ch.topic, msg_type, type_hash)
            self._definition_problems[cid] = problem
            topics[ch.topic] = TopicInfo(
                topic=ch.topic,
                msg_type=msg_type,
                count=n,
                first_ns=first,
                last_ns=last,
                qos=ch.metadata.get("offered_qos_profiles", ""),
                message_encoding=ch.message_encoding,
                schema_encoding=sch.encoding if sch is not None else "",
                type_hash=type_hash,
                definition_problem=problem,
            )
        self._topics = MappingProxyType(topics)
        trial = self.metadata(MetadataName.TRIAL)
        self._log_format = trial.get("log_format") if trial is not None else None
        named = _LIBRARY_FORMAT.search(self._header.library)  # (search: a damaged byte may precede it)
        self._header_format = named.group(1) if named else None
        bytes_changed = bool(scan.damaged or scan.truncated or self.recovered_loss)
        if (
            bytes_changed  # damaged, cut (unverifiable), or recovered from such a file: a name may be the bad byte
            and self._log_format not in (None, self._header_format)
            and self._header_format == LOG_FORMAT
        ):
            scan.damaged.append(
                f"the {MetadataName.TRIAL.value} record's log_format {self._log_format!r} is not the header's "
                f"{self._header_format!r}, in a file whose bytes changed or cannot be checked: read as the "
                "header's (a damaged byte in the record, not a log of another version)"
            )
            self._log_format = self._header_format
        self._format_problem = log_format_problem(self._log_format, self._header_format, self._header.library)

    # -- properties ------------------------------------------------------------------------------------
    @property
    def path(self) -> Path:
        return self._path

    @property
    def truncated(self) -> bool:
        """The file ends in a partial or corrupt record (the writer was killed); what precedes it is read."""
        return self.status.truncated

    @property
    def complete(self) -> bool:
        """The file is a finished MCAP (summary, footer, closing magic)."""
        return self.status.complete

    @property
    def damaged(self) -> tuple[str, ...]:
        """The corrupt records the read skipped (offset, size, error each); their messages are lost."""
        return self.status.damaged

    @property
    def orphaned(self) -> Mapping[int, int]:
        """Messages read on channels the file does not define, ``{channel id: messages}`` (empty for an intact
        file): the channel's Schema and Channel records were in a corrupt record, and a killed writer left no
        summary repeating them. Their topic and type are unknown: they are in no :attr:`topics`, not in
        :attr:`message_count`, and :meth:`messages` cannot return them (``recover`` does not copy them either,
        and reports their total as ``orphaned``)."""
        return self._orphaned

    @property
    def recovered_loss(self) -> str:
        """What the log this file was recovered from (``cautery log recover``: its ``cautery.recovered`` record)
        had lost — truncated, corrupt records, messages that could not be read — and so is not in this file
        either; "" for a file that was not recovered, or recovered from an intact one."""
        rec = self.metadata(MetadataName.RECOVERED)
        if rec is None:
            return ""
        lost = []
        if rec.get("source_truncated") == "true":
            lost.append(f"was truncated ({rec.get('reason') or 'a killed writer'})")
        n_damaged = rec.get("source_damaged_records", "0")
        if n_damaged not in ("", "0"):
            lost.append(f"had {n_damaged} corrupt record(s) ({rec.get('damage', '')[:300]})")
        n_orphaned = rec.get("orphaned_messages", "0")
        if n_orphaned not in ("", "0"):
            lost.append(f"held {n_orphaned} message(s) on channels whose definition was lost")
        if not lost:
            return ""
        return f"recovered from {rec.get('source', '?')}, which " + " and ".join(lost) + ": what it lost is not here"

    @property
    def unread(self) -> Mapping[str, int]:
        """``{topic: messages}`` the file's summary counts that were not read (in a corrupt record); empty for an
        intact file, and for a file without a summary (a killed writer's: nothing to count against)."""
        return self.status.unread

    @property
    def log_format(self) -> str | None:
        """The log format: the ``cautery.trial`` record's ``log_format``, else (no such record: lost in a
        damaged record) the one the header's library names; None when neither names one (not a trial log of
        this runtime)."""
        return self._log_format if self._log_format is not None else self._header_format

    @property
    def format_problem(self) -> str:
        """Why this runtime does not read the file as a trial log (another log format, or none); "" when it
        does. :meth:`open` refuses the file with it unless
        ``any_format``."""
        return self._format_problem

    @property
    def closed_cleanly(self) -> bool:
        """The writer's ``close()`` ran: complete and with a ``cautery.trial_end`` record."""
        return self.complete and self.trial_end is not None

    @property
    def profile(self) -> str:
        assert self._header is not None
        return str(self._header.profile)

    @property
    def library(self) -> str:
        assert self._header is not None
        return str(self._header.library)

    @property
    def topics(self) -> Mapping[str, TopicInfo]:
        """Every channel, keyed by topic."""
        return self._topics

    @property
    def metadata_records(self) -> tuple[tuple[str, Mapping[str, str]], ...]:
        """Every metadata record in file order (names may repeat, e.g. ``cautery.attachment``)."""
        return self._metadata_records

    def metadata(self, name: str | MetadataName) -> Mapping[str, str] | None:
        """The last metadata record called ``name``, or None."""
        n = name.value if isinstance(name, MetadataName) else name
        found = [m for k, m in self._metadata_records if k == n]
        return found[-1] if found else None

    @property
    def trial(self) -> Mapping[str, str]:
        """The ``cautery.trial`` record (written when the log was opened); empty if absent."""
        return self.metadata(MetadataName.TRIAL) or MappingProxyType({})

    @property
    def trial_end(self) -> Mapping[str, str] | None:
        """The ``cautery.trial_end`` record (outcome, counts, drops), None for a killed trial."""
        return self.metadata(MetadataName.TRIAL_END)

    @property
    def attachments(self) -> Mapping[str, LoggedAttachment]:
        """Attachments by name (the last one of a name wins)."""
        return MappingProxyType(self._attachments)

    def attachment(self, name: str) -> LoggedAttachment | None:
        """The attachment called ``name`` (an ``AttachmentName`` works), or None."""
        return self._attachments.get(str(getattr(name, "value", name)))

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self._topics.values())

    @property
    def start_ns(self) -> int:
        """First message log time [ns] (0 without messages)."""
        firsts = [t.first_ns for t in self._topics.values() if t.count]
        return min(firsts) if firsts else 0

    @property
    def end_ns(self) -> int:
        """Last message log time [ns] (0 without messages)."""
        lasts = [t.last_ns for t in self._topics.values() if t.count]
        return max(lasts) if lasts else 0

    # -- messages --------------------------------------------------------------------------------------
    def messages(
        self,
        topics: str | Iterable[str] | None = None,
        *,
        decode: bool = True,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[LogMessage]:
        """Messages in file order, optionally of some topics and within ``[start_ns, end_ns)`` log time.

        Args:
            topics: a topic, several, or None for all (``LogTopic`` members work).
            decode: decode each message (``LogMessage.msg``); False yields the CDR bytes only.
        Raises:
            LogReadError: a message does not decode (names the file, topic, sequence and type), or (decoding)
                its channel was logged for another definition of its type (:attr:`TopicInfo.definition_problem`).
        """
        path = str(self._path)
        wanted: set[str] | None
        if topics is None:
            wanted = None
        elif isinstance(topics, str):
            wanted = {str(getattr(topics, "value", topics))}
        else:
            wanted = {str(getattr(t, "value", t)) for t in topics}
        ids = {cid for cid, ch in self._channels.items() if wanted is None or ch.topic in wanted}
        if not ids:
            return
        types = {
            cid: (s.name if (s := self._schemas.get(ch.schema_id)) else "")
            for cid, ch in self._channels.items()
        }
        with self._open_file() as f:  # a handle per iteration: iterations may interleave
            for r in iter_records(f, ScanProgress()):
                if not isinstance(r, Message) or r.channel_id not in ids:
                    continue
                if start_ns is not None and r.log_time < start_ns:
                    continue
                if end_ns is not None and r.log_time >= end_ns:
                    continue
                ch = self._channels[r.channel_id]
                mt = types[r.channel_id]
                problem = self._definition_problems[r.channel_id]
                if decode and problem:
                    raise LogReadError(path, problem)
                msg = _decode(path, ch.topic, mt, r.sequence, r.data) if decode else None
                yield LogMessage(
                    ch.topic, mt, r.log_time, r.publish_time, r.sequence, bytes(r.data), msg, path, problem
                )

    def first(self, topic: str) -> LogMessage | None:
        """The first message on ``topic``, or None."""
        return next(iter(self.messages(topic)), None)

    def last(self, topic: str) -> LogMessage | None:
        """The last message on ``topic``, or None."""
        out = None
        for m in self.messages(topic, decode=False):
            out = m
        return None if out is None else dataclasses.replace(out, msg=out.decoded())

    # -- replay ----------------------------------------------------------------------------------------
    def decisions(self) -> list[LoggedDecision]:
        """Every logged plan decision, in order (see :func:`runtime.trial_log.decision.decisions`)."""
        from runtime.trial_log.decision import decisions

        return decisions(self)

    def planner_inputs(self, plan_id: str | None = None) -> PlannerInputs:
        """What the plan ``plan_id`` (default: the first) was made from (see
        :func:`runtime.trial_log.decision.planner_inputs`)."""
        from runtime.trial_log.decision import planner_inputs

        return planner_inputs(self, plan_id)

    # -- lifetime --------------------------------------------------------------------------------------
    def close(self) -> None:
        """Nothing to release (every read opens its own handle); kept for the context manager."""

    def __enter__(self) -> TrialLog:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
