"""The trial log writer: one rosbag2-compatible MCAP file per trial, written by a dedicated thread.

The caller's side is :meth:`TrialLogWriter.log`: it checks the topic and the message type, stamps and
numbers the message, and appends it to a bounded in-memory queue (a ``collections.deque``: no lock, no
condition variable, no I/O, no encoding) — a few µs, whatever the disk does. When the queue is full the
message is dropped and counted; the drops are reported by :meth:`TrialLogWriter.stats`, by ``close()`` and in
the log's ``cautery.trial_end`` record (and they show as gaps in the channel's sequence numbers).

The writer thread polls the queue (every ``poll_interval_s``), CDR-encodes the messages
(``hardware.ros_messages``) and feeds an ``mcap.writer.Writer``: profile ``ros2``, ``ros2msg`` schemas,
``cdr`` encoding, channel metadata ``offered_qos_profiles`` and ``topic_type_hash`` as rosbag2's MCAP plugin
writes them. Crash safety: the chunk in progress is closed and the file flushed whenever it holds
``chunk_size`` bytes and at least every ``flush_interval_s`` (0.25 s), and fsync'ed every
``fsync_interval_s`` (1 s): a process killed at any time leaves every message older than ~0.3 s in complete
chunks, which :class:`~runtime.trial_log.reader.TrialLog` reads (a SIGKILL keeps what was written in the page
cache; only a power loss needs the fsync). Chunks are small (128 KiB by default, zstd) so little is lost and
each flush stays cheap; a message larger than a chunk (a depth image, ~0.8 MB) gets a chunk of its own.

Queue sizing: a 200 Hz trial logs about 1000–1500 messages/s (joint states, commands, LBR state, transforms,
references); the default 32768 entries hold ~20 s of a stalled disk before the first drop.

Caveat (CPython): the writer thread shares the GIL with the caller; while it encodes a large message the
caller may wait up to the interpreter's switch interval (5 ms) for the GIL. ``benchmarks/log_throughput.py``
measures what this costs a 200 Hz loop.
"""

from __future__ import annotations

import atexit
import collections
import hashlib
import itertools
import json
import logging
import math
import operator
import os
import threading
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from types import MappingProxyType, TracebackType
from typing import IO, Any

from mcap import __version__ as _mcap_version
from mcap.writer import CompressionType, IndexType, Writer

from hardware.errors import MessageError
from hardware.ros_messages import encode, ros2msg_schema, typestore
from runtime.trial_log.errors import InvalidLogInput, TrialLogError, UnknownTopic
from runtime.trial_log.metadata import (
    LOG_FORMAT,
    PROFILE,
    ROSBAG2_METADATA_KEY,
    MetadataName,
    rosbag2_metadata_yaml,
)
from runtime.trial_log.topics import TOPICS, LogTopic, TopicSpec, check_topic_name

__all__ = ["LogCompression", "WriterSettings", "WriterStats", "LogCloseReport", "TrialLogWriter"]

_log = logging.getLogger(__name__)

if not hasattr(Writer, "flush"):  # pragma: no cover - depends on the installed mcap
    raise ImportError(f"runtime.trial_log needs mcap >= 1.6 (Writer.flush); installed: {_mcap_version}")

_MSG, _ATTACH, _META, _CLOSE = 0, 1, 2, 3
_U64 = 2**64
_MEDIA_TYPES = {
    ".yaml": "application/yaml",
    ".yml": "application/yaml",
    ".json": "application/json",
    ".txt": "text/plain",
}
_RECORD_OVERHEAD = 31  # bytes of an MCAP message record around its payload (opcode, length, header)


