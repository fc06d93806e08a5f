"""``log_timeline`` / ``cautery log timeline``: what happened in a trial, in order, from a real MCAP log."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.ros_messages import MsgType, header, new
from runtime.trial_log import LogReadError, LogTopic, TimelineSource, TrialLogWriter, log_timeline
from runtime.trial_log import builders as b

T0 = 1_700_000_000 * 10**9
MS = 1_000_000


def _command(enable: bool, seq: int, mode: str | None = None) -> object:
    mode = mode if mode is not None else ("cut" if enable else "off")
    return new(MsgType.CAUTERY_COMMAND, header=header(1.0), enable=enable, mode=mode, seq=seq)


def _write(path: Path, items: list[tuple[LogTopic, object, float]]) -> Path:
    """A log of ``items`` (topic, message, log time [ms after T0])."""
    with TrialLogWriter(path, {"trial_id": "t"}) as w:
        for topic, msg, t_ms in items:
            w.log(topic, msg, stamp_ns=T0 + round(t_ms * MS))
        w.close("success")
    return path


def _sim(kind: str, detail: str) -> object:
    return new(MsgType.SIM_EVENT, header=header(1.0), kind=kind, detail=detail, value=0.0)


@pytest.fixture(scope="module")
def trial_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("timeline") / "trial.mcap"
    with TrialLogWriter(path, {"trial_id": "tl-1"}) as w:
        w.log(LogTopic.TRIAL_EVENTS, b.trial_event_msg(1.0, "tl-1", "preflight", "cell sim"), stamp_ns=T0)
        w.log(LogTopic.OPERATOR_ACTIONS, b.operator_action_msg(1.0, "confirm", "approach"), stamp_ns=T0 + 5 * MS)
        w.log(LogTopic.TRIAL_EVENTS, b.trial_event_msg(1.0, "tl-1", "cut"), stamp_ns=T0 + 100 * MS)
        # the cautery command: on, repeated 4 times by the keep-alive, then off, repeated twice
        for i, on in enumerate([True] * 5 + [False] * 3):
            w.log(LogTopic.CAUTERY_COMMAND, _command(on, i + 1), stamp_ns=T0 + (101 + 100 * i) * MS)
        for i, on in enumerate([False, True, True, True, False]):  # the unit's status at 5 Hz
            msg = b.cautery_status_msg(1.0, on, "cut" if on else "off")
            w.log(LogTopic.CAUTERY_STATUS, msg, stamp_ns=T0 + (90 + 150 * i) * MS)
        w.log(LogTopic.SIM_EVENTS, _sim("cut_missed", "no cut: within 5.0 mm for 0.000 s"), stamp_ns=T0 + 650 * MS)
        w.log(
            LogTopic.SAFETY_EVENTS,
            b.safety_event_msg(1.0, "tool_speed", "tool tip too fast", 0.06, 0.05, "cut"),
            stamp_ns=T0 + 700 * MS,
        )
        estop = new(MsgType.ESTOP, header=header(1.0), source="cli", reason="operator")
        w.log(LogTopic.ESTOP, estop, stamp_ns=T0 + 710 * MS)
        w.log(LogTopic.TRIAL_EVENTS, b"\x00\x01\x00\x00garbage", stamp_ns=T0 + 720 * MS)  # as received: undecodable
        w.log(LogTopic.TRIAL_EVENTS, b.trial_event_msg(1.0, "tl-1", "fault", "tool_speed"), stamp_ns=T0 + 800 * MS)
        w.close("fault")
    return path


def test_the_timeline_lists_what_happened_in_order(trial_log: Path) -> None:
    tl = log_timeline(trial_log)
    got = [(round(e.time_s, 3), e.source, e.text) for e in tl.entries]
    assert got == [
        (0.0, TimelineSource.TRIAL, "preflight: cell sim"),
        (0.005, TimelineSource.OPERATOR, "confirm: approach"),
        (0.09, TimelineSource.UNIT, "output off (off)"),
        (0.1, TimelineSource.TRIAL, "cut"),
        (0.101, TimelineSource.CAUTERY_COMMAND, "enable (cut)"),
        (0.24, TimelineSource.UNIT, "output on (cut)"),
        (0.601, TimelineSource.CAUTERY_COMMAND, "off"),
        (0.65, TimelineSource.SIM, "cut_missed: no cut: within 5.0 mm for 0.000 s"),
        (0.69, TimelineSource.UNIT, "output off (off)"),
        (0.7, TimelineSource.SAFETY, "tool_speed in cut: tool tip too fast (value 0.06, bound 0.05)"),
        (0.71, TimelineSource.ESTOP, "e-stop from cli: operator"),
        (0.72, TimelineSource.TRIAL, got[11][2]),
        (0.8, TimelineSource.TRIAL, "fault: tool_speed"),
    ]
    assert got[11][2].startswith("undecodable cautery_msgs/msg/TrialEvent (11 B)")  # listed, not dropped
    assert tl.command_repeats == 6 and tl.unit_repeats == 2 and not tl.truncated


def test_cli_prints_and_serialises_the_timeline(trial_log: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "runtime.cli.log_cli", "timeline", str(trial_log)], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    assert "    0.650 s  sim      cut_missed: no cut" in r.stdout
    assert "(6 repeated cautery commands and 2 repeated unit statuses not listed; last command 0.801 s, " in r.stdout
    assert "t = 0 at 2023-11-14T22:13:20.000+00:00" in r.stdout.splitlines()[0]
    r = subprocess.run(
        [sys.executable, "-m", "runtime.cli.log_cli", "timeline", str(trial_log), "--json"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["start_ns"] == T0 and d["last_command_s"] == pytest.approx(0.801) and not d["truncated"]
    assert len(d["entries"]) == 13 and d["entries"][-1] == {
        "time_s": pytest.approx(0.8),
        "log_time_ns": T0 + 800 * MS,
        "source": "trial",
        "text": "fault: tool_speed",
    }


def test_a_file_that_is_not_a_log_is_refused_naming_it(tmp_path: Path) -> None:
    bad = tmp_path / "notes.mcap"
    bad.write_bytes(b"not an mcap file")
    with pytest.raises(LogReadError, match="notes.mcap"):
        log_timeline(bad)
    r = subprocess.run(
        [sys.executable, "-m", "runtime.cli.log_cli", "timeline", str(bad)], capture_output=True, text=True
    )
    assert r.returncode == 2 and "notes.mcap" in r.stderr


def test_a_truncated_log_shows_what_was_readable(trial_log: Path, tmp_path: Path) -> None:
    """Cut inside the close-time records (as if the trial was killed before its log closed): every message
    written before is still on the timeline, and the timeline says the log is truncated."""
    cut = tmp_path / "killed.mcap"
    data = trial_log.read_bytes()
    cut.write_bytes(data[: data.index(b"cautery.trial_end") - 20])
    tl = log_timeline(cut)
    assert tl.truncated and [e.text for e in tl.entries] == [e.text for e in log_timeline(trial_log).entries]
    assert tl.render().splitlines()[1].startswith("TRUNCATED")


@settings(max_examples=40, deadline=None)
@given(st.lists(st.booleans(), min_size=1, max_size=40))
def test_command_changes_are_listed_and_repeats_counted(
    tmp_path_factory: pytest.TempPathFactory, ons: list[bool]
) -> None:
    """Property: the listed commands are exactly the changes (and the first), the rest counted as repeats."""
    path = tmp_path_factory.mktemp("prop") / "t.mcap"
    with TrialLogWriter(path, {"trial_id": "p"}) as w:
        for i, on in enumerate(ons):
            w.log(LogTopic.CAUTERY_COMMAND, _command(on, i + 1), stamp_ns=T0 + i * MS)
        w.close("success")
    tl = log_timeline(path)
    changes = [on for i, on in enumerate(ons) if i == 0 or on != ons[i - 1]]
    assert [e.text for e in tl.entries] == ["enable (cut)" if on else "off" for on in changes]
    assert tl.command_repeats == len(ons) - len(changes)


def test_a_silence_or_a_new_sender_is_listed_even_when_the_command_repeats(tmp_path: Path) -> None:
    """A keep-alive that stopped for 2 s and resumed, and a sequence number that went back (a new sender),
    are what the unit's watchdog and an engineer care about: listed, not collapsed into the repeats."""
    C = LogTopic.CAUTERY_COMMAND
    tl = log_timeline(
        _write(
            tmp_path / "gap.mcap",
            [
                (C, _command(True, 10, "coag"), 20),
                (C, _command(True, 11, "coag"), 120),  # a repeat
                (C, _command(True, 12, "coag"), 2120),  # 2 s later
                (C, _command(True, 1, "coag"), 2220),  # seq back to 1
                (C, _command(True, 2, "coag"), 2320),  # a repeat
            ],
        )
    )
    assert [(round(e.time_s, 2), e.text) for e in tl.entries] == [
        (0.0, "enable (coag)"),
        (2.1, "enable (coag) (after 2.000 s without one)"),
        (2.2, "enable (coag) (sequence number back from 12 to 1: a new sender)"),
    ]
    assert tl.command_repeats == 2 and tl.last_command_s == pytest.approx(2.3)


