"""Planning success and the out-of-distribution gate over seeded held-out sim scenes (issue 4; issue 7 with
``--calibration``).

For each of N scenes (default 100; seeds from ``--first-seed``, far from the training seeds) the virtual D405
films the scene through librealsense, the runtime's decision pipeline (perception with the stack's settings,
200 × 30 rollouts, learned-return argmax, convergence truncation, gate) plans, and the plan succeeds when the
truncated end point lies within 5 mm of the true attachment. The gate's accept rate is measured on these
in-distribution scenes, its reject rate on perturbed ones: another tissue size, heavy camera noise, an
occluder across the view, a missing tissue.

    python benchmarks/planner_success.py [--scenes 100] [--first-seed 900000] [--models DIR]
        [--calibration cal.json --cell-seed S]   # plan with a recovered calibration of a perturbed sim cell
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=100)
    ap.add_argument("--first-seed", type=int, default=900_000)
    ap.add_argument("--models", type=Path, default=None)
    ap.add_argument("--tolerance", type=float, default=0.005, help="success radius [m]")
    ap.add_argument("--no-perturbed", action="store_true", help="skip the gate's reject-rate scenes")
    ap.add_argument("--calibration", type=Path, default=None, help="recovered calibration file of the sim cell")
    ap.add_argument("--cell-seed", type=int, default=None, help="sim.seed of the perturbed cell calibrated")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    if args.scenes < 1:
        ap.error(f"--scenes must be >= 1 (got {args.scenes})")

    from models.stack import DEFAULT_STACK_DIR, load_stack
    from runtime.decision import DecisionPipeline, DecisionStatus
    from sim_mock.cell_geometry import NOMINAL_T_BASE_TASK, NOMINAL_T_TASK_CAMERA
    from sim_mock.scene import generate_scene
    from sim_mock.scene_params import SceneParams
    from sim_mock.scene_perturbations import with_occluder, without_tissue
    from sim_mock.virtual_d405 import VirtualD405

    stack = load_stack(args.models or DEFAULT_STACK_DIR)
    T_true = np.asarray(NOMINAL_T_TASK_CAMERA, dtype=np.float64)  # where the camera really is (task frame)
    T_believed = T_true  # what the runtime believes
    if args.calibration is not None:
        from datetime import timedelta

        from calibration.calibration_file import load_calibration
        from sim_mock.cell_truth import draw_true_frames

        if args.cell_seed is None:
            ap.error("--calibration needs --cell-seed (the sim.seed of the perturbed cell it was fitted on)")
        truth = draw_true_frames(args.cell_seed, True)
        T_true = np.linalg.inv(truth.T_base_task) @ truth.T_base_camera
        cal = load_calibration(
            args.calibration,
            expected_serial="sim-d405",
            expected_robot="med7",
            max_age=timedelta(days=3650),
            verify_data=False,
        )
        T_believed = cal.T_task_camera()
        print(
            f"camera pose: believed (recovered) vs true differ by "
            f"{1000 * np.linalg.norm(T_believed[:3, 3] - T_true[:3, 3]):.3f} mm"
        )
    _ = NOMINAL_T_BASE_TASK
    pipeline = DecisionPipeline(stack, T_believed)
    # with a recovered calibration, every frame is also planned with the TRUE camera pose: the success rate
    # with the recovered calibration is compared with the rate the same scenes give with a perfect one
    reference = DecisionPipeline(stack, T_true) if args.calibration is not None else None
    thr = stack.manifest.ood.threshold
    rows: list[dict[str, object]] = []
    cam = VirtualD405(generate_scene(SceneParams(seed=args.first_seed)), T_task_camera=T_true, seed=args.first_seed)
    cam.connect()
    t0 = time.monotonic()
    try:
        for i in range(args.scenes):
            seed = args.first_seed + i
            scene = generate_scene(SceneParams(seed=seed))
            variants = [("in_distribution", scene, 0.0005)]
            if not args.no_perturbed:
                variants += [
                    ("tissue_size_0.14", generate_scene(SceneParams(seed=seed, tissue_size=(0.14, 0.14))), 0.0005),
                    ("heavy_noise", scene, 0.006),
                    ("occluder", with_occluder(scene), 0.0005),
                    ("missing_tissue", without_tissue(scene), 0.0005),
                ]
            for name, sc, noise in variants:
                cam.set_scene(sc)
                cam.noise_std = noise
                frame = cam.read()
                d = pipeline.decide(frame, seed=seed)
                score = None if d.plan is None else float(d.plan.gate.score)
                accepted = d.plan is not None and bool(d.plan.gate.accepted)
                err = None if d.attachment is None else float(np.linalg.norm(d.attachment - scene.attachment_task))
                ref: dict[str, object] = {}
                if reference is not None and name == "in_distribution":
                    dr = reference.decide(frame, seed=seed)
                    err_r = (
                        None if dr.attachment is None else float(np.linalg.norm(dr.attachment - scene.attachment_task))
                    )
                    shift = (
                        None
                        if dr.attachment is None or d.attachment is None
                        else float(np.linalg.norm(dr.attachment - d.attachment))
                    )
                    ref = {
                        "true_cal_error_m": err_r,
                        "true_cal_success": dr.status is DecisionStatus.PLANNED
                        and err_r is not None
                        and err_r <= args.tolerance,
                        "end_point_shift_m": shift,
                    }
                rows.append(
                    {
                        **ref,
                        "seed": seed,
                        "variant": name,
                        "status": d.status.value,
                        "gate_score": score,
                        "gate_accepted": accepted,
                        "error_m": err,
                        "success": name == "in_distribution"
                        and d.status is DecisionStatus.PLANNED
                        and err is not None
                        and err <= args.tolerance,
                    }
                )
            r = rows[-len(variants)]
            e = r["error_m"]
            print(
                f"seed {seed}: {r['status']:<16} error {'   n/a' if e is None else f'{1000 * e:6.1f}'} mm, "
                f"gate {r['gate_score']:.3g} (thr {thr:.3g})",
                flush=True,
            )
    finally:
        cam.disconnect()
    ind = [r for r in rows if r["variant"] == "in_distribution"]
    succ = sum(bool(r["success"]) for r in ind)
    acc = sum(bool(r["gate_accepted"]) for r in ind)
    print(
        f"\nplanning success (end point within {1000 * args.tolerance:.0f} mm): {succ}/{len(ind)} = "
        f"{100 * succ / len(ind):.1f} % (target >= 90 %)"
    )
    errs = np.array([r["error_m"] for r in ind if r["error_m"] is not None], dtype=float)
    if errs.size:
        print(f"  end-point error: median {1000 * np.median(errs):.1f} mm, p90 {1000 * np.percentile(errs, 90):.1f} mm")
    if reference is not None:
        succ_t = sum(bool(r["true_cal_success"]) for r in ind)
        shifts = np.array([r["end_point_shift_m"] for r in ind if r["end_point_shift_m"] is not None], dtype=float)
        print(
            f"  same scenes planned with the TRUE camera pose: {succ_t}/{len(ind)} = {100 * succ_t / len(ind):.1f} %"
            f" → recovered − true calibration: {100 * (succ - succ_t) / len(ind):+.1f} points"
        )
        if shifts.size:
            print(
                f"  planned end point, recovered vs true calibration: median shift {1000 * np.median(shifts):.2f} mm,"
                f" max {1000 * shifts.max():.2f} mm ({shifts.size} scenes planned by both)"
            )
    print(f"gate accept rate in distribution: {acc}/{len(ind)} = {100 * acc / len(ind):.1f} % (target >= 95 %)")
    if not args.no_perturbed:
        pert = [r for r in rows if r["variant"] != "in_distribution"]
        rej = sum(not r["gate_accepted"] for r in pert)
        print(
            f"gate reject rate on perturbed scenes: {rej}/{len(pert)} = {100 * rej / len(pert):.1f} % (target >= 90 %)"
        )
        for v in sorted({str(r["variant"]) for r in pert}):
            vr = [r for r in pert if r["variant"] == v]
            print(f"  {v:<18} rejected {sum(not r['gate_accepted'] for r in vr)}/{len(vr)}")
    print(f"total {time.monotonic() - t0:.0f} s")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
