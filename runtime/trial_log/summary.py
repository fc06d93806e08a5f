"""``log_info``: what a trial log holds, for ``cautery log info LOG [--json]``."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from runtime.trial_log.reader import TrialLog, damage_summary

__all__ = ["TopicSummary", "AttachmentSummary", "LogInfo", "log_info", "RATE_MIN_MESSAGES", "RATE_MIN_SPAN_S"]

RATE_MIN_MESSAGES = 3
RATE_MIN_SPAN_S = 1.0
"""A topic's mean rate is given for at least this many messages over at least this long [s] (else 0, shown
"-"): two events 46 µs apart are no 21 kHz stream."""


@dataclass(frozen=True)
class TopicSummary:
    """One topic: type, readable messages, first/last log time [ns], mean rate [Hz] (0 for fewer than
    :data:`RATE_MIN_MESSAGES` messages or a span under :data:`RATE_MIN_SPAN_S`), sequence gaps.

    ``gaps`` counts the sequence numbers missing between the first and the last readable message (messages
    the writer dropped because its queue was full). ``definition_problem``: why its messages are not decoded
    (logged for another definition of the type: :attr:`~runtime.trial_log.reader.TopicInfo.definition_problem`),
    "" when they are.
    """

    topic: str
    msg_type: str
    count: int
    first_ns: int
    last_ns: int
    rate_hz: float
    gaps: int
    definition_problem: str = ""


@dataclass(frozen=True)
class AttachmentSummary:
    """One attachment: name, media type, size [B], sha256, whether it matches the writer's record, and whether
    the writer recorded one (an attachment that does not match a recorded sha256 is damaged)."""

    name: str
    media_type: str
    size: int
    sha256: str
    verified: bool
    recorded: bool = True


@dataclass(frozen=True)
class LogInfo:
    """Summary of one trial log.

    Attributes:
        path, size_bytes: the file [B].
        profile, library: the MCAP header.
        complete: summary and footer present; truncated: ends in a partial record (killed writer);
        truncation_reason: why reading stopped ("" when complete); readable_bytes: [B] up to there.
        closed_cleanly: the writer's ``close()`` ran; outcome: from ``cautery.trial_end`` ("" if absent).
        start_ns, end_ns: first and last message [ns since the epoch]; duration_s: between them [s].
        message_count: readable messages; dropped: as recorded by the writer (-1 when unknown: killed).
        topics, attachments: per topic / attachment.
        metadata: every metadata record (name, entries) in file order, but ``rosbag2``'s YAML body.
        damaged: the corrupt records the read skipped; orphaned: ``{channel id: messages}`` read on channels
            whose definition was in one of them (in no topic: :attr:`TrialLog.orphaned`).
        log_format: the log format it names (None: none); format_problem: why this runtime does not read it
            as a trial log ("" when it does: :attr:`TrialLog.format_problem` — replay and timeline refuse it).
        unread: ``{topic: messages}`` the file's summary counts that were not read (:attr:`TrialLog.unread`).
        recovered_loss: what the log this one was recovered from had lost (:attr:`TrialLog.recovered_loss`).
        trial_ended: the ``cautery.trial_end`` record was read (the trial ended and its writer began to close).
    """

    path: str
    size_bytes: int
    profile: str
    library: str
    complete: bool
    truncated: bool
    truncation_reason: str
    readable_bytes: int
    damaged: tuple[str, ...]
    closed_cleanly: bool
    outcome: str
    start_ns: int
    end_ns: int
    duration_s: float
    message_count: int
    dropped: int
    topics: tuple[TopicSummary, ...]
    attachments: tuple[AttachmentSummary, ...]
    metadata: tuple[tuple[str, Mapping[str, str]], ...]
    orphaned: Mapping[int, int] = field(default_factory=dict)
    log_format: str | None = None
    format_problem: str = ""
    unread: Mapping[str, int] = field(default_factory=dict)
    recovered_loss: str = ""
    trial_ended: bool = False

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (the ``--json`` output)."""
        return {
            "path": self.path,
            "size_bytes": self.size_bytes,
            "profile": self.profile,
            "library": self.library,
            "log_format": self.log_format,
            "format_problem": self.format_problem,
            "complete": self.complete,
            "truncated": self.truncated,
            "truncation_reason": self.truncation_reason,
            "readable_bytes": self.readable_bytes,
            "damaged": list(self.damaged),
            "orphaned": {str(cid): n for cid, n in self.orphaned.items()},
            "unread": dict(self.unread),
            "recovered_loss": self.recovered_loss,
            "closed_cleanly": self.closed_cleanly,
            "trial_ended": self.trial_ended,
            "outcome": self.outcome,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": self.duration_s,
            "message_count": self.message_count,
            "dropped": self.dropped,
            "topics": [t.__dict__ for t in self.topics],
            "attachments": [a.__dict__ for a in self.attachments],
            "metadata": [{"name": n, "entries": dict(m)} for n, m in self.metadata],
        }

    def render(self) -> str:
        """Human-readable text (the default output)."""
        state = "complete" if self.complete else f"TRUNCATED ({self.truncation_reason})"
        if self.closed_cleanly:
            closed = "closed cleanly"
        elif self.trial_ended:  # its end record is there: the end of the file is what is missing or damaged
            closed = "NOT closed cleanly: the trial ended (its end record is intact), the file's end is damaged or cut"
        else:
            closed = "NOT closed cleanly (killed or crashed)"
        lines = [
            f"log       {self.path}",
            f"size      {self.size_bytes} B ({self.readable_bytes} B readable), {state}, {closed}",
        ]
        if damage := damage_summary(self.damaged, self.orphaned, self.unread):
            lines.append(f"DAMAGED   {damage}")
        if self.recovered_loss:
            lines.append(f"RECOVERED {self.recovered_loss}")
        if self.format_problem:
            lines.append(f"FORMAT    {self.format_problem}")
        lines += [
            f"profile   {self.profile} ({self.library})",
            f"format    {self.log_format or '-'}",
            f"outcome   {self.outcome or '-'}",
            f"duration  {self.duration_s:.3f} s, {self.message_count} messages, "
            + (f"{self.dropped} dropped" if self.dropped >= 0 else "drops unknown"),
            "topics:",
        ]
        w = max([len(t.topic) for t in self.topics] + [5])
        for t in self.topics:
            gaps = f"  {t.gaps} missing" if t.gaps else ""
            other = "  ANOTHER DEFINITION (not decoded)" if t.definition_problem else ""
            rate = f"{t.rate_hz:8.2f} Hz" if t.rate_hz > 0 else f"{'-':>8}   "
            lines.append(f"  {t.topic:<{w}}  {t.count:>7}  {rate}  {t.msg_type}{gaps}{other}")
        lines += [f"  {t.definition_problem}" for t in self.topics if t.definition_problem]
        lines.append("attachments:" if self.attachments else "attachments: none")
        for a in self.attachments:
            ok = "sha256 ok" if a.verified else ("sha256 MISMATCH (damaged)" if a.recorded else "sha256 not recorded")
            lines.append(f"  {a.name}  {a.media_type}  {a.size} B  {a.sha256[:16]}…  {ok}")
        lines.append("metadata:")
        for name, entries in self.metadata:  # every key shown; a long value cut, marked (--json has it whole)
            shown = ", ".join(f"{k}={v if len(v) <= 120 else v[:120] + '…'}" for k, v in entries.items())
            lines.append(f"  {name}: {shown}")
        return "\n".join(lines)