class LogCompression(str, Enum):
    """Chunk compression."""

    ZSTD = "zstd"
    LZ4 = "lz4"
    NONE = "none"

    def mcap(self) -> CompressionType:
        return {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[
            self.value
        ]


@dataclass(frozen=True)
class WriterSettings:
    """How the log is written.

    Attributes:
        chunk_size: bytes of messages per chunk before it is closed and flushed [B], 4 KiB..16 MiB.
        compression: chunk compression.
        flush_interval_s: a chunk in progress is closed and flushed at least this often [s], (0, 5].
        fsync_interval_s: the file is fsync'ed at most this often [s] (None: never).
        max_queue: messages the queue holds before ``log()`` drops, >= 16.
        poll_interval_s: how long the writer thread sleeps on an empty queue [s], (0, 0.1].
        close_timeout_s: how long ``close()`` waits for the thread to write what is queued [s].
    """

    chunk_size: int = 128 * 1024
    compression: LogCompression = LogCompression.ZSTD
    flush_interval_s: float = 0.25
    fsync_interval_s: float | None = 1.0
    max_queue: int = 32_768
    poll_interval_s: float = 0.005
    close_timeout_s: float = 30.0

    def __post_init__(self) -> None:
        def number(name: str, lo: float, hi: float) -> None:
            v = getattr(self, name)
            ok = not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) and lo < v <= hi
            if not ok:
                raise InvalidLogInput(f"WriterSettings.{name}", repr(v), f"a number in ({lo}, {hi}]")

        if isinstance(self.chunk_size, bool) or not isinstance(self.chunk_size, int):
            raise InvalidLogInput("WriterSettings.chunk_size", repr(self.chunk_size), "an int [B]")
        number("chunk_size", 4095, 16 * 2**20)
        if not isinstance(self.compression, LogCompression):
            raise InvalidLogInput(
                "WriterSettings.compression",
                repr(self.compression),
                f"one of {[c.value for c in LogCompression]}",
            )
        number("flush_interval_s", 0.0, 5.0)
        if self.fsync_interval_s is not None:
            number("fsync_interval_s", 0.0, 3600.0)
        if isinstance(self.max_queue, bool) or not isinstance(self.max_queue, int):
            raise InvalidLogInput("WriterSettings.max_queue", repr(self.max_queue), "an int >= 16")
        number("max_queue", 15, 10_000_000)
        number("poll_interval_s", 0.0, 0.1)
        number("close_timeout_s", 0.0, 3600.0)


@dataclass(frozen=True)
class WriterStats:
    """A snapshot of the writer.

    Attributes:
        queued: messages waiting in the queue.
        queue_high_water: the most messages ever waiting at once.
        written: messages written per topic.
        dropped: messages dropped per topic because the queue was full.
        late: ``log()`` calls after ``close()`` began (not written).
        lost: queued messages discarded because the writer had stopped on an I/O error.
        encode_errors: messages per topic that could not be CDR-encoded (not written).
        chunks: chunks closed so far.
        error: the I/O error that stopped the writer, or None.
    """

    queued: int
    queue_high_water: int
    written: Mapping[str, int]
    dropped: Mapping[str, int]
    late: int
    lost: int
    encode_errors: Mapping[str, int]
    chunks: int
    error: str | None

    @property
    def total_written(self) -> int:
        return sum(self.written.values())

    @property
    def total_dropped(self) -> int:
        return sum(self.dropped.values())


@dataclass(frozen=True)
class LogCloseReport:
    """What ``close()`` left on disk.

    Attributes:
        path: the log file.
        outcome: the outcome recorded in ``cautery.trial_end``.
        stats: the writer's final counters.
        size_bytes: file size [B].
        complete: the summary and footer were written (the file is a finished MCAP).
    """

    path: Path
    outcome: str
    stats: WriterStats
    size_bytes: int
    complete: bool

    @property
    def ok(self) -> bool:
        """Complete, nothing dropped or lost."""
        s = self.stats
        return self.complete and s.error is None and s.total_dropped == 0 and not s.encode_errors

    @property
    def problem(self) -> str | None:
        """Why the log is not :attr:`ok` (None when it is): the I/O error, an unfinished file, the dropped or
        unencodable messages."""
        s = self.stats
        if s.error is not None:
            return s.error
        if not self.complete:
            return "the file was not finished (the writer did not drain its queue in time)"
        if s.total_dropped:
            return f"{s.total_dropped} message(s) dropped (queue full)"
        if s.encode_errors:
            return f"messages that could not be encoded: {dict(s.encode_errors)}"
        return None


