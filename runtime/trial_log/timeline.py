"""``log_timeline``: what happened in a trial, in order, from its log — for ``cautery log timeline LOG``.

One line per thing an operator or an engineer asks about after a trial: each state of the trial, each
operator action, each safety event (with its value and bound), each e-stop, each change of the cautery
command the runtime sent (its repeats are counted, not listed), each change of the unit's reported status
(output, mode, fault), and each event of the mock cell (``cut_registered``, ``cut_missed`` with why, the
watchdogs). A repeat is listed after all when it ends a silence longer than :data:`SILENCE_S` (a keep-alive
that stopped and resumed: what the unit's watchdog exists to catch) or when the command's sequence number
went back (a new sender). Times are seconds from the first of these messages in the log, on the log's clock
(the wall-clock time each message was logged, ``time.time_ns()`` at reception).

A message that cannot be decoded is listed as such (``undecodable``), never dropped: a truncated or damaged
log still shows everything readable, and says what its damage made unreadable — the corrupt records skipped and
the messages whose channel was defined in one of them (counted per channel id: their topic is unknown).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import datetime, timezone
from enum import Enum
from pathlib import Path
from typing import Any

from hardware.errors import HardwareError
from hardware.ros_messages import MsgType, decode
from runtime.trial_log.reader import TrialLog, damage_summary, skipped_records
from runtime.trial_log.topics import LogTopic

__all__ = ["SILENCE_S", "TimelineSource", "TimelineEntry", "Timeline", "log_timeline"]

SILENCE_S = 0.2
"""[s] a repeated cautery command or unit status that comes this long after the previous one is listed (the
runtime repeats its command every 0.1 s, the unit its status every 0.02 s; the unit's watchdog is 0.5 s)."""


class TimelineSource(str, Enum):
    """Where a timeline entry comes from (its log topic)."""

    TRIAL = "trial"
    OPERATOR = "operator"
    SAFETY = "safety"
    ESTOP = "estop"
    CAUTERY_COMMAND = "command"
    UNIT = "unit"
    SIM = "sim"


_TOPICS: dict[str, tuple[TimelineSource, MsgType]] = {
    LogTopic.TRIAL_EVENTS.value: (TimelineSource.TRIAL, MsgType.TRIAL_EVENT),
    LogTopic.OPERATOR_ACTIONS.value: (TimelineSource.OPERATOR, MsgType.OPERATOR_ACTION),
    LogTopic.SAFETY_EVENTS.value: (TimelineSource.SAFETY, MsgType.SAFETY_EVENT),
    LogTopic.ESTOP.value: (TimelineSource.ESTOP, MsgType.ESTOP),
    LogTopic.CAUTERY_COMMAND.value: (TimelineSource.CAUTERY_COMMAND, MsgType.CAUTERY_COMMAND),
    LogTopic.CAUTERY_STATUS.value: (TimelineSource.UNIT, MsgType.CAUTERY_STATUS),
    LogTopic.SIM_EVENTS.value: (TimelineSource.SIM, MsgType.SIM_EVENT),
}


@dataclass(frozen=True)
class TimelineEntry:
    """One line of the timeline.

    Attributes:
        time_s: seconds from the timeline's first message [s] (log time).
        log_time_ns: the message's log time [ns since the epoch].
        source: its topic's :class:`TimelineSource`.
        text: what happened, in words (safety values and bounds as the message carries them, in the SI
            unit of their check).
    """

    time_s: float
    log_time_ns: int
    source: TimelineSource
    text: str


@dataclass(frozen=True)
class Timeline:
    """The timeline of one log.

    Attributes:
        path: the log.
        entries: in log-time order (file order among equal times).
        command_repeats: cautery commands that repeated the previous one (the keep-alive), not listed.
        unit_repeats: unit status messages that repeated the previous status, not listed.
        truncated: the log ends in a partial record (a killed trial): the timeline is what was readable;
            ``truncation_reason`` says where reading stopped.
        start_ns: log time of the first entry [ns since the epoch] (0 without entries).
        last_command_s, last_unit_s: the last cautery command and unit status, listed or not [s from the
            first entry] (nan: none) — with repeats collapsed, where each stream really ended.
        damaged: the corrupt records the read skipped (their messages are missing from the timeline).
        orphaned: ``{channel id: messages}`` read on channels whose definition was in one of them (their topic is
            unknown, so they are missing too: :attr:`TrialLog.orphaned`).
    """

    path: str
    entries: tuple[TimelineEntry, ...]
    command_repeats: int
    unit_repeats: int
    truncated: bool
    truncation_reason: str = ""
    start_ns: int = 0
    last_command_s: float = math.nan
    last_unit_s: float = math.nan
    damaged: tuple[str, ...] = ()
    orphaned: Mapping[int, int] = field(default_factory=dict)
    unread: Mapping[str, int] = field(default_factory=dict)
    recovered_loss: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict (the ``--json`` output)."""
        return {
            "path": self.path,
            "truncated": self.truncated,
            "truncation_reason": self.truncation_reason,
            "damaged": list(self.damaged),
            "orphaned": {str(cid): n for cid, n in self.orphaned.items()},
            "unread": dict(self.unread),
            "recovered_loss": self.recovered_loss,
            "start_ns": self.start_ns,
            "last_command_s": None if math.isnan(self.last_command_s) else self.last_command_s,
            "last_unit_s": None if math.isnan(self.last_unit_s) else self.last_unit_s,
            "command_repeats": self.command_repeats,
            "unit_repeats": self.unit_repeats,
            "entries": [
                {"time_s": e.time_s, "log_time_ns": e.log_time_ns, "source": e.source.value, "text": e.text}
                for e in self.entries
            ],
        }

    def render(self) -> str:
        """Human-readable text (the default output)."""
        start = (
            datetime.fromtimestamp(self.start_ns * 1e-9, timezone.utc).isoformat(timespec="milliseconds")
            if self.entries
            else "-"
        )
        lines = [f"timeline of {self.path} (t = 0 at {start}, log time)"]
        if self.truncated:
            lines.append(f"TRUNCATED (a killed trial): what was readable; reading stopped: {self.truncation_reason}")
        if damage := damage_summary(self.damaged, self.orphaned, self.unread):
            lost = skipped_records(self.damaged) or self.orphaned or self.unread
            lines.append(f"DAMAGED: {damage}" + ("; what they held is missing below" if lost else ""))
        if self.recovered_loss:
            lines.append(f"RECOVERED: {self.recovered_loss}, and is missing below")
        for e in self.entries:
            lines.append(f"{e.time_s:9.3f} s  {e.source.value:<8} {e.text}")

        def last(t: float) -> str:
            return "none" if math.isnan(t) else f"{t:.3f} s"

        lines.append(
            f"({self.command_repeats} repeated cautery commands and {self.unit_repeats} repeated unit statuses "
            f"not listed; last command {last(self.last_command_s)}, last unit status {last(self.last_unit_s)})"
        )
        return "\n".join(lines)


def _text(source: TimelineSource, m: Any) -> str:
    if source is TimelineSource.TRIAL:
        return f"{m.state}" + (f": {m.detail}" if m.detail else "")
    if source is TimelineSource.OPERATOR:
        return f"{m.action}" + (f": {m.detail}" if m.detail else "")
    if source is TimelineSource.SAFETY:
        return f"{m.kind} in {m.phase or '-'}: {m.message} (value {m.value:.6g}, bound {m.bound:.6g})"
    if source is TimelineSource.ESTOP:
        return f"e-stop from {m.source}: {m.reason}"
    if source is TimelineSource.CAUTERY_COMMAND:
        if m.enable:
            return f"enable ({m.mode})"
        return "off" if m.mode == "off" else f"off ({m.mode})"
    if source is TimelineSource.UNIT:
        out = f"output {'on' if m.enabled else 'off'} ({m.mode})"
        return out + (f", fault: {m.fault}" if m.fault else "")
    return f"{m.kind}: {m.detail}"


def _key(source: TimelineSource, m: Any) -> tuple[Any, ...] | None:
    """What a repeat must equal to be left out (None: every message is listed)."""
    if source is TimelineSource.CAUTERY_COMMAND:
        return (bool(m.enable), str(m.mode))
    if source is TimelineSource.UNIT:
        return (bool(m.enabled), str(m.mode), str(m.fault))
    return None


def log_timeline(path: str | Path) -> Timeline:
    """The timeline of the trial log at ``path`` (truncated logs too).

    Raises:
        LogReadError: ``path`` is not a readable MCAP log (names the file and why).
    """
    log = TrialLog.open(path)
    raw: list[tuple[int, int, TimelineSource, str]] = []
    last_key: dict[TimelineSource, tuple[Any, ...]] = {}
    last_ns: dict[TimelineSource, int] = {}
    last_seq = -1
    repeats = {TimelineSource.CAUTERY_COMMAND: 0, TimelineSource.UNIT: 0}
    present = [t for t in _TOPICS if t in log.topics]
    for i, msg in enumerate(log.messages(present, decode=False)):
        source, msg_type = _TOPICS[msg.topic]
        if msg.definition_problem:  # logged for another definition of the type: its bytes are not read as ours
            raw.append((msg.log_time_ns, i, source, f"undecodable {msg_type.value}: {msg.definition_problem}"))
            continue
        try:
            m = decode(msg_type, msg.data)
        except HardwareError as e:
            raw.append((msg.log_time_ns, i, source, f"undecodable {msg_type.value} ({len(msg.data)} B): {e}"))
            continue
        text = _text(source, m)
        key = _key(source, m)
        if key is not None:
            silence = (msg.log_time_ns - last_ns[source]) * 1e-9 if source in last_ns else 0.0
            last_ns[source] = msg.log_time_ns
            notes = []
            if silence > SILENCE_S:
                notes.append(f"after {silence:.3f} s without one")
            if source is TimelineSource.CAUTERY_COMMAND:
                seq = int(m.seq)
                if 0 <= seq <= last_seq:
                    notes.append(f"sequence number back from {last_seq} to {seq}: a new sender")
                last_seq = seq
            if last_key.get(source) == key and not notes:
                repeats[source] += 1
                continue
            last_key[source] = key
            if notes:
                text += " (" + "; ".join(notes) + ")"
        raw.append((msg.log_time_ns, i, source, text))
    raw.sort(key=lambda r: (r[0], r[1]))
    t0 = raw[0][0] if raw else 0

    def rel(source: TimelineSource) -> float:
        return (last_ns[source] - t0) * 1e-9 if source in last_ns else math.nan

    return Timeline(
        path=str(path),
        entries=tuple(TimelineEntry((t - t0) * 1e-9, t, s, text) for t, _, s, text in raw),
        command_repeats=repeats[TimelineSource.CAUTERY_COMMAND],
        unit_repeats=repeats[TimelineSource.UNIT],
        truncated=bool(log.truncated),
        truncation_reason=log.status.reason if log.truncated else "",
        start_ns=t0,
        last_command_s=rel(TimelineSource.CAUTERY_COMMAND),
        last_unit_s=rel(TimelineSource.UNIT),
        damaged=log.damaged,
        orphaned=log.orphaned,
        unread=dict(log.unread),
        recovered_loss=log.recovered_loss,
    )
