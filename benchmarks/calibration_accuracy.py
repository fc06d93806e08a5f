"""Calibration accuracy in the sim cell over several seeds, against the issue's targets.

For each seed the sim cell draws its TRUE frames perturbed from nominal (camera ±10 mm / ±2°, tool ±2 mm / ±1°,
task ±5 mm / ±1°, fiducial mounting ±1 mm; ``sim_mock.cell_truth``) with camera noise on (σ = 0.5 mm at
0.3 m unless ``--noise``), runs every routine end to end (the mock KUKA process over real zenoh moves the
fiducial and the tool, the virtual D405 films through librealsense), writes the calibration file and compares
it with the truth: ``T_base_camera`` (mm, deg), tool tip offset (mm), ``T_base_task`` (mm, deg); targets
1 mm / 0.2°, 0.5 mm, 1 mm / 0.2°. A short check (two points, truth-measured) is run too.

    .venv/bin/python benchmarks/calibration_accuracy.py [--seeds 10] [--first 0] [--noise 0.0005]
        [--loaded-machine] [--out-dir DIR]

``--loaded-machine`` relaxes the arm-state staleness limit to 0.5 s, the tracking error to 0.1 rad, the
deadline misses to 100, the mock's command watchdog to 1 s and velocity-guard allowance to 50 ms, and halves
the motion speed (0.25 rad/s, 0.05 m/s) (a
shared 2-core machine stalls processes for 50–150 ms at times; the safety limits then stop the arm, correctly,
and the seed is reported as FAULT). Wall times are noisy here.
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from runtime.calibration_routines.accuracy import ISSUE_TARGETS, calibration_accuracy
from runtime.calibration_routines.joint_trajectory import MotionCaps
from runtime.calibration_routines.runner import CellCalibration
from runtime.cell import open_cell, terminate_process
from runtime.cli.calibrate import calibration_config


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


_RELAXED_MOCK = """
import sys
from sim_mock.mock_kuka import MockKukaConfig, run_mock_kuka
from hardware.zenoh_session import ZenohEndpoints
cfg = MockKukaConfig(command_timeout=1.0, jump_tolerance_s=0.05)
run_mock_kuka(cfg, ZenohEndpoints(listen=(sys.argv[1],)), on_ready=lambda: print("mock-kuka ready", flush=True))
"""


def _spawn_mock(endpoint: str, relaxed: bool) -> subprocess.Popen[str]:
    """The mock KUKA process: ``cautery sim kuka`` (cell defaults), or with the relaxed watchdog (1 s) and
    velocity-guard allowance (50 ms; zenoh drops queued commands under CPU starvation) for a loaded machine."""
    if relaxed:
        cmd = [sys.executable, "-c", _RELAXED_MOCK, endpoint]
    else:
        cmd = [str(Path(sys.executable).with_name("cautery")), "sim", "kuka", "--listen", endpoint]
    p = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"}
    )
    ready = threading.Event()

    def pump() -> None:
        assert p.stdout is not None
        for line in p.stdout:
            if line.startswith("mock-kuka ready"):
                ready.set()

    threading.Thread(target=pump, daemon=True).start()
    try:
        if not ready.wait(60.0):
            raise SystemExit("the mock KUKA did not come up within 60 s")
    except BaseException:
        terminate_process(p, timeout_s=5.0)
        raise
    return p


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--noise", type=float, default=0.0005, help="depth noise sigma at 0.3 m [m]")
    ap.add_argument("--loaded-machine", action="store_true", help="relax state timeout / tracking / watchdog")
    ap.add_argument("--seed-list", type=int, nargs="*", default=None, help="explicit seeds (overrides --first/--seeds)")
    ap.add_argument("--out-dir", type=Path, default=None)
    a = ap.parse_args()
    if a.seeds < 1 and not a.seed_list:
        ap.error(f"--seeds must be >= 1 (got {a.seeds})")
    out_dir = a.out_dir if a.out_dir is not None else Path(tempfile.mkdtemp(prefix="calib-bench-"))
    seeds = list(a.seed_list) if a.seed_list else list(range(a.first, a.first + a.seeds))
    # loaded machine: half-speed moves too (a starved mock lags its commands in proportion to their speed)
    caps = (
        MotionCaps(joint_velocity=0.25, joint_acceleration=1.5, joint_jerk=15.0, tool_speed=0.05)
        if a.loaded_machine
        else None
    )
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    mock = _spawn_mock(endpoint, a.loaded_machine)
    t = ISSUE_TARGETS
    limits = "loaded-machine limits" if a.loaded_machine else "cell limits"
    print(
        f"targets: camera {t.camera_translation * 1e3:.1f} mm / {math.degrees(t.camera_rotation):.2f} deg, tool "
        f"{t.tool_offset * 1e3:.1f} mm, task {t.task_translation * 1e3:.1f} mm / {math.degrees(t.task_rotation):.2f} "
        f"deg; camera noise {a.noise * 1e3:.2f} mm at 0.3 m; {limits}"
    )
    print(
        f"{'seed':>4} {'cam mm':>8} {'cam deg':>8} {'tool mm':>8} {'task mm':>8} {'task deg':>9} {'he rms':>7} "
        f"{'chk mm':>7} {'time s':>7}  verdict"
    )
    passed = 0
    worst = {"camera_mm": 0.0, "camera_deg": 0.0, "tool_mm": 0.0, "task_mm": 0.0, "task_deg": 0.0}
    try:
        for seed in seeds:
            cfg = calibration_config("sim", seed, nominal=False).with_overrides(
                zenoh={"connect": [endpoint]}, sim={"camera_noise": a.noise}
            )
            if a.loaded_machine:
                cfg = cfg.with_overrides(
                    safety={"state_timeout": 0.5, "max_tracking_error": 0.1}, control={"max_deadline_misses": 100}
                )
            t0 = time.monotonic()
            try:
                with open_cell(cfg, spawn_mock=False) as cell:
                    run = CellCalibration.for_sim(cell, out_dir / f"seed{seed}" / "cal.json", caps=caps)
                    try:
                        cal = run.run_all()
                        report = run.check(cal, points_task=[[0.0, -0.40, 0.05], [0.0, -0.3, 0.05]])
                    finally:
                        run.close()
                    truth = cell.truth
                    assert truth is not None
                    f = truth.frames
                    acc = calibration_accuracy(cal, f.T_base_camera, f.T_flange_tcp, f.T_base_task)
            except Exception as e:  # noqa: BLE001 - a benchmark reports and goes on
                print(f"{seed:>4} FAULT after {time.monotonic() - t0:.1f} s: {type(e).__name__}: {str(e)[:160]}")
                continue
            d = acc.as_dict()
            for k in worst:
                worst[k] = max(worst[k], float(d[k]))
            passed += int(acc.passed)
            print(
                f"{seed:>4} {d['camera_mm']:8.4f} {d['camera_deg']:8.4f} {d['tool_mm']:8.4f} {d['task_mm']:8.4f} "
                f"{d['task_deg']:9.4f} {cal.T_base_camera.residuals.rms * 1e3:7.4f} {report.max_error * 1e3:7.4f} "
                f"{time.monotonic() - t0:7.1f}  {'PASS' if acc.passed else 'FAIL'}",
                flush=True,
            )
    finally:
        terminate_process(mock, timeout_s=5.0)
    print(
        f"{passed}/{len(seeds)} seeds within every target; worst: camera {worst['camera_mm']:.4f} mm / "
        f"{worst['camera_deg']:.4f} deg, tool {worst['tool_mm']:.4f} mm, task {worst['task_mm']:.4f} mm / "
        f"{worst['task_deg']:.4f} deg; files under {out_dir}"
    )
    return 0 if passed == len(seeds) else 1


if __name__ == "__main__":
    raise SystemExit(main())
