"""Example 2: open the sim cell (spawns the mock KUKA process) and move the tool tip over real zenoh.

Every setpoint goes through the safety supervisor; the motion is dry-run first. The cautery stays off.

    python examples/02_move_mock_arm.py [--endpoint tcp/127.0.0.1:7447] [--cell FILE]

``--cell`` names a sim cell file (default: the built-in one; a real cell is refused: the motion is not
confirmed); ``--endpoint`` replaces its ``zenoh.connect``.
"""

from __future__ import annotations

import argparse

import numpy as np

from runtime.cell import open_cell, wait_commandable
from runtime.cell_config import CellKind, load_cell_config
from runtime.executor.executor import Executor, Frame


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
        q0 = cell.arm.latest_state().q
        start = cell.frames.base_to_task(cell.kinematics.tcp_position(q0))
        target = start + np.array([0.02, -0.03, 0.01])  # 2 cm right, 3 cm further, 1 cm up (task frame)
        print(f"tip at {np.round(start, 4)} m (task frame); moving to {np.round(target, 4)} m")
        with Executor.from_cell(cell) as ex:
            res = ex.move_to(target, Frame.TASK)
        print(
            f"status {res.status.value}: final error {res.final_tip_error * 1000:.3f} mm, "
            f"{res.setpoints_sent} setpoints, {len(res.events)} safety events"
        )
        assert res.ok, res.message


if __name__ == "__main__":
    main()
