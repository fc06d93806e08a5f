"""``cautery plan`` end to end in the sim cell (the shipped stack, the virtual D405 through librealsense's
software device, real onnxruntime): a plan near the true attachment, and ``--threads 2`` (two concurrent
rollout blocks) gives the same plan as one thread."""

from __future__ import annotations

import json
from typing import Any

from typer.testing import CliRunner

from runtime.cli.exit_codes import ExitCode
from runtime.cli.main import app

runner = CliRunner()


def _plan(*args: str) -> dict[str, Any]:
    result = runner.invoke(app, ["plan", "--cell", "sim", "--seed", "3", "--json", *args])
    assert result.exit_code == 0, result.output
    out: dict[str, Any] = json.loads(result.stdout)
    return out


def test_plan_in_the_sim_cell_lands_near_the_attachment_on_one_and_two_threads() -> None:
    one = _plan()
    two = _plan("--threads", "2")
    assert one["threads"] == 1 and two["threads"] == 2
    for s in (one, two):
        assert s["status"] == "planned" and s["rollouts"] == 200 and s["horizon"] == 30
        assert s["distance_to_truth_m"] < 0.005
    assert two["truncation_index"] == one["truncation_index"] and two["chosen_index"] == one["chosen_index"]
    assert max(abs(a - b) for a, b in zip(one["end_point_task"], two["end_point_task"], strict=True)) < 1e-6


def test_threads_out_of_range_is_a_usage_error() -> None:
    result = runner.invoke(app, ["plan", "--cell", "sim", "--threads", "0"])
    assert result.exit_code == ExitCode.USAGE
    assert "--threads" in result.output
