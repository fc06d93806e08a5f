"""Per-cycle compute cost of the executor: ``reference.step()`` + ``controller.step()`` (Python), and
``reference.step()`` + the compiled kernel's step (``runtime.executor.rate_kernel``: the controller and the
acceleration governor in one call), which is what the streaming loop runs.

Printed beside the bare calls they are built on, measured interleaved in the same run (same machine load):
  * bare Ruckig: one 3-DoF ``update`` + ``pass_to_input`` on its own online motion;
  * bare Pinocchio: ``computeJointJacobians`` + ``updateFramePlacements`` + ``getFrameJacobian`` + the 6×6
    damped-least-squares solve ``Jᵀ (J Jᵀ + λ² I)⁻¹ ξ`` (LAPACK ``dposv``, as the controller does; numpy's
    ``linalg.solve`` alone costs ~5 µs on a 6×6).
The ratio is executor / (bare Ruckig + bare Pinocchio). Targets (issue 5): p99.9 ≤ 0.3 ms, ratio ≤ 2.

The motion: the sim cell (Med 7, tool 0.15 m), tip through seeded random waypoint sets in the task box,
a new set started from the current tip whenever the previous one finishes (so trajectory recalculations at
target switches are included). The garbage collector is disabled while timing (as the streaming loop will).

Usage: ``.venv/bin/python benchmarks/executor_cycle_cost.py [--cycles 60000] [--rate 1000]``
"""

from __future__ import annotations

import argparse
import gc
import time

import numpy as np
import ruckig
from bare_calls import BarePinocchio  # benchmarks/ (the script's own directory)

from hardware.kinematics import RobotKinematics
from runtime.cell_config import load_cell_config
from runtime.executor import CartesianReference, ReferenceLimits, ResolvedRateController
from runtime.executor.acceleration_governor import JointAccelerationGovernor
from runtime.executor.rate_kernel import native_rate_step

BOX_LO = np.array([-0.1, -0.45, 0.03])
BOX_HI = np.array([0.1, -0.35, 0.1])


def _t_base_task() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    T[0, 3] = 0.2
    return T


def _stats(name: str, ns: np.ndarray) -> tuple[float, float]:
    us = ns / 1e3
    p50, p99, p999, mx = np.percentile(us, [50, 99, 99.9, 100])
    print(f"  {name:<34} p50 {p50:7.1f} µs   p99 {p99:7.1f} µs   p99.9 {p999:7.1f} µs   max {mx:8.1f} µs")
    return float(p50), float(p999)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycles", type=int, default=60000)
    ap.add_argument("--rate", type=float, default=1000.0, help="control rate [Hz] (sets dt)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.cycles < 1:
        ap.error(f"--cycles must be >= 1 (got {args.cycles})")
    if not args.rate > 0.0:
        ap.error(f"--rate must be > 0 Hz (got {args.rate})")

    cell = load_cell_config("sim")
    dt = 1.0 / args.rate
    T_tool = np.eye(4)
    T_tool[:3, 3] = cell.robot.tool.tcp_xyz
    kin = RobotKinematics(cell.robot.model, T_tool)
    T_bt = _t_base_task()
    limits = ReferenceLimits.from_control(cell.control)
    rng = np.random.default_rng(args.seed)

    q = np.array(cell.robot.home_joints)
    R0 = kin.tcp_pose(q)[:3, :3]
    ctl = ResolvedRateController(kin, dt)
    governor = JointAccelerationGovernor(0.4 * cell.safety.joint_acceleration, dt)  # the Executor's default
    native, why = native_rate_step(ctl, governor)
    if native is None:
        raise SystemExit(f"the compiled rate kernel is not usable: {why}")
    R0c = np.ascontiguousarray(R0)
    q_n = q.copy()

    def new_reference(start: np.ndarray) -> CartesianReference:
        wp = rng.uniform(BOX_LO, BOX_HI, size=(int(rng.integers(2, 6)), 3))
        return CartesianReference(start, wp, T_bt, limits, dt)

    ref = new_reference(kin.tcp_position(q))
    ref_n = new_reference(kin.tcp_position(q))

    # bare Ruckig: its own online motion between random points, same limits as the executor's
    otg = ruckig.Ruckig(3, dt)
    inp, out = ruckig.InputParameter(3), ruckig.OutputParameter(3)
    inp.current_position = kin.tcp_position(q).tolist()
    inp.max_velocity = [limits.tool_speed / 3**0.5] * 3
    inp.max_acceleration = [limits.tool_acceleration / 3**0.5] * 3
    inp.max_jerk = [limits.tool_jerk / 3**0.5] * 3
    inp.target_position = (T_bt[:3, :3] @ rng.uniform(BOX_LO, BOX_HI) + T_bt[:3, 3]).tolist()

    # bare Pinocchio (the same calls executor_loop.py times)
    dls = BarePinocchio(kin.model, kin.tcp_id, damping=1e-8)

    n = args.cycles
    t_exec = np.empty(n, dtype=np.int64)
    t_ruck = np.empty(n, dtype=np.int64)
    t_pin = np.empty(n, dtype=np.int64)
    t_nat = np.empty(n, dtype=np.int64)
    restarts = 0
    clock = time.perf_counter_ns
    gc.collect()
    gc.disable()
    try:
        for k in range(n):
            t0 = clock()
            sp = ref.step()
            cmd = ctl.step(q, sp.p, sp.v, R0)
            t1 = clock()
            q = cmd.q_next
            if sp.finished:
                ref = new_reference(sp.p)
                restarts += 1

            t2 = clock()
            res = otg.update(inp, out)
            out.pass_to_input(inp)
            t3 = clock()
            if res == ruckig.Result.Finished:
                inp.target_position = (T_bt[:3, :3] @ rng.uniform(BOX_LO, BOX_HI) + T_bt[:3, 3]).tolist()

            t4 = clock()
            dls(q)
            t5 = clock()

            t6 = clock()
            sp_n = ref_n.step()
            q_n, _ = native.step(q_n, sp_n.p, sp_n.v, R0c)
            t7 = clock()
            if sp_n.finished:
                ref_n = new_reference(sp_n.p)

            t_exec[k], t_ruck[k], t_pin[k], t_nat[k] = t1 - t0, t3 - t2, t5 - t4, t7 - t6
    finally:
        gc.enable()

    print(f"executor cycle cost: {n} cycles at dt = {dt * 1e3:.3f} ms ({restarts} new motions), GC off")
    e50, e999 = _stats("reference.step + controller.step", t_exec)
    n50, n999 = _stats("reference.step + kernel step", t_nat)
    r50, r999 = _stats("bare ruckig update (3 DoF)", t_ruck)
    p50, p999 = _stats("bare pinocchio FK+J+6x6 DLS", t_pin)
    print(f"  ratio executor / bare: p50 {e50 / (r50 + p50):.2f}x   p99.9 {e999 / (r999 + p999):.2f}x")
    print(f"  ratio with the kernel / bare: p50 {n50 / (r50 + p50):.2f}x   p99.9 {n999 / (r999 + p999):.2f}x")
    print(f"  target p99.9 <= 300 µs: {'met' if e999 <= 300.0 else 'NOT met'} (noisy shared machine)")


if __name__ == "__main__":
    main()
