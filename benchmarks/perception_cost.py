"""Cost of perception per 848×480 depth frame (p50 / p99) and of farthest-point sampling alone.

The frame is rendered analytically: the mock cell's table (z = 0.025), a 20 × 20 cm tissue (top z = 0.030,
its far half tilted up to z ≈ 0.09) and a spherical bump, seen by a D405-like camera ~0.33 m away, with
depth-dependent Gaussian noise quantised to 1e-4 m. Figures are wall time on this (shared, noisy) machine.

Run: .venv/bin/python benchmarks/perception_cost.py [--frames 200]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import numpy.typing as npt

from hardware.camera import CameraIntrinsics, DepthFrame
from runtime.perception import (
    Perception,
    PerceptionSettings,
    StatisticalOutlierFilter,
    farthest_point_sampling,
)

INTRINSICS = CameraIntrinsics(width=848, height=480, fx=426.6, fy=426.6, ppx=434.6, ppy=242.0)
DEPTH_SCALE = 1e-4


def look_at(eye: npt.ArrayLike, target: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """T_task_camera (4, 4) of an optical frame (z forward, x right, y down) at ``eye``, facing ``target``."""
    eye = np.asarray(eye, dtype=np.float64)
    f = np.asarray(target, dtype=np.float64) - eye
    f /= np.linalg.norm(f)
    x = np.cross(f, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(f, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, f, eye
    return T


def render(T: npt.NDArray[np.float64], noise_std: float, rng: np.random.Generator) -> DepthFrame:
    """Planar depth of table + tissue (flat near half, tilted far half) + a spherical bump [1e-4 m units]."""
    w, h = INTRINSICS.width, INTRINSICS.height
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    rc = np.stack([(u - INTRINSICS.ppx) / INTRINSICS.fx, (v - INTRINSICS.ppy) / INTRINSICS.fy, np.ones_like(u)])
    d = np.einsum("ij,jhw->ihw", T[:3, :3], rc)  # task-frame ray per unit planar depth
    c = T[:3, 3]
    best = np.full((h, w), np.inf)

    def plane(n: npt.NDArray[np.float64], off: float, inside) -> None:  # n·p = off
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (off - n @ c) / np.einsum("i,ihw->hw", n, d)
        p = c[:, None, None] + s * d
        ok = (s > 0) & inside(p) & (s < best)
        best[ok] = s[ok]

    plane(np.array([0.0, 0.0, 1.0]), 0.025, lambda p: (abs(p[0]) < 0.3) & (abs(p[1] + 0.45) < 0.3))
    plane(np.array([0.0, 0.0, 1.0]), 0.030, lambda p: (abs(p[0]) <= 0.1) & (p[1] >= -0.45) & (p[1] <= -0.35))
    slope = 0.6  # z = 0.030 + slope * (−0.45 − y) on the far half
    n = np.array([0.0, slope, 1.0])
    plane(n, 0.030 - slope * 0.45, lambda p: (abs(p[0]) <= 0.1) & (p[1] < -0.45) & (p[1] >= -0.55))
    # spherical bump on the flat half
    centre, radius = np.array([0.03, -0.40, 0.030 - 0.02]), 0.03
    oc = c - centre
    b = np.einsum("ihw,i->hw", d, oc)
    a = np.einsum("ihw,ihw->hw", d, d)
    disc = b * b - a * (oc @ oc - radius * radius)
    with np.errstate(invalid="ignore"):
        s = (-b - np.sqrt(disc)) / a
    ok = (disc > 0) & (s > 0) & (s < best) & ((c[2] + s * d[2]) > 0.030)
    best[ok] = s[ok]
    finite = np.isfinite(best)
    best = np.where(finite, best, 0.0)
    z = best + noise_std * (best / 0.3) ** 2 * rng.standard_normal(best.shape)
    z[~finite | (z < 0.07) | (z > 0.5)] = 0.0
    raw = np.round(z / DEPTH_SCALE).astype(np.uint16)
    return DepthFrame(depth=raw, depth_scale=DEPTH_SCALE, intrinsics=INTRINSICS, timestamp=0.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    args = ap.parse_args()
    if args.frames < 1:
        ap.error(f"--frames must be >= 1 (got {args.frames})")
    rng = np.random.default_rng(0)
    T = look_at([0.0, -0.20, 0.25], [0.0, -0.45, 0.03])
    frames = [render(T, 0.0005, rng) for _ in range(8)]
    print(f"frame 848x480, camera {np.linalg.norm(T[:3, 3] - [0, -0.45, 0.03]):.3f} m from the tissue centre")
    for label, settings in (
        ("default (voxel 2 mm, grid outliers 4 mm / 6)", PerceptionSettings()),
        ("statistical outliers k=16 r=2.5", PerceptionSettings(outliers=StatisticalOutlierFilter())),
        ("voxel 3 mm", PerceptionSettings(voxel_size=0.003)),
        ("no voxel", PerceptionSettings(voxel_size=None)),
    ):
        perc = Perception(settings, T)
        t0 = time.perf_counter()
        perc.perceive(frames[0])
        first = time.perf_counter() - t0
        totals, stages = [], []
        for i in range(args.frames):
            t0 = time.perf_counter()
            cloud = perc.perceive(frames[i % len(frames)])
            totals.append(time.perf_counter() - t0)
            stages.append(cloud.timings)
        ms = np.asarray(totals) * 1e3
        c = cloud.counts
        print(f"\n{label}: first call (builds the footprint) {first * 1e3:.1f} ms")
        print(
            f"  per frame: p50 {np.percentile(ms, 50):.2f} ms  p99 {np.percentile(ms, 99):.2f} ms  (n = {args.frames})"
        )
        for name in ("deproject", "crop", "voxel", "outliers", "sampling"):
            st = np.asarray([getattr(s, name) for s in stages]) * 1e3
            print(f"  {name:10s} p50 {np.percentile(st, 50):6.2f} ms")
        print(
            f"  counts: valid {c.valid_pixels}, in crop {c.in_crop}, voxel {c.after_voxel}, "
            f"outliers {c.after_outliers}, sampled {c.sampled}"
        )
    one_shot = []
    for i in range(min(args.frames, 50)):
        t0 = time.perf_counter()
        Perception(PerceptionSettings(), T, cache_footprint=False).perceive(frames[i % len(frames)])
        one_shot.append(time.perf_counter() - t0)
    ms = np.asarray(one_shot) * 1e3
    print(
        f"\ndefault settings, new transform every frame (cache_footprint=False, e.g. perturbed training scenes):"
        f" p50 {np.percentile(ms, 50):.2f} ms  p99 {np.percentile(ms, 99):.2f} ms"
    )
    print("\nfarthest-point sampling alone (uniform random cloud, 20 cm x 20 cm x 5 cm):")
    for n_in in (5000, 20000):
        pts = (rng.random((n_in, 3)) * [0.2, 0.2, 0.05]).astype(np.float32)
        farthest_point_sampling(pts, 256)
        ts = []
        for _ in range(50):
            t0 = time.perf_counter()
            farthest_point_sampling(pts, 256)
            ts.append(time.perf_counter() - t0)
        ms = np.asarray(ts) * 1e3
        print(f"  {n_in:6d} -> 256: p50 {np.percentile(ms, 50):.2f} ms  p99 {np.percentile(ms, 99):.2f} ms")


if __name__ == "__main__":
    main()
