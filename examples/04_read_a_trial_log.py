"""Example 4: run one trial in the mock cell (or take a trial's log) and read back from its MCAP log what
happened: the trial's states, when the electrode was energised, and what the mock unit said about the cut.

python examples/04_read_a_trial_log.py [--log TRIAL.mcap] [--seed N] [--log-dir DIR] [--cell FILE]

Without ``--log`` it runs a trial first, as ``cautery trial --cell sim --yes`` does (the sim cell spawns the
mock KUKA and its mock unit; the plan is confirmed without asking, which only a sim cell allows). ``--cell``
names another sim cell file (default: the built-in one).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from runtime.cell_config import load_cell_config
from runtime.trial import PreapprovedOperator, TrialOptions, TrialOutcome, TrialResult, TrialRunner
from runtime.trial_log import TimelineSource, TrialLog, log_timeline


def run_trial(seed: int, log_dir: Path, cell: Path | None = None) -> TrialResult:
    """One trial in the sim cell (``cell``, or the built-in one for None), logs in ``log_dir``; its result
    (``log_path`` set: a trial that wrote no log ends the example)."""
    cfg = load_cell_config(cell).with_overrides(log={"dir": log_dir})
    result = TrialRunner(cfg, TrialOptions(seed=seed), PreapprovedOperator()).run()
    print(f"trial {result.trial_id}: {result.outcome.value} {result.reason}".rstrip())
    if result.log_path is None:
        raise SystemExit("the trial wrote no log (its log directory was refused)")
    return result


def run_and_read(seed: int, log_dir: Path, cell: Path | None) -> None:
    """Run a trial, read its log; exit 1 (after reading it) when the trial was not a success."""
    result = run_trial(seed, log_dir, cell)
    read_log(Path(result.log_path))
    if result.outcome is not TrialOutcome.SUCCESS:
        raise SystemExit(f"the trial ended {result.outcome.value} (its log is read above)")


def read_log(path: Path) -> None:
    """Print what the trial logged at ``path`` did, in order (``runtime.trial_log.log_timeline``, the same as
    ``cautery log timeline``), then how long the unit said it delivered energy."""
    log = TrialLog.open(path)
    end = log.metadata("cautery.trial_end") or {}
    print(f"log {path.name}: closed cleanly {log.closed_cleanly}, outcome {end.get('outcome', '?')}")
    timeline = log_timeline(path)
    print(timeline.render())
    on_since = None
    for e in timeline.entries:  # the unit's own status changes: when it said it was delivering energy
        if e.source is not TimelineSource.UNIT:
            continue
        if e.text.startswith("output on") and on_since is None:
            on_since = e.time_s
        elif e.text.startswith("output off") and on_since is not None:
            print(f"energy on {on_since:.2f} → {e.time_s:.2f} s ({e.time_s - on_since:.2f} s, unit status)")
            on_since = None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", type=Path, default=None, help="a trial's MCAP log (default: run a trial first)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--log-dir", type=Path, default=None, help="where the trial logs (default: a temp dir)")
    ap.add_argument("--cell", type=Path, default=None, help="a sim cell file (default: the built-in sim cell)")
    args = ap.parse_args()
    if args.log is not None:
        read_log(args.log)
        return
    if args.log_dir is not None:
        run_and_read(args.seed, args.log_dir, args.cell)
        return
    with tempfile.TemporaryDirectory(prefix="cautery-example-") as d:
        run_and_read(args.seed, Path(d), args.cell)


if __name__ == "__main__":
    main()
