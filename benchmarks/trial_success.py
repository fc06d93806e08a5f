"""Mock-cell trial success over seeded scenes, and replay of every log (issue 6).

Runs ``N`` whole trials (default 50) in the sim cell against one mock KUKA process over real zenoh, with the
shipped model stack, each with its own scene seed; a trial succeeds when the mock electrosurgical unit
registered the cut and no safety event occurred. Every trial's MCAP log is then replayed and must reproduce
its logged decision bit for bit. Prints one line per trial, the failures with their reasons, and the totals.

    python benchmarks/trial_success.py [--trials 50] [--first-seed 1000] [--models DIR] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--first-seed", type=int, default=1000, help="scene/planner seeds first..first+N-1")
    ap.add_argument("--models", type=Path, default=None)
    ap.add_argument("--log-dir", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()

    from runtime.cell_config import load_cell_config
    from runtime.replay import replay_log
    from runtime.trial import PreapprovedOperator, TrialOptions, TrialOutcome, TrialRunner

    log_dir = args.log_dir or Path(tempfile.mkdtemp(prefix="cautery-trials-"))
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    mock = subprocess.Popen(
        [sys.executable, "-m", "runtime.cli.main", "sim", "kuka", "--listen", endpoint],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    assert mock.stdout is not None
    for line in mock.stdout:
        if "mock-kuka ready" in line:
            break
    else:  # its stdout closed before the ready line: the mock exited (its stderr is discarded)
        raise SystemExit(f"the mock KUKA exited {mock.wait(timeout=10)} before it was ready (expected a running mock)")
    from hardware.ros_messages import MsgType, encode, header, new
    from hardware.wire_keys import ProjectTopic, WireKeys
    from hardware.zenoh_session import ZenohEndpoints, open_session
    from sim_mock.sim_wire import SimControlAction

    # Between trials the cell is reset as an operator would: the arm back at its home joints, commanding
    # re-armed (a trial ends with the arm holding and the command stream stopped: FRI leaves commanding).
    control_session = open_session(ZenohEndpoints(connect=(endpoint,)))
    control_key = WireKeys("lbr").project(ProjectTopic.SIM_CONTROL)

    def reset_cell() -> None:
        for action in (SimControlAction.HOME, SimControlAction.REARM):
            msg = new(MsgType.SIM_CONTROL, header=header(time.time()), action=action.value)
            control_session.put(control_key, encode(MsgType.SIM_CONTROL, msg))
            time.sleep(0.2)

    rows = []
    t_all = time.monotonic()
    try:
        for i in range(args.trials):
            seed = args.first_seed + i
            if i > 0:
                reset_cell()
            cfg = load_cell_config("sim").with_overrides(
                zenoh={"connect": [endpoint]}, log={"dir": log_dir, "min_free_mb": 10}, sim={"seed": seed}
            )
            t0 = time.monotonic()
            res = TrialRunner(
                cfg, TrialOptions(seed=seed, models=args.models, spawn_mock=False), PreapprovedOperator()
            ).run()
            dt = time.monotonic() - t0
            ok = res.outcome is TrialOutcome.SUCCESS and bool(res.sim.get("cut_registered")) and not res.safety_events
            rep_ok, rep_note = False, "no decision logged"
            if res.log_path is not None and res.plan:
                try:
                    rep = replay_log(res.log_path, models=args.models)
                    rep_ok, rep_note = rep.reproduced, "; ".join(rep.differences[:2])
                except Exception as e:  # noqa: BLE001 - reported per trial
                    rep_note = f"replay failed: {e}"
            d = res.sim.get("distance_to_truth_m")
            rows.append(
                {
                    "seed": seed,
                    "success": ok,
                    "outcome": res.outcome.value,
                    "reason": res.reason,
                    "cut_registered": res.sim.get("cut_registered"),
                    "safety_events": list(res.safety_events),
                    "distance_mm": None if d is None else 1000 * d,
                    "replay_reproduced": rep_ok,
                    "replay_note": rep_note,
                    "duration_s": dt,
                    "log": str(res.log_path),
                }
            )
            dist = "   n/a" if d is None else f"{1000 * d:6.1f}"
            replay = "exact" if rep_ok else ("n/a" if not res.plan else "DIFF " + rep_note)
            print(
                f"seed {seed}: {'OK  ' if ok else 'FAIL'} {res.outcome.value:<8} plan→truth {dist} mm, "
                f"cut {'yes' if res.sim.get('cut_registered') else 'no '}, replay "
                f"{replay}, {dt:5.1f} s" + ("" if ok else f" — {res.reason}"),
                flush=True,
            )
    finally:
        control_session.close()
        mock.terminate()
        mock.wait(timeout=10)
    n = len(rows)
    succ = sum(r["success"] for r in rows)
    rep = sum(r["replay_reproduced"] for r in rows)
    print(f"\nmock-cell trials: {succ}/{n} succeeded ({100 * succ / max(n, 1):.1f} %; target >= 90 %)")
    planned = sum(1 for r in rows if r["replay_note"] != "no decision logged")
    print(f"replays reproduced bit for bit: {rep}/{planned} (trials that logged a decision)")
    reasons = Counter(r["reason"].split(":")[0] for r in rows if not r["success"])
    for reason, count in reasons.most_common():
        print(f"  failure: {count} × {reason}")
    print(f"total {time.monotonic() - t_all:.0f} s; logs in {log_dir}")
    if args.json:
        args.json.write_text(json.dumps({"trials": rows, "success": succ, "n": n, "replayed": rep}, indent=1))


if __name__ == "__main__":
    main()
