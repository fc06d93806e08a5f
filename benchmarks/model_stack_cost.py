"""Cost of the ONNX stack calls the planner makes, on a random-weight stack (numbers, never asserted).

One planning pass of the paper: encode 1 cloud, decode it (OOD gate), 30 policy calls on N=200 positions, one
reward call on 200 × 31 = 6200 positions. Prints p50/p99 [ms] per call for 1 and 2 intra-op threads.
Needs torch (to export the random stack). Run: ``.venv/bin/python benchmarks/model_stack_cost.py
[--scale 1.0]`` (``--scale`` multiplies every call's repeat count, e.g. 0.05 for a smoke run).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from models.defaults import paper_stack_spec
from models.export import StackNetworks, export_stack
from models.stack import ModelStack, load_stack


def _time(fn: Callable[[], object], repeats: int) -> tuple[float, float]:
    fn()  # warm-up
    t = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        t.append(time.perf_counter() - t0)
    ms = np.asarray(t) * 1e3
    return float(np.percentile(ms, 50)), float(np.percentile(ms, 99))


def _report(stack: ModelStack, pts: np.ndarray, eef200: np.ndarray, eef6200: np.ndarray, scale: float) -> None:
    z = stack.encode(pts)

    def planning_pass() -> None:
        stack.encode(pts)
        stack.decode(z)
        for _ in range(30):
            stack.policy(z, eef200)
        stack.reward(z, eef6200)

    calls: dict[str, tuple[Callable[[], object], int]] = {
        "encode B=1": (lambda: stack.encode(pts), 200),
        "decode B=1": (lambda: stack.decode(z), 200),
        "policy N=200": (lambda: stack.policy(z, eef200), 300),
        "reward N=6200": (lambda: stack.reward(z, eef6200), 100),
        "planning pass (encode, decode, 30 x policy, reward)": (planning_pass, 30),
    }
    for name, (fn, n) in calls.items():
        p50, p99 = _time(fn, max(1, round(n * scale)))
        print(f"  {name:52s} p50 {p50:8.3f} ms   p99 {p99:8.3f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--scale", type=float, default=1.0, help="fraction of each call's repeat count (at least 1 repeat each)"
    )
    args = ap.parse_args()
    if not args.scale > 0.0:
        ap.error(f"--scale must be > 0 (got {args.scale})")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp) / "stack"
        export_stack(StackNetworks.random(0), paper_stack_spec(data="random weights", tool="benchmark"), d)
        rng = np.random.default_rng(0)
        pts = (rng.random((1, 256, 3)) * 0.1).astype(np.float32)
        eef200 = (rng.random((200, 3)) * 0.1).astype(np.float32)
        eef6200 = (rng.random((6200, 3)) * 0.1).astype(np.float32)
        for threads in (1, 2):
            print(f"intra_op_threads={threads}")
            _report(load_stack(d, intra_op_threads=threads), pts, eef200, eef6200, args.scale)


if __name__ == "__main__":
    main()
