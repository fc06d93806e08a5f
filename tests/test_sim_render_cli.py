"""``cautery sim render`` as a user runs it: a subprocess writing a valid PLY, PNG and .db3."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import open3d as o3d

from hardware.realsense import RealSenseCamera
from sim_mock.scene import generate_scene
from sim_mock.scene_params import SceneParams

CAUTERY = str(Path(sys.executable).with_name("cautery"))  # the venv the tests run in


def run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [CAUTERY, "sim", "render", *args], cwd=cwd, capture_output=True, text=True, timeout=120
    )


def printed_attachment(stdout: str) -> np.ndarray:
    m = re.search(r"x=(-?[\d.]+) y=(-?[\d.]+) z=(-?[\d.]+) m", stdout)
    assert m, stdout
    return np.array([float(g) for g in m.groups()])


def test_render_seed_writes_cloud_and_picture(tmp_path: Path) -> None:
    r = run("--seed", "3", "--out", "tmp.ply", "--png", "tmp.png", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    truth = generate_scene(SceneParams(seed=3)).attachment_task
    assert np.allclose(printed_attachment(r.stdout), truth, atol=6e-5)
    cloud = np.asarray(o3d.io.read_point_cloud(str(tmp_path / "tmp.ply")).points)
    assert cloud.shape[0] > 100_000 and cloud.shape[1] == 3
    # task frame: the table (z = 0.025) and the tissue up to the lifted edge (~0.09 m), on the 0.6 m table
    assert np.percentile(cloud[:, 2], 1) > 0.02 and cloud[:, 2].max() < 0.1
    assert np.all(np.abs(cloud[:, 0]) < 0.31) and np.all((cloud[:, 1] > -0.76) & (cloud[:, 1] < -0.14))
    on_tissue = (np.abs(cloud[:, 0]) < 0.09) & (cloud[:, 1] > -0.55) & (cloud[:, 1] < -0.36)
    assert np.percentile(cloud[on_tissue, 2], 99) > 0.06  # the retracted flap is in the cloud
    png = (tmp_path / "tmp.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


def test_render_attachment_override_and_record(tmp_path: Path) -> None:
    r = run(
        "--attachment",
        "0.01",
        "-0.40",
        "--lift-height",
        "0.05",
        "--stiffness",
        "2",
        "--noise",
        "0.0",
        "--out",
        "a.ply",
        "--record",
        "a.db3",
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert np.allclose(printed_attachment(r.stdout), [0.01, -0.40, 0.03])
    with RealSenseCamera(recording=tmp_path / "a.db3") as cam:
        frame = cam.read(timeout_s=2.0)
    assert frame.serial == "sim-d405" and (frame.depth > 0).mean() > 0.5
    cloud = np.asarray(o3d.io.read_point_cloud(str(tmp_path / "a.ply")).points)
    assert cloud[:, 2].max() < 0.025 + 0.005 + 0.05 + 0.002  # lifted by 5 cm, not the default 6 cm


def test_render_refuses_bad_parameters(tmp_path: Path) -> None:
    r = run("--attachment", "0.5", "-0.40", "--out", "x.ply", cwd=tmp_path)
    assert r.returncode == 2  # a bad option value is a usage error, as every other command's (it exited 1)
    assert "--attachment: attachment" in r.stderr and "must lie on the tissue" in r.stderr
    assert not (tmp_path / "x.ply").exists()
    for option, value in (("--noise", "-1"), ("--lift-height", "0.5"), ("--stiffness", "0")):
        r = run(option, value, "--out", "x.ply", cwd=tmp_path)
        assert r.returncode == 2 and f"Invalid value for '{option}'" in r.stderr, (option, r.stderr)
        assert not (tmp_path / "x.ply").exists()
    r = run("--cell", str(tmp_path / "missing.yaml"), cwd=tmp_path)
    assert r.returncode == 2 and "does not exist" in r.stderr
