"""Cost of the mock cell's world: tissue scene generation, depth rendering, virtual D405 reads, .db3 playback.

Figures are wall time (p50 / p90 / max) on this shared 2-core machine: noisy; compare runs, not digits.

Run: .venv/bin/python benchmarks/sim_scene_cost.py [--scenes 100] [--frames 20]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from hardware.realsense import RealSenseCamera, RecordingEndedError
from sim_mock.cell_geometry import NOMINAL_INTRINSICS, NOMINAL_T_TASK_CAMERA
from sim_mock.scene import generate_scene
from sim_mock.scene_params import SceneParams
from sim_mock.virtual_d405 import DepthRenderer, VirtualD405


def stats(name: str, seconds: list[float], extra: str = "") -> None:
    ms = np.asarray(seconds) * 1e3
    p50, p90 = np.percentile(ms, [50, 90])
    print(f"{name:<44} p50 {p50:7.1f} ms  p90 {p90:7.1f} ms  max {ms.max():7.1f} ms  (n={len(ms)}) {extra}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenes", type=int, default=100)
    ap.add_argument("--frames", type=int, default=20)
    args = ap.parse_args()
    for name in ("scenes", "frames"):
        if getattr(args, name) < 1:
            ap.error(f"--{name} must be >= 1 (got {getattr(args, name)})")

    generate_scene(SceneParams(seed=0))  # warm the topology cache and imports
    t_scene, iters = [], []
    for seed in range(args.scenes):
        t0 = time.perf_counter()
        s = generate_scene(SceneParams(seed=seed))
        t_scene.append(time.perf_counter() - t0)
        iters.append(s.solver_iterations)
    stats("generate_scene (17x17 nodes, Newton)", t_scene, f"iterations {min(iters)}-{max(iters)}")

    scene = generate_scene(SceneParams(seed=1))
    t_build, t_cast, t_render = [], [], []
    rng = np.random.default_rng(0)
    for _ in range(args.frames):
        t0 = time.perf_counter()
        r = DepthRenderer(scene, NOMINAL_T_TASK_CAMERA, NOMINAL_INTRINSICS)
        t1 = time.perf_counter()
        r.planar_depth()
        t2 = time.perf_counter()
        r.render(0.0005, rng)
        t3 = time.perf_counter()
        t_build.append(t1 - t0)
        t_cast.append(t2 - t1)
        t_render.append(t3 - t2)
    stats("DepthRenderer build (mesh, BVH, 848x480 rays)", t_build)
    stats("ray cast only", t_cast)
    stats("render (cast + noise + quantise)", t_render)

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.db3"
        with VirtualD405(scene, record_to=path) as cam:
            cam.read()
            t_read = []
            for _ in range(args.frames):
                t0 = time.perf_counter()
                cam.read()
                t_read.append(time.perf_counter() - t0)
        stats("VirtualD405.read (render+inject+spatial, rec)", t_read)
        with VirtualD405(scene) as cam:
            cam.read()
            t_read = []
            for seed in range(args.frames):
                cam.set_scene(generate_scene(SceneParams(seed=seed)))
                t0 = time.perf_counter()
                cam.read()
                t_read.append(time.perf_counter() - t0)
        stats("VirtualD405.read, new scene each frame", t_read)
        t_play = []
        with RealSenseCamera(recording=path) as pb:
            while True:
                t0 = time.perf_counter()
                try:
                    pb.read(timeout_s=2.0)
                except RecordingEndedError:
                    break
                t_play.append(time.perf_counter() - t0)
        stats("RealSenseCamera playback read (spatial)", t_play)


if __name__ == "__main__":
    main()