def _checked_stamp(v: Any) -> int:
    try:
        ns = operator.index(v)
    except TypeError:
        ns = -1
    if isinstance(v, bool) or not 0 <= ns < _U64:
        raise InvalidLogInput("stamp_ns", repr(v), "an int within [0, 2^64) [ns since the epoch]")
    return ns


def _str_map(name: str, m: Mapping[str, str] | None) -> dict[str, str]:
    if m is None:
        return {}
    if not isinstance(m, Mapping):
        raise InvalidLogInput(name, repr(m)[:80], "a mapping of str to str")
    out: dict[str, str] = {}
    for k, v in m.items():
        if not isinstance(k, str) or not k or not isinstance(v, str):
            raise InvalidLogInput(f"{name}[{k!r}]", repr(v)[:80], "non-empty str keys and str values")
        out[k] = v
    return out


@dataclass
class _Channel:
    spec: TopicSpec
    channel_id: int
    count: int = 0


@dataclass
class _State:
    """Counters shared between the caller's side and the writer thread."""

    written: dict[str, int] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)
    encode_errors: dict[str, int] = field(default_factory=dict)
    first_encode_error: str = ""
    late: int = 0
    lost: int = 0
    high_water: int = 0
    chunks: int = 0
    start_ns: int | None = None
    end_ns: int | None = None
    error: str | None = None