def _count(text: str | None) -> int:
    """A non-negative count recorded as text; -1 ("unknown") when absent or not a count."""
    try:
        v = int(str(text))
    except ValueError:
        return -1
    return v if v >= 0 else -1


def log_info(path: str | Path) -> LogInfo:
    """Summarise the trial log at ``path`` (truncated logs too, and a log of another log format: the summary
    says so); ``LogReadError`` for a non-MCAP file."""
    log = TrialLog.open(path, any_format=True)
    seqs: dict[str, tuple[int, int]] = {}
    for m in log.messages(decode=False):
        lo, hi = seqs.get(m.topic, (m.sequence, m.sequence))
        seqs[m.topic] = (min(lo, m.sequence), max(hi, m.sequence))
    topics = []
    for t in log.topics.values():
        span = (t.last_ns - t.first_ns) * 1e-9
        lo, hi = seqs.get(t.topic, (0, -1))
        topics.append(
            TopicSummary(
                topic=t.topic,
                msg_type=t.msg_type,
                count=t.count,
                first_ns=t.first_ns,
                last_ns=t.last_ns,
                rate_hz=(t.count - 1) / span if t.count >= RATE_MIN_MESSAGES and span >= RATE_MIN_SPAN_S else 0.0,
                gaps=max(0, hi - lo + 1 - t.count),
                definition_problem=t.definition_problem,
            )
        )
    end = log.trial_end
    dropped = _count(end.get("dropped")) if end is not None else -1
    metadata = tuple(
        (n, {"serialized_metadata": "<rosbag2 metadata.yaml>"} if n == "rosbag2" else m)
        for n, m in log.metadata_records
    )
    return LogInfo(
        path=str(log.path),
        size_bytes=log.status.size_bytes,
        profile=log.profile,
        library=log.library,
        complete=log.complete,
        truncated=log.truncated,
        truncation_reason=log.status.reason,
        readable_bytes=log.status.readable_bytes,
        damaged=log.damaged,
        orphaned=log.orphaned,
        closed_cleanly=log.closed_cleanly,
        outcome=end.get("outcome", "") if end is not None else "",
        trial_ended=end is not None,
        start_ns=log.start_ns,
        end_ns=log.end_ns,
        duration_s=(log.end_ns - log.start_ns) * 1e-9,
        message_count=log.message_count,
        dropped=dropped,
        topics=tuple(topics),
        attachments=tuple(
            AttachmentSummary(a.name, a.media_type, len(a.data), a.sha256, a.verified, a.recorded_sha256 is not None)
            for a in log.attachments.values()
        ),
        metadata=metadata,
        log_format=log.log_format,
        format_problem=log.format_problem,
        unread=dict(log.unread),
        recovered_loss=log.recovered_loss,
    )
