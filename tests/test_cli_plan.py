"""``cautery plan`` end to end in the sim cell (the shipped stack, the virtual D405 through librealsense's
software device, real onnxruntime): a plan near the true attachment, and ``--threads 2`` (two concurrent
rollout blocks) gives the same plan as one thread."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from runtime.cli.exit_codes import ExitCode
from runtime.cli.main import app
from tests.conftest import panel_text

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


def test_a_refused_plan_says_its_best_rollout_is_not_used(tmp_path: Path) -> None:
    """A stack whose gate refuses everything: the summary names the planner's best rollout as not used (it
    read "chosen #N", as if a trajectory had been chosen)."""
    from models.defaults import paper_stack_spec
    from models.export import StackNetworks, export_stack

    refusing = tmp_path / "refusing_stack"
    export_stack(
        StackNetworks.random(1), paper_stack_spec(data="random (test)", tool="test", ood_threshold=1e-9), refusing
    )
    result = runner.invoke(app, ["plan", "--cell", "sim", "--seed", "3", "--models", str(refusing)])
    assert result.exit_code == ExitCode.REFUSED, result.output
    assert "decision: OOD_REFUSED" in result.output and "best (not used: no plan) #" in result.output, result.output
    assert "chosen #" not in result.output
    planned = runner.invoke(app, ["plan", "--cell", "sim", "--seed", "3"])
    assert planned.exit_code == 0 and "chosen #" in planned.output, planned.output


def test_plan_png_is_written_and_said(tmp_path: Path) -> None:
    out = tmp_path / "plan.png"
    result = runner.invoke(app, ["plan", "--cell", "sim", "--seed", "3", "--png", str(out)])
    assert result.exit_code == 0, result.output
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"  wrote {out}" in result.output, result.output


def test_threads_out_of_range_is_a_usage_error() -> None:
    result = runner.invoke(app, ["plan", "--cell", "sim", "--threads", "0"])
    assert result.exit_code == ExitCode.USAGE
    assert "--threads" in result.output


@pytest.mark.parametrize(
    ("args", "named"),
    [
        # a planner seed is a uint64: one past it used to crash `plan` with a traceback (exit 1) and fault a
        # real-cell trial after its cell had opened and a frame been captured
        (["plan", "--cell", "sim", "--plan-seed", str(2**64)], "Invalid value for '--plan-seed'"),
        (["trial", "--cell", "sim", "--seed", str(2**64), "--yes"], "Invalid value for '--seed'"),
        # in the sim cell the seed is also the scene's (int32): named as the option, not as sim.seed
        (["plan", "--cell", "sim", "--seed", str(2**31)], "--seed 2147483648: in the sim cell"),
        (["trial", "--cell", "sim", "--seed", str(2**31), "--yes"], "--seed 2147483648: in the sim cell"),
    ],
)
def test_a_seed_out_of_range_is_a_usage_error_naming_the_option(
    args: list[str], named: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # no log directory may appear: nothing started
    result = runner.invoke(app, args)
    assert result.exit_code == ExitCode.USAGE, result.output
    assert named in panel_text(result.output), result.output
    assert not (tmp_path / "logs").exists()


def test_the_cli_seed_bound_is_the_planners() -> None:
    from runtime.cell_config import SimSceneConfig
    from runtime.cli.seed_options import PLAN_SEED_MAX, SIM_SEED_MAX
    from runtime.planner.settings import SEED_MAX

    assert PLAN_SEED_MAX == SEED_MAX
    assert SimSceneConfig.model_fields["seed"].metadata[-1].le == SIM_SEED_MAX


def test_without_seed_a_sim_cell_file_keeps_its_own_scene_seed(tmp_path: Path) -> None:
    """``--seed`` defaulted to 0 and overwrote the file's ``sim.seed``: a calibration made in that file's scene
    was then used in another scene."""
    from runtime.cell_config import cell_config_from_dict, load_cell_config
    from runtime.cli.seed_options import seeded_cell

    base = {"name": "s3", "kind": "sim", "sim": {"seed": 3}}
    cfg = cell_config_from_dict(base)
    assert seeded_cell(cfg, None) == (cfg, 3)
    five, seed = seeded_cell(cfg, 5)
    assert seed == 5 and five.sim is not None and five.sim.seed == 5
    assert seeded_cell(load_cell_config("sim"), None)[1] == 0  # the built-in cell: its sim.seed, 0
    real = cell_config_from_dict({"name": "r", "kind": "real", "calibration": {"file": "c.json"}})
    assert seeded_cell(real, None) == (real, 0) and seeded_cell(real, 7) == (real, 7)
    f = tmp_path / "seed3.yaml"
    f.write_text("name: s3\nkind: sim\nsim: {seed: 3}\n")
    result = runner.invoke(app, ["plan", "--cell", str(f), "--json"])
    assert result.exit_code == 0, result.output
    from_file = json.loads(result.stdout)
    assert from_file["seed"] == 3
    assert from_file["end_point_task"] == _plan()["end_point_task"]  # the same scene and plan as --seed 3


def test_a_different_seed_for_a_calibrated_cell_with_perturbed_frames_is_refused(tmp_path: Path) -> None:
    """The seed draws a perturbed sim cell's true frames: another seed than the file's with the file's
    calibration would move (and cut) with frames the calibration does not fit."""
    from runtime.cell_config import cell_config_from_dict
    from runtime.cli.seed_options import seeded_cell
    from runtime.errors import ConfigError

    cal = tmp_path / "cal7.json"
    data = {"name": "s7", "kind": "sim", "sim": {"seed": 7, "perturb_frames": True}, "calibration": {"file": str(cal)}}
    cfg = cell_config_from_dict(data)
    with pytest.raises(ConfigError) as ei:
        seeded_cell(cfg, 8)
    msg = str(ei.value)
    assert "--seed 8" in msg and "sim.seed 7" in msg and str(cal) in msg and "--seed 7" in msg, msg
    assert seeded_cell(cfg, 7)[1] == 7 and seeded_cell(cfg, None)[1] == 7  # its own scene: fine
    unperturbed = cell_config_from_dict({**data, "sim": {"seed": 7}})
    assert seeded_cell(unperturbed, 8)[1] == 8  # nominal frames in every scene: the calibration still fits
    uncalibrated = cell_config_from_dict({**data, "calibration": {}})
    assert seeded_cell(uncalibrated, 8)[1] == 8  # the sim cell makes its own calibration from the new scene
    f = tmp_path / "s7.yaml"
    f.write_text(json.dumps(data))
    result = runner.invoke(app, ["plan", "--cell", str(f), "--seed", "8"])
    assert result.exit_code == ExitCode.USAGE and "sim.seed 7" in result.output, result.output


def test_the_cells_rollouts_and_horizon_are_the_plans(tmp_path: Path) -> None:
    """``models.rollouts`` / ``models.horizon`` were validated and then ignored (200 × 30 planned)."""
    f = tmp_path / "small.yaml"
    f.write_text("name: small\nkind: sim\nsim: {seed: 3}\nmodels: {rollouts: 20, horizon: 10}\n")
    result = runner.invoke(app, ["plan", "--cell", str(f), "--json"])
    assert result.exit_code in (ExitCode.OK, ExitCode.REFUSED), result.output
    out = json.loads(result.stdout)
    assert out["rollouts"] == 20 and out["horizon"] == 10, out


@pytest.mark.parametrize(
    ("error", "code", "said"),
    [
        (None, ExitCode.REFUSED, "camera refused: DeviceTimeoutError: no depth frame within 5.0 s"),
        (KeyboardInterrupt, ExitCode.ABORTED, "plan aborted (Ctrl-C)"),
    ],
)
def test_a_camera_that_fails_to_deliver_a_frame_refuses_the_plan(
    monkeypatch: pytest.MonkeyPatch, error: type[BaseException] | None, code: ExitCode, said: str
) -> None:
    """A frame timeout was a traceback and exit 1 (the same fault in a trial is a refusal, exit 3); Ctrl-C
    while it waits was exit 130 (the README says 4)."""
    import runtime.cell
    from hardware.errors import DeviceTimeoutError

    real_open = runtime.cell.open_camera
    disconnected: list[bool] = []

    def open_failing(cfg: Any) -> Any:
        camera, frames, truth = real_open(cfg)

        class _Failing:
            def read(self, timeout_s: float) -> Any:
                if error is not None:
                    raise error
                raise DeviceTimeoutError(f"no depth frame within {timeout_s} s")

            def disconnect(self) -> None:
                disconnected.append(True)
                camera.disconnect()

        return _Failing(), frames, truth

    monkeypatch.setattr(runtime.cell, "open_camera", open_failing)
    result = runner.invoke(app, ["plan", "--cell", "sim", "--seed", "3"])
    assert result.exit_code == code, (result.exit_code, result.output)
    assert said in result.output, result.output
    assert disconnected == [True]
