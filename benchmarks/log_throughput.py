"""Cost of the trial log on the caller's side, and what the writer thread sustains.

Prints:
1. µs per ``TrialLogWriter.log()`` call on the caller's side (p50, p99, p99.9, max) for a burst of prebuilt
   JointState messages, and for "build + log" (the builder runs in the caller's thread);
2. sustained throughput of the writer thread (CDR MB/s in, messages/s, compressed file size) for small
   (JointState), medium (Rollouts 200 × 31) and large (848 × 480 depth image) messages;
3. a 200 Hz paced loop that logs a trial-like mix every cycle (joint state, command, raw LBR state bytes, tf)
   plus a depth frame and a plan once a second: lateness of the cycles with and without logging (the
   writer thread shares the GIL with the loop) and the log() cost inside the loop.

Timings on the shared 2-core machine are noisy (check ``uptime``: with other work running, even the loop
without logging is late by milliseconds).

    .venv/bin/python benchmarks/log_throughput.py [--n 20000] [--seconds 3]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from hardware.camera import CameraIntrinsics, DepthFrame
from hardware.ros_messages import MsgType, encode, new
from runtime.trial_log import LogTopic, TrialLogWriter
from runtime.trial_log import builders as b


def _stats(name: str, us: np.ndarray) -> None:
    p50, p99, p999 = np.percentile(us, [50, 99, 99.9])
    tail = f"p99 {p99:7.2f}  p99.9 {p999:8.2f}  max {us.max():8.0f} µs"
    print(f"  {name:<34} n={us.size:>6}  p50 {p50:7.2f}  {tail}")


def _drain(w: TrialLogWriter) -> None:
    while w.stats().queued:
        time.sleep(0.01)


def _frame() -> DepthFrame:
    intr = CameraIntrinsics(848, 480, 426.6, 426.6, 434.6, 240.0, "brown_conrady")
    depth = np.random.default_rng(0).integers(2000, 4000, (480, 848), dtype=np.uint16)
    return DepthFrame(depth, 1e-4, intr, time.time())


def _rollouts_msg(t: float) -> Any:
    rng = np.random.default_rng(1)
    R = rng.uniform(-0.1, 0.1, (200, 31, 3)).astype(np.float32)
    return b.rollouts_msg(
        t, "bench", 1, R, rng.normal(size=200), 0, 10, np.zeros(30), np.zeros(30), "planned",
        step_rewards=rng.normal(size=(200, 31)).astype(np.float32),
    )  # fmt: skip


def caller_cost(d: Path, n: int) -> None:
    print("1. caller side of log() [µs]")
    msgs = [b.joint_state_msg(1.0 + i * 0.005, np.full(7, i * 1e-4)) for i in range(n)]
    with TrialLogWriter(d / "caller.mcap") as w:
        us = np.empty(n)
        for i, m in enumerate(msgs):
            t0 = time.perf_counter_ns()
            w.log(LogTopic.JOINT_STATES, m)
            us[i] = (time.perf_counter_ns() - t0) * 1e-3
        _stats("log(prebuilt JointState)", us)
        _drain(w)
        q = np.zeros(7)
        for i in range(n):
            t0 = time.perf_counter_ns()
            w.log(LogTopic.JOINT_STATES, b.joint_state_msg(2.0 + i * 0.005, q))
            us[i] = (time.perf_counter_ns() - t0) * 1e-3
        _stats("joint_state_msg() + log()", us)
        _drain(w)
        raw = encode(MsgType.LBR_JOINT_POSITION_COMMAND, b.joint_command_msg(q))
        for i in range(n):
            t0 = time.perf_counter_ns()
            w.log(LogTopic.JOINT_COMMAND, raw)
            us[i] = (time.perf_counter_ns() - t0) * 1e-3
        _stats("log(raw CDR bytes)", us)
        report = w.close("bench")
    print(f"  dropped {report.stats.total_dropped}, queue high water {report.stats.queue_high_water}")


def throughput(d: Path, seconds: float) -> None:
    print("2. sustained writer throughput (CDR in; file compressed with zstd)")
    cases = [
        ("JointState", LogTopic.JOINT_STATES, b.joint_state_msg(1.0, np.zeros(7), np.zeros(7), np.zeros(7))),
        ("Rollouts 200x31", LogTopic.ROLLOUTS, _rollouts_msg(1.0)),
        ("Image 848x480 16UC1", LogTopic.DEPTH_IMAGE, b.depth_image_msg(_frame())),
    ]
    for name, topic, msg in cases:
        size = len(encode(msg.__msgtype__, msg))
        path = d / f"tp_{topic.value.strip('/').replace('/', '_')}.mcap"
        w = TrialLogWriter(path)
        t0 = time.perf_counter()
        sent = 0
        while time.perf_counter() - t0 < seconds:
            if w.stats().queued < 64:  # keep the writer busy without flooding the queue
                w.log(topic, msg)
                sent += 1
            else:
                time.sleep(0.0005)
        report = w.close("bench")
        dt = time.perf_counter() - t0
        mb = sent * size / 1e6
        print(
            f"  {name:<22} {size:>8} B/msg  {sent / dt:9.0f} msg/s  {mb / dt:7.1f} MB/s in  "
            f"file {report.size_bytes / 1e6:6.2f} MB for {mb:7.1f} MB  (dropped {report.stats.total_dropped})"
        )


def paced_loop(d: Path, seconds: float, log: bool) -> None:
    period = 0.005
    frame = _frame()
    lbr_raw = encode(MsgType.LBR_STATE, new(MsgType.LBR_STATE, sample_time=0.005))
    q = np.zeros(7)
    T = np.eye(4)
    w = TrialLogWriter(d / f"loop_{int(log)}.mcap") if log else None
    late, cost = [], []
    n = int(seconds / period)
    next_t = time.perf_counter() + period
    for i in range(n):
        while time.perf_counter() < next_t:
            pass  # busy-wait: the lateness measured is the loop's, not the sleep's
        late.append((time.perf_counter() - next_t) * 1e6)
        next_t += period
        now = time.time()
        msgs = [
            (LogTopic.JOINT_STATES, b.joint_state_msg(now, q, q, q)),
            (LogTopic.JOINT_COMMAND, b.joint_command_msg(q)),
            (LogTopic.LBR_STATE, lbr_raw),
            (LogTopic.TF, b.transforms_msg(now, [("base", "flange", T)])),
        ]
        if i % 200 == 100:
            msgs += [
                (LogTopic.DEPTH_IMAGE, b.depth_image_msg(frame)),
                (LogTopic.ROLLOUTS, _rollouts_msg(now)),
            ]
        if w is not None:
            for topic, m in msgs:
                t0 = time.perf_counter_ns()
                w.log(topic, m)
                cost.append((time.perf_counter_ns() - t0) * 1e-3)
    if w is not None:
        report = w.close("bench")
        _stats("200 Hz loop: log() cost", np.array(cost))
        print(f"  written {report.stats.total_written}, dropped {report.stats.total_dropped}")
    _stats(f"200 Hz loop lateness, logging={log}", np.array(late))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="log() calls per caller-cost case")
    ap.add_argument("--seconds", type=float, default=3.0, help="duration of each throughput / loop case [s]")
    args = ap.parse_args()
    if args.n < 1:
        ap.error(f"--n must be >= 1 (got {args.n})")
    if not args.seconds >= 0.05:
        ap.error(f"--seconds must be >= 0.05 s (ten 200 Hz periods; got {args.seconds})")
    with tempfile.TemporaryDirectory(prefix="log_bench_") as tmp:
        d = Path(tmp)
        caller_cost(d, args.n)
        throughput(d, args.seconds)
        print("3. a 200 Hz control-like loop [µs]")
        paced_loop(d, args.seconds, log=False)
        paced_loop(d, args.seconds, log=True)


if __name__ == "__main__":
    main()
