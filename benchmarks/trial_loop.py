"""The control loop inside a whole mock-cell trial, and what the trial's log of the 1 kHz wire costs it (issue 5).

``executor_loop.py`` times the loop alone. In a trial the same process also records the wire into the MCAP
log: the arm's ``LBRState`` and ``JointState`` (1 kHz from the mock KUKA) and the loop's own joint commands
(at the control rate) arrive as zenoh callbacks that queue them, and the log writer thread writes each one
(``runtime.trial_log.writer``) — Python beside the loop's, on the interpreter lock the loop needs.

This runs ``--pairs`` pairs of whole sim-cell trials at ``--rate`` (default 1000 Hz: the rate the loop must
hold), each trial spawning its own mock KUKA on a free port, alternating in the same minutes:

* ``logged``: the trial as shipped;
* ``unlogged``: the same trial with those three 1 kHz topics left out of the log (the benchmark replaces
  ``runtime.trial.runner._wire_topics`` in its own process; nothing else changes) — the baseline,

and prints the loop figures every trial reports (``TrialResult.execution["loop"]``: compute time per cycle,
wake → end of work, p50 / p99 / p99.9, longest period, deadline misses, the wait for the interpreter lock
after each wake), then the medians of each variant and their ratio, logged / unlogged.

    python benchmarks/trial_loop.py [--pairs 3] [--rate 1000] [--first-seed 1] [--cell FILE] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

#: the log topics of the wire's 1 kHz streams (``runtime.trial_log.topics.LogTopic`` values)
FAST_TOPICS = ("/lbr/state", "/lbr/joint_states", "/lbr/command/joint_position")
#: loop figures kept per trial: (key in the trial's loop summary, label, scale to the printed unit)
FIGURES = (
    ("compute_p50", "compute p50 [µs]", 1e6),
    ("compute_p99", "compute p99 [µs]", 1e6),
    ("compute_p999", "compute p99.9 [µs]", 1e6),
    ("period_max", "longest period [ms]", 1e3),
    ("gil_wait_p999", "GIL wait p99.9 [µs]", 1e6),
    ("missed_per_10k", "deadline misses / 10k cycles", 1.0),
)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run_trial(seed: int, rate: float, log_dir: Path, logged: bool, cell: Path | None = None) -> dict[str, Any]:
    """One whole sim trial at ``rate`` [Hz] in the sim cell file ``cell`` (None: the built-in sim cell), on a
    free port of its own; its outcome and the loop's figures (seconds, counts)."""
    import runtime.trial.runner as runner_module
    from runtime.cell_config import load_cell_config
    from runtime.trial import PreapprovedOperator, TrialOptions, TrialRunner

    cfg = load_cell_config(cell).with_overrides(
        zenoh={"connect": [f"tcp/127.0.0.1:{_free_port()}"]},
        control={"rate_hz": rate},
        log={"dir": log_dir, "min_free_mb": 10},
        sim={"seed": seed},
    )
    shipped = runner_module._wire_topics
    if not logged:

        def without_fast(keys: Any) -> list[tuple[str, str]]:
            return [(k, t) for k, t in shipped(keys) if t not in FAST_TOPICS]

        runner_module._wire_topics = without_fast  # type: ignore[assignment]
    try:
        res = TrialRunner(cfg, TrialOptions(seed=seed, spawn_mock=True), PreapprovedOperator()).run()
    finally:
        runner_module._wire_topics = shipped  # type: ignore[assignment]
    loop = dict(res.execution.get("loop", {}))
    cycles = float(loop.get("cycles", 0.0))
    if cycles > 0:
        loop["missed_per_10k"] = 1e4 * float(loop.get("missed", 0.0)) / cycles
    return {
        "seed": seed,
        "variant": "logged" if logged else "unlogged",
        "state_timeout": cfg.safety.state_timeout,
        "mock_command_timeout": cfg.sim.mock_command_timeout if cfg.sim is not None else None,
        "outcome": res.outcome.value,
        "reason": res.reason,
        "loop": loop,
        "log": str(res.log_path),
    }


def _row(r: dict[str, Any]) -> str:
    loop = r["loop"]
    if "compute_p50" not in loop:
        return f"seed {r['seed']} {r['variant']:<8}: {r['outcome']} — no loop figures ({r['reason']})"
    parts = [f"{label.split(' [')[0]} {float(loop[key]) * scale:.1f}" for key, label, scale in FIGURES if key in loop]
    return (
        f"seed {r['seed']} {r['variant']:<8}: {r['outcome']:<8} {int(loop.get('cycles', 0))} cycles; "
        + ", ".join(parts)
        + f"; {loop.get('scheduling', '')}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=3, help="trial pairs (logged, unlogged), alternating")
    ap.add_argument("--rate", type=float, default=1000.0, help="control rate [Hz]")
    ap.add_argument("--first-seed", type=int, default=1, help="pair i uses scene/planner seed first+i")
    ap.add_argument(
        "--cell",
        type=Path,
        default=None,
        help="a sim cell file (default: the built-in sim cell; the tests' smoke run relaxes its watchdogs)",
    )
    ap.add_argument("--log-dir", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    if args.pairs < 1:
        raise SystemExit(f"--pairs must be >= 1, got {args.pairs}")
    log_dir = args.log_dir or Path(tempfile.mkdtemp(prefix="cautery-trial-loop-"))
    rows: list[dict[str, Any]] = []
    t0 = time.monotonic()
    for i in range(args.pairs):
        seed = args.first_seed + i
        order = (True, False) if i % 2 == 0 else (False, True)  # neither variant always runs first
        for logged in order:
            r = run_trial(seed, args.rate, log_dir, logged, args.cell)
            rows.append(r)
            print(_row(r), flush=True)
    w = rows[0]
    took = time.monotonic() - t0
    print(f"\n{len(rows)} trials at {args.rate:g} Hz in {took:.0f} s; logs in {log_dir}")
    print(f"watchdogs: arm state {w['state_timeout']:g} s, the mock's commands {w['mock_command_timeout']:g} s")
    print(f"medians over the trials that streamed ({args.pairs} pairs, alternating in the same minutes):")
    print(f"  {'':30s} {'logged':>10s} {'unlogged':>10s} {'logged / unlogged':>18s}")
    for key, label, scale in FIGURES:
        values = {}
        for variant in ("logged", "unlogged"):
            xs = [float(r["loop"][key]) for r in rows if r["variant"] == variant and key in r["loop"]]
            values[variant] = statistics.median(xs) * scale if xs else float("nan")
        a, b = values["logged"], values["unlogged"]
        ratio = f"{a / b:.2f}x" if b > 0 else "n/a"
        print(f"  {label:30s} {a:10.1f} {b:10.1f} {ratio:>18s}")
    failed = [r for r in rows if r["outcome"] != "success"]
    print(f"trials not successful: {len(failed)}" + "".join(f"\n  {_row(r)}" for r in failed))
    if args.json:
        args.json.write_text(json.dumps({"rate_hz": args.rate, "trials": rows}, indent=1))


if __name__ == "__main__":
    main()
