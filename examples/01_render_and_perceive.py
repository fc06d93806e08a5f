"""Example 1: generate a seeded tissue scene, film it with the virtual D405, and perceive 256 points.

Runs on any laptop: the scene is the mock cell's mass-spring tissue, the camera is the virtual D405 feeding
librealsense through ``rs.software_device``, and perception is exactly the runtime's.

    python examples/01_render_and_perceive.py [--seed N]
"""

from __future__ import annotations

import argparse

import numpy as np

from runtime.perception import Perception, PerceptionSettings
from sim_mock.cell_geometry import NOMINAL_T_TASK_CAMERA
from sim_mock.scene import generate_scene
from sim_mock.scene_params import SceneParams
from sim_mock.virtual_d405 import VirtualD405


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    scene = generate_scene(SceneParams(seed=args.seed))
    print(f"scene seed {args.seed}: true attachment (task frame) {np.round(scene.attachment_task, 4)} m")
    with VirtualD405(scene, T_task_camera=NOMINAL_T_TASK_CAMERA, seed=args.seed) as camera:
        frame = camera.read()
    valid = int((frame.depth > 0).sum())
    print(
        f"depth frame {frame.depth.shape[1]}x{frame.depth.shape[0]}, {valid} valid pixels, "
        f"depth scale {frame.depth_scale} m/unit, fx {frame.intrinsics.fx:.1f} px"
    )
    cloud = Perception(PerceptionSettings(), NOMINAL_T_TASK_CAMERA).perceive(frame)
    c = cloud.counts
    print(
        f"perception: {c.valid_pixels} valid → {c.in_crop} in crop → {c.after_outliers} after outliers → "
        f"{cloud.points.shape[0]} points (task frame)"
    )
    lo, hi = cloud.points.min(axis=0), cloud.points.max(axis=0)
    print("cloud extent [m]: " + ", ".join(f"{a} [{lo[i]:+.3f}, {hi[i]:+.3f}]" for i, a in enumerate("xyz")))
    assert cloud.points.shape == (256, 3)


if __name__ == "__main__":
    main()