class TrialLogWriter:
    """Writes one trial log.

    Args:
        path: the ``.mcap`` file to create (it must not exist: a trial log is never overwritten).
        metadata: ``str → str`` entries of the ``cautery.trial`` record (trial id, cell, seed, versions, ...).
        settings: chunking, compression, flushing, queue size.
        stream: write through this binary stream instead of opening ``path`` (tests: a slow disk); it is
            closed by ``close()``.

    Use as a context manager, or call :meth:`close` (idempotent). Raises ``TrialLogError`` when the file
    cannot be created.
    """

    def __init__(
        self,
        path: str | Path,
        metadata: Mapping[str, str] | None = None,
        settings: WriterSettings | None = None,
        *,
        stream: IO[bytes] | None = None,
    ) -> None:
        self._path = Path(path)
        self._settings = settings if settings is not None else WriterSettings()
        if not isinstance(self._settings, WriterSettings):
            raise InvalidLogInput("settings", repr(self._settings), "a WriterSettings")
        meta = _str_map("metadata", metadata)
        if stream is None:
            if self._path.suffix != ".mcap":
                raise InvalidLogInput("path", str(self._path), "a file name ending in .mcap")
            try:
                stream = open(self._path, "xb")  # closed by the writer thread
            except FileExistsError as e:
                raise TrialLogError(
                    f"trial log {self._path} already exists; a log is never overwritten"
                ) from e
            except OSError as e:
                raise TrialLogError(f"cannot create trial log {self._path}: {e.strerror or e}") from e
        self._stream: IO[bytes] = stream
        s = self._settings
        self._mcap = Writer(
            self._stream,
            chunk_size=2 * s.chunk_size,  # backstop: the thread closes chunks at chunk_size itself
            compression=s.compression.mcap(),
            index_types=IndexType.ALL,
            repeat_channels=True,
            repeat_schemas=True,
            use_chunking=True,
            use_statistics=True,
            use_summary_offsets=True,
            enable_data_crcs=True,  # the data section's CRC: the reader finds any byte changed after writing
            enable_crcs=True,
        )
        self._specs: dict[str, TopicSpec] = dict(TOPICS)
        self._channels: dict[str, _Channel] = {}
        self._schemas: dict[str, int] = {}
        self._seq: dict[str, Iterator[int]] = {name: itertools.count(1) for name in self._specs}
        self._queue: collections.deque[tuple[Any, ...]] = collections.deque()
        self._max_queue = s.max_queue
        self._state = _State()
        self._drop_lock = threading.Lock()
        self._closing = False
        self._report: LogCloseReport | None = None
        self._close_lock = threading.Lock()
        try:
            self._mcap.start(
                profile=PROFILE, library=f"cautery-runtime ({LOG_FORMAT}); mcap-python {_mcap_version}"
            )
            trial = {
                **meta,
                "log_format": LOG_FORMAT,
                "created_ns": str(time.time_ns()),
                "chunk_size": str(s.chunk_size),
                "compression": s.compression.value,
                "flush_interval_s": repr(s.flush_interval_s),
                "max_queue": str(s.max_queue),
            }
            self._mcap.add_metadata(MetadataName.TRIAL.value, trial)
            self._stream.flush()
        except Exception as e:
            self._stream.close()
            raise TrialLogError(f"cannot start trial log {self._path}: {e}") from e
        self._thread = threading.Thread(target=self._run, name=f"trial-log-{self._path.name}", daemon=True)
        self._thread.start()
        atexit.register(self._close_at_exit)

    # -- caller's side ---------------------------------------------------------------------------------
    @property
    def path(self) -> Path:
        return self._path

    @property
    def settings(self) -> WriterSettings:
        return self._settings

    @property
    def closed(self) -> bool:
        """``close()`` has begun."""
        return self._closing

    @property
    def healthy(self) -> bool:
        """The writer thread runs and has hit no I/O error."""
        return self._state.error is None and self._thread.is_alive()

    def add_topic(self, name: str, msg_type: str, description: str = "") -> None:
        """Allow one more topic (not in the table) of ROS 2 type ``msg_type``, before its first message."""
        check_topic_name(name)
        if name in self._specs:
            raise InvalidLogInput("topic", name, "a topic not yet in the table")
        self._specs[name] = TopicSpec(name, msg_type, description=description)
        self._seq[name] = itertools.count(1)

    def log(self, topic: LogTopic | str, msg: Any, stamp_ns: int | None = None) -> bool:
        """Queue one message; never blocks, never touches the disk.

        Args:
            topic: a :class:`LogTopic` (or a name added by :meth:`add_topic`).
            msg: a message object of the topic's type (``hardware.ros_messages.new`` or a builder), or its CDR
                bytes (e.g. a payload as received from the wire). A message object is encoded later, by the
                writer thread: do not mutate it after this call (the builders copy their inputs).
            stamp_ns: log time [ns since the epoch]; now (``time.time_ns()``) when None.
        Returns:
            True when queued; False when dropped (queue full, or the log is closing) — counted, never raised.
        Raises:
            UnknownTopic, InvalidLogInput: a programming error (wrong topic, wrong message type, bad stamp).
        """
        spec = self._specs.get(topic)
        if spec is None:
            raise UnknownTopic(str(topic), sorted(self._specs))
        if type(msg) is not bytes:
            if isinstance(msg, (bytearray, memoryview)):
                msg = bytes(msg)
            elif getattr(msg, "__msgtype__", None) != spec.msg_type:
                have = getattr(msg, "__msgtype__", type(msg).__name__)
                raise InvalidLogInput(
                    f"message on {spec.name}", str(have), f"a {spec.msg_type} or its CDR bytes"
                )
        if stamp_ns is None:
            stamp_ns = time.time_ns()
        elif type(stamp_ns) is not int or not 0 <= stamp_ns < _U64:
            stamp_ns = _checked_stamp(stamp_ns)
        seq = next(self._seq[spec.name])
        if self._closing:
            with self._drop_lock:
                self._state.late += 1
            return False
        q = self._queue
        n = len(q)
        if n >= self._max_queue:
            with self._drop_lock:
                self._state.dropped[spec.name] = self._state.dropped.get(spec.name, 0) + 1
            return False
        q.append((_MSG, spec.name, msg, stamp_ns, seq))
        if n >= self._state.high_water:
            self._state.high_water = n + 1
        return True

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        """Queue an attachment (never dropped) and its ``cautery.attachment`` record (size, sha256)."""
        if not isinstance(name, str) or not name:
            raise InvalidLogInput("attachment name", repr(name), "a non-empty string")
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise InvalidLogInput(f"attachment {name!r}", type(data).__name__, "bytes")
        if not isinstance(media_type, str) or "/" not in media_type:
            raise InvalidLogInput(
                f"attachment {name!r} media type", repr(media_type), "a type/subtype string"
            )
        if self._closing:
            raise TrialLogError(f"trial log {self._path} is closing: attachment {name!r} not written")
        self._queue.append((_ATTACH, name, bytes(data), media_type, time.time_ns()))

    def attach_file(self, path: str | Path, name: str | None = None, media_type: str | None = None) -> None:
        """Attach a file (read now) under ``name`` (default: its file name); media type from its suffix."""
        p = Path(path)
        try:
            data = p.read_bytes()
        except OSError as e:
            raise TrialLogError(f"cannot read {p} to attach it to the trial log: {e.strerror or e}") from e
        guessed = _MEDIA_TYPES.get(p.suffix.lower())
        self.attach(name or p.name, data, media_type or guessed or "application/octet-stream")

    def add_metadata(self, name: str | MetadataName, entries: Mapping[str, str]) -> None:
        """Queue a metadata record (never dropped), e.g. ``MetadataName.MODELS`` with ``{role: sha256}``."""
        n = name.value if isinstance(name, MetadataName) else name
        if not isinstance(n, str) or not n:
            raise InvalidLogInput("metadata name", repr(name), "a non-empty string")
        reserved = (MetadataName.TRIAL.value, MetadataName.TRIAL_END.value, MetadataName.ROSBAG2.value)
        if n in reserved:
            raise InvalidLogInput("metadata name", n, f"a name other than the writer's own {list(reserved)}")
        if self._closing:
            raise TrialLogError(f"trial log {self._path} is closing: metadata {n!r} not written")
        self._queue.append((_META, n, _str_map(f"metadata {n!r}", entries)))

    def stats(self) -> WriterStats:
        """The counters now (cheap; any thread)."""
        st = self._state
        with self._drop_lock:
            dropped = dict(st.dropped)
            written = dict(st.written)
            errors = dict(st.encode_errors)
            late, lost = st.late, st.lost
        return WriterStats(
            queued=len(self._queue),
            queue_high_water=st.high_water,
            written=MappingProxyType(written),
            dropped=MappingProxyType(dropped),
            late=late,
            lost=lost,
            encode_errors=MappingProxyType(errors),
            chunks=st.chunks,
            error=st.error,
        )

    def close(self, outcome: str = "", details: Mapping[str, str] | None = None) -> LogCloseReport:
        """Write what is queued, the ``cautery.trial_end`` and ``rosbag2`` records and the summary; close.

        Args:
            outcome: the trial's outcome (``"success"``, ``"aborted"``, ...) for ``cautery.trial_end``.
            details: more ``str → str`` entries for that record.
        Returns:
            the report of the first call, on every call.
        Raises:
            TrialLogError: on the first call only, when the file could not be finished (I/O error, or the
                thread did not drain the queue within ``close_timeout_s``); what was flushed stays readable.
        """
        with self._close_lock:
            if self._report is not None:
                return self._report
            extra = _str_map("details", details) if details is not None else {}
            self._queue.append((_CLOSE, str(outcome), extra))
            self._closing = True
            self._thread.join(self._settings.close_timeout_s)
            alive = self._thread.is_alive()
            try:
                atexit.unregister(self._close_at_exit)
            except Exception:  # pragma: no cover - interpreter shutting down
                pass
            size = self._size()
            st = self.stats()
            self._report = LogCloseReport(
                path=self._path,
                outcome=str(outcome),
                stats=st,
                size_bytes=size,
                complete=not alive and st.error is None,
            )
            if alive:
                raise TrialLogError(
                    f"trial log {self._path}: the writer did not finish within "
                    f"{self._settings.close_timeout_s} s ({len(self._queue)} item(s) still queued); "
                    "the file holds what was flushed and is readable as a truncated log"
                )
            if st.error is not None:
                raise TrialLogError(f"trial log {self._path} is incomplete: {st.error}")
            if st.total_dropped:
                _log.warning("trial log %s: %d message(s) dropped (queue full)", self._path, st.total_dropped)
            return self._report

    def _size(self) -> int:
        try:
            return self._path.stat().st_size
        except OSError:
            try:
                return int(self._stream.tell())
            except (OSError, ValueError):
                return -1

    def __enter__(self) -> TrialLogWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc_type is None:
            self.close()
            return
        try:
            self.close(outcome=f"exception: {exc_type.__name__}")
        except TrialLogError as e:  # do not mask the exception that is propagating
            _log.error("%s", e)

    def _close_at_exit(self) -> None:
        try:
            self.close(outcome="interpreter exit")
        except TrialLogError as e:
            _log.error("%s", e)

    # -- writer thread ---------------------------------------------------------------------------------
    def _channel(self, name: str) -> _Channel:
        ch = self._channels.get(name)
        if ch is not None:
            return ch
        spec = self._specs[name]
        schema_id = self._schemas.get(spec.msg_type)
        if schema_id is None:
            schema_id = self._mcap.register_schema(
                name=spec.msg_type, encoding="ros2msg", data=ros2msg_schema(spec.msg_type).encode("utf-8")
            )
            self._schemas[spec.msg_type] = schema_id
        meta = {
            "offered_qos_profiles": spec.qos.offered_qos_profiles(),
            "topic_type_hash": typestore().hash_rihs01(spec.msg_type),
        }
        cid = self._mcap.register_channel(
            topic=name, message_encoding="cdr", schema_id=schema_id, metadata=meta
        )
        ch = _Channel(spec, cid)
        self._channels[name] = ch
        return ch

    def _write_message(self, name: str, msg: Any, stamp_ns: int, seq: int) -> int:
        ch = self._channel(name)
        if type(msg) is bytes:
            data = msg
        else:
            try:
                data = encode(ch.spec.msg_type, msg)
            except MessageError as e:
                st = self._state
                with self._drop_lock:
                    st.encode_errors[name] = st.encode_errors.get(name, 0) + 1
                if not st.first_encode_error:
                    st.first_encode_error = f"{name}: {e}"
                return 0
        self._mcap.add_message(
            channel_id=ch.channel_id,
            log_time=stamp_ns,
            data=data,
            publish_time=stamp_ns,
            sequence=seq % 2**32,
        )
        ch.count += 1
        st = self._state
        with self._drop_lock:
            st.written[name] = ch.count
        st.start_ns = stamp_ns if st.start_ns is None else min(st.start_ns, stamp_ns)
        st.end_ns = stamp_ns if st.end_ns is None else max(st.end_ns, stamp_ns)
        return len(data) + _RECORD_OVERHEAD

    def _flush(self) -> None:
        # closes the chunk in progress, writes it and flushes the stream
        self._mcap.flush()  # type: ignore[no-untyped-call]
        self._state.chunks += 1

    def _fsync(self) -> None:
        try:
            fd = self._stream.fileno()
        except (OSError, AttributeError, ValueError):
            return
        os.fsync(fd)

    def _finish(self, outcome: str, extra: Mapping[str, str]) -> None:
        self._mcap.flush()  # type: ignore[no-untyped-call]  # last messages before the closing records
        st = self._state
        with self._drop_lock:
            dropped = dict(st.dropped)
            late = st.late
        end = {
            **extra,
            "outcome": outcome,
            "closed_ns": str(time.time_ns()),
            "messages": str(sum(st.written.values())),
            "messages_per_topic": json.dumps(dict(sorted(st.written.items()))),
            "dropped": str(sum(dropped.values())),
            "dropped_per_topic": json.dumps(dict(sorted(dropped.items()))),
            "late": str(late),
            "lost": str(st.lost),
            "encode_errors": json.dumps(dict(sorted(st.encode_errors.items()))),
            "first_encode_error": st.first_encode_error,
            "queue_high_water": str(st.high_water),
            "max_queue": str(self._max_queue),
        }
        self._mcap.add_metadata(MetadataName.TRIAL_END.value, end)
        topics = {
            name: (
                ch.spec.msg_type,
                ch.spec.qos.offered_qos_profiles(),
                typestore().hash_rihs01(ch.spec.msg_type),
                ch.count,
            )
            for name, ch in self._channels.items()
        }
        bag = rosbag2_metadata_yaml(
            self._path.name, st.start_ns or 0, st.end_ns or 0, topics, custom_data={"outcome": outcome}
        )
        self._mcap.add_metadata(MetadataName.ROSBAG2.value, {ROSBAG2_METADATA_KEY: bag})
        self._mcap.finish()  # type: ignore[no-untyped-call]
        self._stream.flush()
        if self._settings.fsync_interval_s is not None:
            self._fsync()

    def _stop(self, e: Exception) -> None:
        # called once per failure (the loop stops writing after it); the first error is the cause, so it is kept
        if not self._state.error:
            self._state.error = f"{type(e).__name__}: {e}"
        _log.error("trial log %s: writer stopped: %s", self._path, self._state.error)
        try:
            self._stream.close()
        except Exception:  # the stream is already broken; the error above is what matters
            pass

    def _run(self) -> None:
        s = self._settings
        q = self._queue
        pending = 0
        chunk_opened = 0.0
        last_sync = time.monotonic()
        unsynced = False
        failed = False
        while True:
            try:
                item = q.popleft()
            except IndexError:
                item = None
            if item is None:
                time.sleep(s.poll_interval_s)
            elif failed:
                if item[0] == _CLOSE:
                    break
                if item[0] == _MSG:  # the file is unusable: drain, discard, count
                    with self._drop_lock:
                        self._state.lost += 1
                continue
            else:
                kind = item[0]
                time.sleep(0)  # release the GIL between items: a waiting caller runs now, not after 5 ms
                try:
                    if kind == _MSG:
                        n = self._write_message(item[1], item[2], item[3], item[4])
                        if n and not pending:
                            chunk_opened = time.monotonic()
                        pending += n
                        if pending >= s.chunk_size:
                            self._flush()
                            pending = 0
                            unsynced = True
                    elif kind == _ATTACH:
                        name, data, media_type, t_ns = item[1], item[2], item[3], item[4]
                        self._mcap.add_attachment(
                            create_time=t_ns, log_time=t_ns, name=name, media_type=media_type, data=data
                        )
                        self._mcap.add_metadata(
                            MetadataName.ATTACHMENT.value,
                            {
                                "name": name,
                                "media_type": media_type,
                                "size": str(len(data)),
                                "sha256": hashlib.sha256(data).hexdigest(),
                            },
                        )
                        self._stream.flush()
                    elif kind == _META:
                        self._mcap.add_metadata(item[1], item[2])
                        self._stream.flush()
                    else:  # _CLOSE
                        self._finish(item[1], item[2])
                        self._stream.close()
                        return
                except Exception as e:  # disk full, closed stream, ...: stop writing, keep counting
                    self._stop(e)
                    failed = True
                    pending, unsynced = 0, False  # nothing more is flushed to the broken stream
                    continue
            now = time.monotonic()
            try:
                if pending and now - chunk_opened >= s.flush_interval_s:
                    self._flush()
                    pending = 0
                    unsynced = True
                if unsynced and s.fsync_interval_s is not None and now - last_sync >= s.fsync_interval_s:
                    self._fsync()
                    last_sync = now
                    unsynced = False
            except Exception as e:
                self._stop(e)
                failed = True
                pending, unsynced = 0, False
