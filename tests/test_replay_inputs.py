"""Replay's decoders of what a log holds besides the plan: ``frames.json`` and ``cell_config.yaml``.

A broken attachment (not JSON, a transform missing, not rigid, NaN, YAML that is not a mapping, an unknown
robot) is a ``ReplayError`` naming the log, the attachment and what is
wrong — and ``cautery replay`` exits 2 with that message, never a traceback. Real MCAP files, real writer.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from runtime.cli.exit_codes import ExitCode
from runtime.cli.main import app
from runtime.planner import PlanStatus
from runtime.replay import ReplayError, executed_path_task, frames_from_json, replay_log
from runtime.trial.runner import FRAMES_ATTACHMENT
from runtime.trial_log import AttachmentName, LogTopic, TrialLog, TrialLogWriter, plan_messages
from runtime.trial_log import builders as b
from tests.test_trial_log_decision import _frame, _log_inputs, _plan

KEYS = ("T_base_task", "T_base_camera", "T_flange_tcp")


def _rigid(seed: int) -> list[list[float]]:
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    T[:3, 3] = np.random.default_rng(seed).uniform(-1, 1, 3)
    return T.tolist()


GOOD = {k: _rigid(i) for i, k in enumerate(KEYS)}


def test_good_frames_decode_exactly() -> None:
    out = frames_from_json(json.dumps({**GOOD, "source": "calibration"}).encode())
    for k in KEYS:
        assert out[k].dtype == np.float64 and out[k].tolist() == GOOD[k]


_json = st.recursive(
    st.none() | st.booleans() | st.floats(allow_nan=True) | st.integers() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=5), inner, max_size=4),
    max_leaves=30,
)


@given(
    replaced=st.dictionaries(st.sampled_from(KEYS), _json, max_size=3),
    dropped=st.sets(st.sampled_from(KEYS), max_size=3),
)
@settings(max_examples=300, deadline=None)
def test_any_frames_document_decodes_to_rigid_transforms_or_is_refused(
    replaced: dict[str, Any], dropped: set[str]
) -> None:
    doc = {k: v for k, v in {**GOOD, **replaced}.items() if k not in dropped}
    try:
        out = frames_from_json(json.dumps(doc).encode())
    except ReplayError as e:
        assert FRAMES_ATTACHMENT in str(e)
        return
    assert not dropped
    for k in KEYS:
        T = out[k]
        assert T.shape == (4, 4) and np.all(np.isfinite(T)) and T[3].tolist() == [0.0, 0.0, 0.0, 1.0]
        assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-6)


@given(st.binary(max_size=64) | st.text(max_size=30).map(str.encode))
@settings(max_examples=200, deadline=None)
def test_any_bytes_decode_or_are_refused(data: bytes) -> None:
    try:
        out = frames_from_json(data)
    except ReplayError:
        return
    assert set(out) == set(KEYS)


@pytest.mark.parametrize(
    ("doc", "why"),
    [
        (b"{not json", "not JSON"),
        (b"[1, 2]", "expected a JSON object"),
        (json.dumps({k: GOOD[k] for k in KEYS[:2]}).encode(), "no 'T_flange_tcp'"),
        (json.dumps({**GOOD, "T_base_task": np.eye(3).tolist()}).encode(), "T_base_task is not a rigid transform"),
        (json.dumps({**GOOD, "T_base_camera": (2 * np.eye(4)).tolist()}).encode(), "T_base_camera is not a rigid"),
        (json.dumps({**GOOD, "T_flange_tcp": "eye"}).encode(), "T_flange_tcp is not a rigid transform"),
    ],
)
def test_broken_frames_are_named(doc: bytes, why: str) -> None:
    with pytest.raises(ReplayError, match=why):
        frames_from_json(doc)


def test_nan_frames_are_refused() -> None:
    nan = {**GOOD, "T_base_task": [[math.nan] * 4] * 4}
    with pytest.raises(ReplayError, match="must be finite"):
        frames_from_json(json.dumps(nan).encode())


# ------------------------------------------------------------------------------------------- whole logs
def _log(path: Path, frames: bytes | None, cell_config: bytes | None = None, joints: int = 0) -> Path:
    frame = _frame(100.0, 1)
    cloud = np.zeros((256, 3), np.float32)
    with TrialLogWriter(path, {"trial_id": "replay-inputs"}) as w:
        if cell_config is not None:
            w.attach(AttachmentName.CELL_CONFIG.value, cell_config, "application/yaml")
        if frames is not None:
            w.attach(FRAMES_ATTACHMENT, frames, "application/json")
        _log_inputs(w, frame, cloud)
        plan = _plan(3, PlanStatus.PLANNED)
        for topic, msg in plan_messages(plan, t=101.0, plan_id="p", input_stamp=frame.timestamp):
            w.log(topic, msg)
        for _ in range(joints):
            w.log(LogTopic.JOINT_STATES, b.joint_state_msg(102.0, np.zeros(7)))
    return path


@pytest.mark.parametrize(
    ("frames", "why"),
    [
        (None, "no frames.json attachment"),
        (b"\xff\xfe not utf-8", "frames.json: not JSON"),
        (json.dumps({**GOOD, "T_base_task": [[1.0] * 4] * 4}).encode(), "T_base_task is not a rigid transform"),
    ],
)
def test_replay_refuses_a_log_with_unusable_frames(tmp_path: Path, frames: bytes | None, why: str) -> None:
    log = _log(tmp_path / "t.mcap", frames)
    with pytest.raises(ReplayError, match=why):
        replay_log(log)
    r = CliRunner().invoke(app, ["replay", str(log)])
    assert r.exit_code == ExitCode.USAGE, r.output
    assert "replay failed" in r.output and why.split(":")[-1].strip() in r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception


@pytest.mark.parametrize(
    ("cell", "why"),
    [
        (b"robot: [unclosed", "cell_config.yaml is not valid YAML"),
        (b"- just\n- a list\n", "cell_config.yaml is a list, expected a mapping"),
        (b"robot:\n  model: med99\n", "cannot build the kinematics of robot 'med99'"),
    ],
)
def test_executed_path_refuses_an_unusable_cell_config(tmp_path: Path, cell: bytes, why: str) -> None:
    log = _log(tmp_path / "t.mcap", json.dumps(GOOD).encode(), cell, joints=3)
    with pytest.raises(ReplayError, match=why):
        executed_path_task(TrialLog.open(log), every=1)


def test_executed_path_with_the_logged_robot(tmp_path: Path) -> None:
    log = _log(tmp_path / "t.mcap", json.dumps(GOOD).encode(), b"robot:\n  model: med7\n", joints=5)
    path = executed_path_task(TrialLog.open(log), every=2)
    assert path is not None and path.shape == (3, 3) and np.all(np.isfinite(path))
    assert np.allclose(path, path[0])  # the arm stood still
