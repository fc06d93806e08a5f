"""Cost of one SetpointSupervisor.check() on the Med 7 (one FK + Jacobian + every limit check).

Prints µs per check (p50, p99, p99.9, max) for a smooth motion in RUNNING — with the fused fast path (the
default) and with the reference path only (``fast_path=False``, the pure checks of ``safety.checks``), the
same setpoints, interleaved so that both see the same machine load — and for a jerk-limited stop in
STOPPING, plus the cost of planning that stop with ruckig. The executor's whole budget at 1 kHz is ≈ 0.3 ms.
Says whether the compiled kernel ``safety._check_kernel`` runs the fast path and the tool kinematics (else
the Python fallback, ``FusedRunningCheck`` and Pinocchio's bindings, is what is timed).
Timed with ``time.perf_counter`` (wall) and ``time.thread_time`` (CPU of this thread).

    .venv/bin/python benchmarks/safety_check_cost.py [--n 20000] [--dt 0.001]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from hardware.robot_description import urdf
from safety import (
    COMMANDING_ACTIVE,
    CONNECTION_GOOD,
    ArmSnapshot,
    SafetyLimits,
    SetpointSupervisor,
    Violation,
    ViolationKind,
    WorkspaceBox,
    joint_limits_from_urdf,
    plan_joint_stop,
)

HOME = np.array([0.0, 0.7034, 0.0, -1.7907, 0.0, 0.6475, 0.0])


def _stats(name: str, us: np.ndarray) -> None:
    p50, p99, p999 = np.percentile(us, [50, 99, 99.9])
    print(
        f"{name:<34} n={us.size:>6}  p50 {p50:7.1f} µs  p99 {p99:7.1f} µs  p99.9 {p999:7.1f} µs  "
        f"max {us.max():8.1f} µs"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="setpoints in RUNNING")
    ap.add_argument("--dt", type=float, default=0.001, help="setpoint period [s]")
    args = ap.parse_args()
    if args.n < 1:
        ap.error(f"--n must be >= 1 (got {args.n})")
    T = np.eye(4)
    T[2, 3] = 0.15
    text = urdf("med7", T)
    jl = joint_limits_from_urdf(text, margin=math.radians(5), velocity_scale=0.5, a_max=5.0, max_step=0.005)
    box = WorkspaceBox.from_corners([-1.0, -1.0, -0.5], [1.0, 1.0, 1.5])
    lim = SafetyLimits(jl, box, 0.1, 0.02, 0.05, 0.02, 0.01)
    sup = SetpointSupervisor(text, lim, dt=args.dt)
    ref = SetpointSupervisor(text, lim, dt=args.dt, fast_path=False)
    d = np.array([1.0, 0.5, 0.0, 0.3, 0.0, 0.2, 0.1])
    dt = args.dt
    now = 100.0
    meas = HOME.copy()
    qs = [HOME + 0.02 * (1 - math.cos(2 * math.pi * 0.27 * (k + 1) * dt)) * d for k in range(args.n)]
    us = np.empty(args.n)
    us_cpu = np.empty(args.n)
    us_ref = np.empty(args.n)
    us_ref_cpu = np.empty(args.n)
    clock = time.perf_counter
    cpu = time.thread_time
    for k, q in enumerate(qs):
        arm = ArmSnapshot(meas, COMMANDING_ACTIVE, now - 0.0005, connection_quality=CONNECTION_GOOD)
        c0 = cpu()
        t0 = clock()
        v = sup.check(q, now, arm)
        t1 = clock()
        c1 = cpu()
        vr = ref.check(q, now, arm)
        t2 = clock()
        c2 = cpu()
        us[k], us_ref[k] = (t1 - t0) * 1e6, (t2 - t1) * 1e6
        us_cpu[k], us_ref_cpu[k] = (c1 - c0) * 1e6, (c2 - c1) * 1e6
        if not (v.ok and vr.ok):
            raise SystemExit(f"setpoint {k} rejected: {v.violations} / {vr.violations}")
        meas = q
        now += dt
    kernel = "safety._check_kernel (compiled)" if sup._kin.native else "Python fallback (kernel not built?)"
    print(f"fast path and tool kinematics: {kernel}")
    _stats("check() RUNNING, fast path", us)
    _stats("check() RUNNING, fast path (CPU)", us_cpu)
    _stats("check() RUNNING, reference path", us_ref)
    _stats("check() RUNNING, reference (CPU)", us_ref_cpu)
    print(f"  (fast path accepted {sup.fast_accepts} of {sup.accepted_count}; the first seeds the history)")

    sup.trip(Violation(ViolationKind.DEADLINE, 1.0, 0.0, None, "benchmark"), now)
    s = sup.stop_start()
    assert s is not None
    t0 = clock()
    stop = plan_joint_stop(s.q, s.qd, s.qdd, jl, dt)
    plan_us = (clock() - t0) * 1e6
    us_stop = np.empty(len(stop.positions))
    for k, q in enumerate(stop.positions):
        now += dt
        arm = ArmSnapshot(meas, COMMANDING_ACTIVE, now - 0.0005, connection_quality=CONNECTION_GOOD)
        t0 = clock()
        v = sup.check(q, now, arm)
        us_stop[k] = (clock() - t0) * 1e6
        if not v.ok:
            raise SystemExit(f"stop row {k} rejected: {v.violations}")
        meas = q
    _stats("check() STOPPING", us_stop)
    print(
        f"plan_joint_stop (ruckig, {len(stop.positions)} rows of {dt * 1e3:g} ms): {plan_us:.0f} µs "
        f"= {plan_us / len(stop.positions):.1f} µs/row"
    )
    print("(2-core machine shared with other jobs: the tails are noisy)")


if __name__ == "__main__":
    main()
