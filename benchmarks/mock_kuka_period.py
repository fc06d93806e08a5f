"""Achieved loop period and jitter of the mock KUKA at 1 kHz (p50, p99, max), and its deadline misses.

Runs the mock exactly as ``cautery sim kuka`` does (``run_mock_kuka``: zenoh session listening on a free
loopback port, the 1 kHz loop publishing ``LBRState`` + ``JointState`` every cycle, the mock ESU beside it)
for ``--seconds``, then prints the loop pacer's statistics. With ``--stream-hz R`` a second process (this
script in client mode) connects with the project's ``ZenohArm`` and streams hold commands at R Hz for the
whole run, so the mock also decodes and guards commands, as in a trial.

Figures on the shared 2-core machine are noisy: run it when the machine is quiet, and read p99/max with care.

Usage: ``.venv/bin/python benchmarks/mock_kuka_period.py [--seconds 30] [--rate 1000] [--no-esu]
[--stream-hz 200]``
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import time
from pathlib import Path

from hardware.arm import SessionState
from hardware.loop_pacer import LoopPacer
from hardware.zenoh_arm import ZenohArm
from hardware.zenoh_session import ZenohEndpoints
from sim_mock.mock_kuka import MockKukaConfig, run_mock_kuka


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def client(endpoint: str, seconds: float, rate_hz: float) -> None:
    """Stream the measured position back as the command at ``rate_hz`` for ``seconds``."""
    with ZenohArm(endpoints=ZenohEndpoints(connect=(endpoint,)), connect_timeout_s=10.0) as arm:
        assert isinstance(arm, ZenohArm)
        deadline = time.monotonic() + 10.0
        st = arm.wait_for_state(2.0)
        while not st.commandable and time.monotonic() < deadline:
            st = arm.wait_for_state(2.0)
        q = st.q.copy()
        pacer = LoopPacer(rate_hz, spin_s=0.0)
        sent = 0
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            pacer.wait()
            arm.send_joint_position(q)
            sent += 1
        final = arm.latest_state()
        session = final.session_state.name if final is not None else "none"
        ok = final is not None and final.session_state == SessionState.COMMANDING_ACTIVE
        print(
            f"client: sent {sent} commands at {rate_hz:g} Hz; mock session at the end {session}"
            f"{'' if ok else ' (commanding was lost!)'}",
            flush=True,
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=1000.0, help="mock loop rate [Hz]")
    ap.add_argument("--no-esu", action="store_true", help="run the mock KUKA without the mock ESU")
    ap.add_argument("--stream-hz", type=float, default=0.0, help="also stream commands from a second process")
    ap.add_argument("--client", default="", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if not args.seconds > 0.0:
        ap.error(f"--seconds must be > 0 s (got {args.seconds}; 0 would run the mock until interrupted)")
    if args.client:
        client(args.client, args.seconds, args.stream_hz)
        return

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    child: subprocess.Popen[bytes] | None = None

    def ready() -> None:
        nonlocal child
        if args.stream_hz > 0:
            child = subprocess.Popen(
                [
                    sys.executable,
                    str(Path(__file__).resolve()),
                    "--client",
                    endpoint,
                    "--seconds",
                    str(max(args.seconds - 3.0, 1.0)),
                    "--stream-hz",
                    str(args.stream_hz),
                ]
            )

    config = MockKukaConfig(rate_hz=args.rate, command_timeout=0.5)
    print(
        f"mock KUKA at {args.rate:g} Hz for {args.seconds:g} s on {endpoint} "
        f"(ESU {'off' if args.no_esu else 'on'}, command stream {args.stream_hz:g} Hz)...",
        flush=True,
    )
    report = run_mock_kuka(
        config,
        ZenohEndpoints(listen=(endpoint,)),
        esu=not args.no_esu,
        duration_s=args.seconds,
        on_ready=ready,
    )
    client_rc = 0
    if child is not None:
        try:
            client_rc = child.wait(timeout=30)
        except subprocess.TimeoutExpired:
            child.kill()
            client_rc = child.wait(timeout=5)
    s = report.pacer
    if s is None:
        raise SystemExit("no cycles ran")
    ms = 1e3
    print(f"cycles                 {s.cycles} in {report.duration:.1f} s (nominal {s.rate_hz:g} Hz)")
    print(
        f"period p50 / p99 / max {s.period_p50 * ms:.3f} / {s.period_p99 * ms:.3f} / "
        f"{s.period_max * ms:.3f} ms"
        f"  (min {s.period_min * ms:.3f} ms)"
    )
    print(f"jitter std / max       {s.jitter_std * ms:.3f} / {s.jitter_max * ms:.3f} ms (|period - nominal|)")
    print(f"lateness p99 / max     {s.lateness_p99 * ms:.3f} / {s.lateness_max * ms:.3f} ms after the deadline")
    print(
        f"deadline misses        {s.missed} cycles late by > {0.5 / s.rate_hz * ms:.2f} ms "
        f"({100.0 * s.missed / s.cycles:.2f} %), {s.skipped} deadlines skipped"
    )
    print(
        f"commands               accepted {report.accepted}, rejected {report.rejected}, "
        f"ignored {report.ignored}, undecodable {report.decode_errors}"
    )
    if client_rc != 0:
        # the mock's figures stand, but the command stream they were meant to include did not run
        raise SystemExit(f"the command-stream client exited {client_rc} (expected 0): see its output above")


if __name__ == "__main__":
    main()
