"""End to end: the ``--smoke`` training (mock-cell clouds → AE → T-REX → PPO → ONNX export) writes a stack
that verifies, loads, plans with the runtime planner, carries its provenance, and evaluates; a baseline
policy assembles into its own verified stack and a corrupted one is refused."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from models.errors import StackVerificationError
from models.export import StackNetworks
from models.manifest import OutlierMethod, load_manifest
from models.stack import load_stack
from models.training.baseline_stacks import baseline_stack, read_baselines, write_baseline_policies
from models.training.config import TRAINING_RECORD, TrainingConfig
from models.training.pipeline import train_stack
from models.verify import verify_stack
from runtime.cli.main import app
from runtime.perception import PerceptionSettings
from runtime.perception.manifest_bridge import perception_settings_from_manifest
from runtime.planner import Planner, PlannerSettings, PlanStatus


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("smoke")
    out, work = root / "stack", root / "work"
    train_stack(TrainingConfig.smoke(seed=3), out, work, show_progress=False, evaluate=True, eval_scenes=3)
    return out, work


def test_smoke_stack_verifies_and_carries_its_provenance(smoke: tuple[Path, Path]) -> None:
    out, _ = smoke
    report = verify_stack(out)
    assert report.ok, report.issues
    m = load_manifest(out)
    assert m.provenance.seed == 3
    assert m.provenance.code_version and m.provenance.code_version != ""
    assert "K=6 scenes" in m.provenance.data
    assert {"autoencoder.lambda", "reward.heldout_accuracy", "autoencoder.val_chamfer_mean"} <= set(
        m.provenance.metrics
    )
    lam = m.provenance.metrics["autoencoder.lambda"]
    assert 0.0 < lam < 10.0
    cal = m.ood.calibration
    assert cal is not None and m.ood.threshold == pytest.approx(1.5 * cal.p99)
    s = PerceptionSettings()
    assert m.perception.crop_min == s.crop.min and m.perception.voxel_size == s.voxel_size
    # the runtime builds its perception from the manifest: exactly the settings the clouds were made with
    assert perception_settings_from_manifest(m.perception) == s
    assert m.perception.outlier.method is OutlierMethod.GRID and m.perception.sampling_grid == s.sampling_grid
    assert "camera path virtual_d405" in m.provenance.data
    record = json.loads((out / TRAINING_RECORD).read_text())
    assert record["perception_settings"] == s.to_dict()
    assert record["data"]["ae_clouds"] == 60 and "evaluation" in record
    assert record["evaluation"]["planning"]["learned"]["scenes"] == 3


def test_smoke_stack_plans_through_the_runtime_planner(smoke: tuple[Path, Path]) -> None:
    out, work = smoke
    stack = load_stack(out)
    clouds = sorted((work / "clouds").glob("eval-*/chunk_00000.npz"))
    assert clouds, "evaluation clouds were cached in the work dir"
    with np.load(clouds[0]) as z:
        cloud = z["points"][0]
    plan = Planner(stack, PlannerSettings()).plan(cloud, seed=7)
    assert plan.rollouts.shape == (200, 31, 3)
    assert plan.status in (PlanStatus.PLANNED, PlanStatus.NO_CONVERGENCE, PlanStatus.OOD_REFUSED)
    again = Planner(stack, PlannerSettings()).plan(cloud, seed=7)
    np.testing.assert_array_equal(plan.rollouts, again.rollouts)


def test_cli_eval_json_on_the_smoke_stack(smoke: tuple[Path, Path]) -> None:
    out, work = smoke
    res = CliRunner().invoke(
        app, ["models", "eval", str(out), "--json", "--scenes", "3", "--workdir", str(work)]
    )
    assert res.exit_code == 0, res.output
    figures = json.loads(res.stdout)
    assert 0.0 <= figures["reward"]["heldout_pair_accuracy"] <= 1.0
    assert figures["planning"]["learned"]["scenes"] == 3
    assert figures["autoencoder"]["heldout_chamfer_mean_m2"] > 0.0


def test_baseline_policy_assembles_into_a_verified_stack(smoke: tuple[Path, Path], tmp_path: Path) -> None:
    out, _ = smoke
    stack_dir = tmp_path / "with-baseline"
    import shutil

    shutil.copytree(out, stack_dir)
    spec = load_manifest(stack_dir).spec()
    write_baseline_policies(stack_dir, {"other": StackNetworks.random(seed=11)}, spec)
    assert set(read_baselines(stack_dir)) == {"other"}
    assembled = baseline_stack(stack_dir, "other", tmp_path / "work")
    st = load_stack(assembled)
    assert st.hashes["policy"] == read_baselines(stack_dir)["other"]["sha256"]
    assert st.hashes["encoder"] == load_manifest(stack_dir).hashes()["encoder"]
    # one changed byte in the baseline file: the assembled stack is refused, naming the file
    f = stack_dir / read_baselines(stack_dir)["other"]["file"]
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 0xFF
    f.write_bytes(bytes(data))
    with pytest.raises(StackVerificationError, match="policy.onnx"):
        load_stack(baseline_stack(stack_dir, "other", tmp_path / "work2"))
