"""``cautery log info LOG [--json]`` and ``cautery log recover`` on real files, as subprocesses
(``python -m runtime.cli.log_cli``, the module the lead registers as ``cautery log``)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from runtime.trial_log import AttachmentName, LogTopic, TrialLog, TrialLogWriter
from runtime.trial_log import builders as b
from tests.conftest import panel_text

CELL_YAML = b"name: sim\nkind: sim\n"


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "runtime.cli.log_cli", *args], capture_output=True, text=True, timeout=60
    )


@pytest.fixture(scope="module")
def trial_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "trial.mcap"
    t0 = 1_700_000_000 * 10**9
    meta = {"trial_id": "cli-1", "cell": "sim", "note": "n" * 250, "operator": "o" * 100, "scene": "s" * 100}
    with TrialLogWriter(path, meta) as w:
        w.attach(AttachmentName.CELL_CONFIG.value, CELL_YAML, "application/yaml")
        for i in range(201):  # 1 s at 200 Hz
            w.log(LogTopic.JOINT_STATES, b.joint_state_msg(1.0, np.zeros(7)), stamp_ns=t0 + i * 5_000_000)
        for i, state in enumerate(("preflight", "capture", "plan", "done")):
            w.log(
                LogTopic.TRIAL_EVENTS, b.trial_event_msg(1.0, "cli-1", state), stamp_ns=t0 + i * 300_000_000
            )
        w.close("success")
    return path


def test_info_json_on_a_complete_log(trial_log: Path) -> None:
    r = _cli("info", str(trial_log), "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["complete"] and info["closed_cleanly"] and not info["truncated"]
    assert info["outcome"] == "success" and info["profile"] == "ros2" and info["message_count"] == 205
    assert info["duration_s"] == pytest.approx(1.0) and info["dropped"] == 0
    topics = {t["topic"]: t for t in info["topics"]}
    assert topics["/lbr/joint_states"]["count"] == 201 and topics["/lbr/joint_states"]["gaps"] == 0
    assert topics["/lbr/joint_states"]["rate_hz"] == pytest.approx(200.0)
    assert topics["/trial/events"]["msg_type"] == "cautery_msgs/msg/TrialEvent"
    # 4 events over 0.9 s are no stream: no rate (two events 46 µs apart read as "21911 Hz")
    assert topics["/trial/events"]["count"] == 4 and topics["/trial/events"]["rate_hz"] == 0.0
    (att,) = info["attachments"]
    assert att["name"] == "cell_config.yaml" and att["size"] == len(CELL_YAML) and att["verified"]
    names = [m["name"] for m in info["metadata"]]
    assert names[0] == "cautery.trial" and "cautery.trial_end" in names
    trial = next(m for m in info["metadata"] if m["name"] == "cautery.trial")
    assert trial["entries"]["trial_id"] == "cli-1"


def test_info_text_and_a_truncated_log(trial_log: Path, tmp_path: Path) -> None:
    text = _cli("info", str(trial_log))
    assert text.returncode == 0 and "/lbr/joint_states" in text.stdout and "closed cleanly" in text.stdout
    events = next(line for line in text.stdout.splitlines() if "/trial/events" in line)
    assert " - " in events and "Hz" not in events, events
    trial = next(line for line in text.stdout.splitlines() if line.startswith("  cautery.trial:"))
    assert "max_queue=" in trial  # every key shown (the line was cut at 300 characters, its last keys lost)
    assert f"note={'n' * 120}…," in trial  # a long value is cut, and marked
    cut = tmp_path / "cut.mcap"
    data = trial_log.read_bytes()
    end = data.index(b"cautery.trial_end") - 20  # inside the close-time records: as if killed before close
    cut.write_bytes(data[:end])
    r = _cli("info", str(cut), "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["truncated"] and not info["complete"] and not info["closed_cleanly"] and info["dropped"] == -1
    assert info["truncation_reason"] and info["readable_bytes"] <= end and info["message_count"] == 205
    assert "TRUNCATED" in _cli("info", str(cut)).stdout

    out = tmp_path / "rec.mcap"
    rec = _cli("recover", str(cut), str(out))
    assert rec.returncode == 0, rec.stderr
    assert "source truncated" in rec.stdout
    fixed = TrialLog.open(out)
    assert fixed.complete and fixed.message_count == info["message_count"]
    assert _cli("recover", str(cut), str(out)).returncode == 2  # never overwrites
    txt = tmp_path / "rec.txt"
    wrong = _cli("recover", str(cut), str(txt))  # it writes MCAP: any other ending is refused, nothing written
    assert wrong.returncode == 2 and "does not end in .mcap" in panel_text(wrong.stderr), wrong.stderr
    assert not txt.exists()


def test_info_on_something_else_fails_with_a_reason(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_text("not a log")
    r = _cli("info", str(junk))
    assert r.returncode == 2 and "not an MCAP file" in r.stderr
    r = _cli("info", str(tmp_path / "absent.mcap"), "--json")
    assert r.returncode == 2 and "cannot open" in r.stderr
