"""Example 5: e-stop a running motion from a second node, as ``cautery estop`` does from another terminal.

Opens the sim cell (as example 2), starts a move on a thread and, once the tip is moving, sends the e-stop
through a zenoh client session of its own and waits for the runtime's acknowledgement. The motion ends with
status ``estop``: cautery off (it was never on here), a jerk-limited stop, then hold.

    python examples/05_estop_a_motion.py [--endpoint tcp/127.0.0.1:7447] [--cell FILE]

``--cell`` names a sim cell file (default: the built-in one; a real cell is refused: the motion is not
confirmed); ``--endpoint`` replaces its ``zenoh.connect``.
"""

from __future__ import annotations

import argparse
import threading
import time

import numpy as np

from runtime.cell import open_cell, wait_commandable
from runtime.cell_config import CellKind, load_cell_config
from runtime.estop_sender import send_estop
from runtime.executor.executor import ExecutionResult, Executor, Frame
from runtime.zenoh_endpoints import client_endpoints


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--endpoint", default=None, help="where the mock KUKA listens (default: the cell's)")
    ap.add_argument("--cell", default="sim", help="a sim cell file (default: the built-in sim cell)")
    args = ap.parse_args()
    cfg = load_cell_config(args.cell)
    if cfg.kind is not CellKind.SIM:  # an example moves the arm unconfirmed: the mock's only (`cautery move` asks)
        raise SystemExit(f"{args.cell}: cell {cfg.name!r} is a {cfg.kind.value} cell; the examples run sim cells")
    if args.endpoint is not None:
        cfg = cfg.with_overrides(zenoh={"connect": [args.endpoint]})
    with open_cell(cfg) as cell:
        wait_commandable(cell.arm)

        def joints() -> np.ndarray:
            state = cell.arm.latest_state()
            assert state is not None  # wait_commandable saw one
            return state.q

        q0 = joints()
        start = cell.frames.base_to_task(cell.kinematics.tcp_position(q0))
        # a long move (up to 12 cm, task frame) from wherever the tip is, kept inside the workspace box (2 cm in)
        lo = np.array(cfg.safety.workspace_min) + 0.02
        hi = np.array(cfg.safety.workspace_max) - 0.02
        step = np.array([0.08, 0.06, 0.06])
        target = np.clip(np.where(start + step <= hi, start + step, start - step), lo, hi)
        results: list[ExecutionResult] = []
        with Executor.from_cell(cell) as ex:
            mover = threading.Thread(target=lambda: results.append(ex.move_to(target, Frame.TASK)))
            mover.start()
            while np.abs(joints() - q0).max() < 0.01:  # wait until the arm is moving
                if not mover.is_alive():  # the move ended without moving: refused (a target outside the box?)
                    why = f"{results[0].status.value}: {results[0].message}" if results else "it raised (above)"
                    raise SystemExit(f"the move did not start: {why}")
                time.sleep(0.01)
            # the second node: a client session of its own to the cell's endpoint (and its TLS files), as
            # `cautery estop` opens
            report = send_estop(client_endpoints(cfg.zenoh), cfg.robot.namespace, "example 5")
            mover.join(30.0)
        print(f"e-stop acknowledged by {len(report.acknowledged)} runtime(s) in {report.waited_s:.3f} s:")
        for ack in report.acknowledged:
            print(f"  {ack}")
        res = results[0]
        print(f"motion status {res.status.value}: {res.message}")
        assert report.delivered and res.status.value == "estop", (report, res.status)


if __name__ == "__main__":
    main()
