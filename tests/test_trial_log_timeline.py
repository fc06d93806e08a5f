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


def _command(enable: bool, seq: int) -> object:
    return new(MsgType.CAUTERY_COMMAND, header=header(1.0), enable=enable, mode="cut" if enable else "off", seq=seq)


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
    assert "(6 repeated cautery commands and 2 repeated unit statuses not listed)" in r.stdout
    r = subprocess.run(
        [sys.executable, "-m", "runtime.cli.log_cli", "timeline", str(trial_log), "--json"],
        capture_output=True,
        text=True,
    )
    d = json.loads(r.stdout)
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
    assert "TRUNCATED" in tl.render().splitlines()[0]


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
