"""``runtime.cli.interrupts.InterruptGuard`` with real signals delivered to this process.

The first Ctrl-C/SIGTERM/SIGHUP runs the abort and interrupts (when the command says it may); every later one
is ignored, so a safe stop in progress is never cut short; an abort that needs a lock the main thread holds
when the signal lands does not deadlock; after a signal the signals stay ignored while the process ends.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from runtime.cli.interrupts import GUARDED_SIGNALS, InterruptGuard


@pytest.fixture(autouse=True)
def _restore_handlers() -> Iterator[None]:
    saved = {s: signal.getsignal(s) for s in GUARDED_SIGNALS}
    yield
    for s, h in saved.items():
        signal.signal(s, h)


def _deliver(sig: signal.Signals) -> None:
    """Send ``sig`` to this process and give the interpreter a few bytecodes to run its handler."""
    os.kill(os.getpid(), sig)
    for _ in range(100):
        time.sleep(0.001)


@pytest.mark.parametrize("sig", GUARDED_SIGNALS)
def test_first_signal_aborts_and_interrupts_later_ones_are_ignored(sig: signal.Signals) -> None:
    said: list[str] = []
    aborts: list[str] = []
    with InterruptGuard(said.append, aborts.append) as guard:
        with pytest.raises(KeyboardInterrupt):
            _deliver(sig)
        _deliver(sig)  # a second one must not raise: the stop goes on
        _deliver(signal.SIGINT)
    assert guard.count == 3
    assert aborts == [guard.reason] and guard.reason.startswith("operator abort (")
    assert any("aborting" in s for s in said) and sum("already stopping" in s for s in said) == 2
    # the command is ending: a late signal during its teardown is ignored, not a death by signal
    assert all(signal.getsignal(s) == signal.SIG_IGN for s in GUARDED_SIGNALS)


def test_not_interruptible_only_aborts() -> None:
    aborts: list[str] = []
    with InterruptGuard(lambda _t: None, aborts.append, interruptible=lambda: False) as guard:
        _deliver(signal.SIGINT)  # no KeyboardInterrupt: the runner's own abort handles the state
    assert aborts == ["operator abort (Ctrl-C)"] and guard.first == "Ctrl-C"


def test_handlers_are_restored_when_no_signal_came() -> None:
    before = {s: signal.getsignal(s) for s in GUARDED_SIGNALS}
    with InterruptGuard(lambda _t: None):
        assert all(signal.getsignal(s) != before[s] for s in GUARDED_SIGNALS)
    assert {s: signal.getsignal(s) for s in GUARDED_SIGNALS} == before


def test_after_a_final_guard_a_signal_ends_the_process_with_the_commands_status() -> None:
    """``cautery trial``'s guard wraps the command up to its exit status: after the report a reflex Ctrl-C must
    not kill the closing process by signal (a FAULT's exit status 5 became 130) — it ends it with 5 — and a
    teardown that hangs can still be ended (SIGTERM too). In a child process: the handler calls ``os._exit``."""
    import subprocess
    import sys

    child = (
        "import os, signal, sys, time\n"
        "from runtime.cli.interrupts import InterruptGuard\n"
        "from runtime.exit_guard import watch_loop\n"
        "class Loop:\n"  # a control loop its owner left streaming: os._exit must not skip its stop
        "    running = True\n"
        "    def close(self, timeout=5.0):\n"
        "        print('loop closed', file=sys.stderr, flush=True)\n"
        "loop = Loop()\n"
        "watch_loop(loop)\n"
        "g = InterruptGuard(lambda _t: None, final=True)\n"
        "with g:\n"
        "    g.final_status = 5\n"
        "print('report', flush=False)\n"  # still buffered (a pipe) when the signal lands
        "os.kill(os.getpid(), getattr(signal, sys.argv[1]))\n"
        "time.sleep(5)\n"
        "sys.exit(0)\n"
    )
    for sig in ("SIGINT", "SIGTERM"):
        env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}  # the child's stdout buffered
        p = subprocess.run([sys.executable, "-c", child, sig], capture_output=True, text=True, timeout=30, env=env)
        assert p.returncode == 5 and p.stdout == "report\n", (sig, p.returncode, p.stdout, p.stderr)
        assert "loop closed" in p.stderr, p.stderr


def test_a_final_guard_after_an_abort_ignores_late_signals_and_is_ignored_from_the_exit_hooks_on() -> None:
    """After an abort (a signal during the command) the late ones are ignored, as without ``final`` (an operator
    hammering Ctrl-C); and the handler a signal-free final guard leaves becomes SIG_IGN when the interpreter's
    exit hooks run — its finalization would reset it to the default, and a signal then killed the trial with
    -2 instead of its exit status (CI: a third Ctrl-C 0.6 s after the first)."""
    import atexit

    before = {s: signal.getsignal(s) for s in GUARDED_SIGNALS}
    try:
        with pytest.raises(KeyboardInterrupt):
            with InterruptGuard(lambda _t: None, final=True):
                _deliver(signal.SIGINT)
        assert all(signal.getsignal(s) is signal.SIG_IGN for s in GUARDED_SIGNALS)
        g = InterruptGuard(lambda _t: None, final=True)
        hooks = atexit._ncallbacks()
        with g:
            pass
        assert all(signal.getsignal(s) == g._late for s in GUARDED_SIGNALS)
        assert atexit._ncallbacks() == hooks + 1  # the exit hook that ignores them from then on
        atexit.unregister(g._ignore_from_now)  # (not left for pytest's own exit)
        g._ignore_from_now()  # what the exit hook does
        assert all(signal.getsignal(s) is signal.SIG_IGN for s in GUARDED_SIGNALS)
    finally:
        for s, h in before.items():
            signal.signal(s, h)


def test_abort_needing_a_lock_the_main_thread_holds_does_not_deadlock() -> None:
    """The trial runner's abort takes a (non-reentrant) lock the main thread also takes: a handler calling it
    directly while the main thread holds it would hang forever."""
    lock = threading.Lock()
    done = threading.Event()

    def abort(_reason: str) -> None:
        with lock:
            done.set()

    t0 = time.monotonic()
    with InterruptGuard(lambda _t: None, abort, interruptible=lambda: False):
        with lock:
            _deliver(signal.SIGINT)
            assert not done.is_set()  # it waits for the lock, in its own thread
        assert done.wait(5.0)
    assert time.monotonic() - t0 < 5.0


def test_a_failing_abort_is_reported_not_raised() -> None:
    said: list[str] = []

    def abort(_reason: str) -> None:
        raise RuntimeError("executor gone")

    with InterruptGuard(said.append, abort, interruptible=lambda: False):
        _deliver(signal.SIGINT)
    assert any("abort request failed: RuntimeError: executor gone" in s for s in said)


def test_a_broken_terminal_does_not_stop_the_abort() -> None:
    aborts: list[str] = []

    def say(_t: str) -> None:
        raise OSError(5, "Input/output error")  # SIGHUP: the terminal is gone

    with InterruptGuard(say, aborts.append, interruptible=lambda: False):
        _deliver(signal.SIGHUP)
        _deliver(signal.SIGHUP)
    assert aborts == ["operator abort (SIGHUP)"]


def test_a_broken_pipe_does_not_stop_the_abort() -> None:
    """``cautery trial … 2>&1 | tee run.txt``, Ctrl-C: tee dies of it too, and rich's console turns the
    BrokenPipeError of the first message into SystemExit — which must neither skip the abort nor escape into
    whatever the main thread was doing."""
    aborts: list[str] = []

    def say(_t: str) -> None:
        raise SystemExit(1)  # rich.console.Console.on_broken_pipe

    with InterruptGuard(say, aborts.append, interruptible=lambda: False):
        _deliver(signal.SIGINT)
        _deliver(signal.SIGINT)
    assert aborts == ["operator abort (Ctrl-C)"]


def test_cautery_trial_ends_with_a_final_guard(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The trial command's own guard is final: after its report, a signal ends the process with its status."""
    from typer.testing import CliRunner

    import runtime.cli.trial as trial_cli
    from runtime.cli.app import app

    made: list[InterruptGuard] = []

    class Spy(InterruptGuard):
        def __init__(self, *args, **kwargs) -> None:  # type: ignore[no-untyped-def]
            super().__init__(*args, **kwargs)
            made.append(self)

    before = {s: signal.getsignal(s) for s in GUARDED_SIGNALS}
    monkeypatch.setattr(trial_cli, "InterruptGuard", Spy)
    try:  # a trial refused in preflight (no such stack): the quickest whole command
        r = CliRunner().invoke(
            app, ["trial", "--cell", "sim", "--yes", "--models", str(tmp_path / "none"), "--log-dir", str(tmp_path)]
        )
        assert r.exit_code == 3, r.output
        assert "trial REFUSED" in r.output and "registered the cut" not in r.output, r.output  # nothing moved
        assert len(made) == 1 and made[0]._final and made[0].final_status == 3
        assert all(signal.getsignal(s) == made[0]._late for s in GUARDED_SIGNALS)
    finally:
        for s, h in before.items():
            signal.signal(s, h)


@pytest.mark.parametrize("sig", GUARDED_SIGNALS)
def test_a_signal_while_the_app_imports_ends_the_process_at_once_as_an_abort(sig: signal.Signals) -> None:
    """Inside the hold (only imports run there) a signal ends the process at once: one line, exit 4 — a
    SIGTERM to a spawned mock no longer waits for its imports. After the hold the handlers are as before."""
    import subprocess
    import sys

    from runtime.cli.exit_codes import ExitCode
    from runtime.cli.main import _signals_held

    prog = (
        "import os, signal, sys, time\n"
        "from runtime.cli.main import _signals_held\n"
        "with _signals_held():\n"
        f"    os.kill(os.getpid(), {int(sig)})\n"
        "    time.sleep(5)\n"
        "    print('not ended', flush=True)\n"
    )
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-c", prog], capture_output=True, text=True, timeout=60)
    assert p.returncode == ExitCode.ABORTED and "not ended" not in p.stdout, (p.returncode, p.stdout, p.stderr)
    assert f"cautery: {sig.name} while starting: aborted before anything was started" in p.stderr, p.stderr
    assert time.monotonic() - t0 < 4.0  # at once, not after the block
    before = signal.getsignal(sig)
    with _signals_held():
        assert signal.getsignal(sig) is not before
    assert signal.getsignal(sig) is before


@pytest.mark.parametrize("delay", [0.6, 1.1, 1.7])
def test_ctrl_c_while_a_command_starts_is_an_abort_not_a_traceback(delay: float, tmp_path: Path) -> None:
    """helper-59: ``cautery plan`` interrupted 0.8–2.5 s after its start printed a KeyboardInterrupt traceback
    (exit 130) or open3d's ``ImportError`` (exit 1). From the entry point on, a Ctrl-C is an abort: exit 4,
    before anything started (or, once the command runs, the command's own abort)."""
    import subprocess

    from runtime.cli.exit_codes import ExitCode
    from tests.conftest import CAUTERY

    p = subprocess.Popen(
        [CAUTERY, "plan", "--cell", "sim"], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    if p.returncode == ExitCode.ABORTED and "while starting" not in err:  # the command's own abort, later on
        assert "aborted" in err + out, (out, err)
    assert p.returncode == ExitCode.ABORTED, (p.returncode, err[-2000:])
    assert "Traceback" not in err, err[-2000:]