def test_a_mode_switch_and_a_fault_are_changes(tmp_path: Path) -> None:
    C, U = LogTopic.CAUTERY_COMMAND, LogTopic.CAUTERY_STATUS
    tl = log_timeline(
        _write(
            tmp_path / "modes.mcap",
            [
                (C, _command(True, 1, "cut"), 0),
                (C, _command(True, 2, "coag"), 100),  # same enable, other mode: a change
                (C, _command(False, 3, "cut"), 200),  # an off that names a mode: said so
                (C, _command(False, 4, "off"), 300),
                (U, b.cautery_status_msg(1.0, False, "off"), 0),
                (U, b.cautery_status_msg(1.0, False, "off", "watchdog: no command for 0.5 s"), 20),
                (U, b.cautery_status_msg(1.0, False, "off", "watchdog: no command for 0.5 s"), 40),
            ],
        )
    )
    by = [(e.source.value, e.text) for e in tl.entries]
    assert ("command", "enable (coag)") in by and ("command", "off (cut)") in by and ("command", "off") in by
    assert ("unit", "output off (off), fault: watchdog: no command for 0.5 s") in by
    assert tl.command_repeats == 0 and tl.unit_repeats == 1


def test_a_log_cut_inside_its_messages_says_where_it_stops(tmp_path: Path) -> None:
    """A log killed while the unit was on: the timeline ends on "output on", so it says it is truncated,
    where reading stopped, and when the last status was seen."""
    U = LogTopic.CAUTERY_STATUS
    items = [(U, b.cautery_status_msg(1.0, i >= 10, "cut" if i >= 10 else "off"), 20.0 * i) for i in range(4000)]
    path = _write(tmp_path / "long.mcap", items)
    data = path.read_bytes()
    cut = tmp_path / "killed.mcap"
    cut.write_bytes(data[: len(data) // 2])
    tl = log_timeline(cut)
    assert tl.truncated and tl.truncation_reason
    assert [e.text for e in tl.entries] == ["output off (off)", "output on (cut)"]
    assert 0.2 < tl.last_unit_s < 79.0 and tl.unit_repeats == round(tl.last_unit_s / 0.02) - 1
    text = tl.render()
    assert "TRUNCATED" in text and f"last unit status {tl.last_unit_s:.3f} s" in text
