"""Shared fixtures: the mock KUKA as a separate process on a free loopback port, and a wire probe.

``start_mock_kuka(*cli_args)`` starts ``cautery sim kuka --listen tcp/127.0.0.1:<free port> <cli_args>`` and
waits for its ready line; every process started is stopped (SIGINT, then SIGKILL) at teardown. The
``mock_kuka`` fixture starts one with the args of an indirect parametrisation (``request.param``, a tuple of
CLI arguments) or none. ``mock_kuka_module`` is one process shared by a test module. ``wire`` is a zenoh
session connected to the ``mock_kuka`` process with helpers to publish sim controls/truth and to wait for sim
events.
"""

from __future__ import annotations

import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh
from hypothesis import settings as hypothesis_settings

from hardware.cpu_affinity import available_cpus, rest_of_cell_cpus
from hardware.ros_messages import MsgType, decode, encode, header, new
from hardware.wire_keys import ProjectTopic, WireKeys
from hardware.zenoh_session import ZenohEndpoints, open_session

CAUTERY = str(Path(sys.executable).with_name("cautery"))

# No per-example deadline (Hypothesis's default is 200 ms): on a shared 2-core CI machine one example can stall
# that long for reasons that are not the code's, and a deadline then fails the test as "flaky". Speed is
# measured in benchmarks/, not here. A test that sets its own settings keeps them.
hypothesis_settings.register_profile("cautery", deadline=None)
hypothesis_settings.load_profile("cautery")


_PANEL = str.maketrans({c: " " for c in "│╭╮╰╯─┃┏┓┗┛━"})


def assert_unwritable(a: Any) -> None:
    """Nothing can write ``a``: it is read-only, numpy refuses to make it writeable, and what it views is
    ``bytes`` (a read-only copy that owns its data, or views a writable base, could be written all the same)."""
    assert not a.flags.writeable
    with pytest.raises(ValueError, match="WRITEABLE"):
        a.setflags(write=True)
    base = a
    while isinstance(base, np.ndarray) and base.base is not None:
        base = base.base
    assert isinstance(base, bytes), f"the array's data belongs to a {type(base).__name__}, not to bytes"


def panel_text(text: str) -> str:
    """A CLI's message with Typer's panel borders removed and its line wrapping undone (words joined by single
    spaces): a long value (a temporary path) moves the wrap, and a border lands between two words."""
    return " ".join(text.translate(_PANEL).split())


def sim_cell_file(tmp_path: Path, endpoint: str, **sections: dict[str, Any]) -> Path:
    """The built-in sim cell written to ``tmp_path/cell.yaml`` for a subprocess (``--cell FILE``): connected
    to ``endpoint``, the arm-state watchdog relaxed to 0.3 s (and the control loop's consecutive deadline misses
    to as long) and the command watchdogs of a mock the cell spawns (the arm's, the unit's) to 0.5 s (a shared
    2-core CI machine; the watchdogs have their own tests), and ``sections`` replacing
    whole top-level sections (e.g. ``log={...}``)."""
    import yaml

    from runtime.cell_config import load_cell_config

    data = load_cell_config("sim").model_dump(mode="json")
    data["zenoh"]["connect"] = [endpoint]
    data["safety"]["state_timeout"] = 0.3
    data["control"]["max_deadline_misses"] = 60  # 0.3 s at the sim cell's 200 Hz, as the state watchdog
    data["sim"]["mock_command_timeout"] = 0.5
    data["sim"]["mock_esu_command_timeout"] = 0.5
    data.update(sections)
    f = tmp_path / "cell.yaml"
    f.write_text(yaml.safe_dump(data))
    return f


@pytest.fixture
def pty_pair() -> Iterator[tuple[int, int]]:
    """A real pseudo-terminal: (master, slave) file descriptors — the operator's side writes to the master."""
    master, slave = os.openpty()
    try:
        yield master, slave
    finally:
        os.close(master)
        os.close(slave)


_FIFO_PERMITTED: list[bool] = []


def fifo_permitted() -> bool:
    """Whether this machine's kernel grants ``SCHED_FIFO`` to a thread of this process, asked directly (not
    through ``hardware.realtime``): the oracle the real-time tests assert against, so a product that reported
    a refusal it never got from the kernel — and ran the control loop at the default policy — fails them
    where real time is permitted, instead of taking the refusal branch."""
    if not _FIFO_PERMITTED:
        out: list[bool] = []

        def ask() -> None:  # a throwaway thread: its policy ends with it
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(os.sched_get_priority_min(os.SCHED_FIFO)))
            except PermissionError:
                out.append(False)
            else:
                out.append(os.sched_getscheduler(0) == os.SCHED_FIFO)

        t = threading.Thread(target=ask, name="fifo-oracle")
        t.start()
        t.join(5.0)
        _FIFO_PERMITTED.append(bool(out and out[0]))
    return _FIFO_PERMITTED[0]


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class MockKukaProcess:
    """A running ``cautery sim kuka`` process."""

    proc: subprocess.Popen[str]
    endpoint: str
    namespace: str
    args: tuple[str, ...]
    stderr_path: Path
    stdout_lines: queue.Queue[str] = field(default_factory=queue.Queue)

    def endpoints(self) -> ZenohEndpoints:
        """Client-side endpoints reaching this mock (peer, connect only)."""
        return ZenohEndpoints(connect=(self.endpoint,))

    @property
    def keys(self) -> WireKeys:
        return WireKeys(self.namespace)

    def stop(self, timeout_s: float = 5.0) -> int:
        """SIGINT, wait, then SIGKILL; the exit code (negative for a signal)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=timeout_s)
        return int(self.proc.returncode)

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace") if self.stderr_path.exists() else ""


def _spawn(args: tuple[str, ...], workdir: Path, ready_timeout_s: float) -> MockKukaProcess:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    stderr_path = workdir / f"mock_kuka_{port}.stderr"
    err = stderr_path.open("w")
    # placed as a sim cell places its own (control.cpu: last): off the control thread's CPU
    mock_cpus = rest_of_cell_cpus("last", available_cpus())
    placement = ["--cpus", ",".join(map(str, sorted(mock_cpus)))] if mock_cpus else []
    # the mock unit's watchdog relaxed from its 0.25 s (the lease) to 0.5 s, as the arm's are: a stall of the
    # shared CI machine delays a keep-alive repeat by 100-300 ms (the unit's watchdog has its own tests)
    relax = () if "--esu-command-timeout" in args or "--no-esu" in args else ("--esu-command-timeout", "0.5")
    proc = subprocess.Popen(
        [CAUTERY, "sim", "kuka", "--listen", endpoint, *placement, *relax, *args],
        stdout=subprocess.PIPE,
        stderr=err,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    err.close()
    mk = MockKukaProcess(proc, endpoint, "lbr", args, stderr_path)

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            mk.stdout_lines.put(line.rstrip("\n"))

    threading.Thread(target=pump, daemon=True).start()
    deadline = time.monotonic() + ready_timeout_s
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0 or proc.poll() is not None:
            mk.stop()
            raise RuntimeError(
                f"mock KUKA {args} did not become ready (exit {proc.returncode}); stderr:\n{mk.stderr()}"
            )
        try:
            line = mk.stdout_lines.get(timeout=min(remaining, 0.2))
        except queue.Empty:
            continue
        if line.startswith("mock-kuka ready"):
            return mk


_OPERATOR_SIGNALS = tuple(
    s for s in (signal.SIGINT, getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None
)


@pytest.fixture(autouse=True)
def _restore_signal_handlers() -> Iterator[None]:
    """Every test leaves Ctrl-C / SIGTERM / SIGHUP handling as it found it. A test of an in-process command
    that took a signal leaves them ignored (``InterruptGuard``, by design for a command that is ending); the
    processes later tests spawn would inherit that and could not be interrupted."""
    before = {s: signal.getsignal(s) for s in _OPERATOR_SIGNALS}
    yield
    for s, h in before.items():
        if signal.getsignal(s) is not h and h is not None:
            signal.signal(s, h)


@pytest.fixture
def start_mock_kuka(tmp_path: Path) -> Iterator[Callable[..., MockKukaProcess]]:
    """Factory: ``start_mock_kuka("--no-esu", "--rate", "500")`` → a ready :class:`MockKukaProcess`."""
    started: list[MockKukaProcess] = []

    def start(*args: str, ready_timeout_s: float = 30.0) -> MockKukaProcess:
        mk = _spawn(tuple(args), tmp_path, ready_timeout_s)
        started.append(mk)
        return mk

    yield start
    for mk in started:
        mk.stop()


@pytest.fixture
def mock_kuka(request: pytest.FixtureRequest, start_mock_kuka: Callable[..., MockKukaProcess]) -> MockKukaProcess:
    """One mock KUKA process for this test; CLI args from an indirect parametrisation, if any."""
    args = tuple(getattr(request, "param", ()))
    return start_mock_kuka(*args)


@pytest.fixture(scope="module")
def mock_kuka_module(tmp_path_factory: pytest.TempPathFactory) -> Iterator[MockKukaProcess]:
    """One mock KUKA process (default options) shared by the tests of a module."""
    mk = _spawn((), tmp_path_factory.mktemp("mock_kuka"), 30.0)
    yield mk
    mk.stop()


class WireProbe:
    """A zenoh session on the mock's endpoint, collecting sim events and publishing sim control / truth."""

    def __init__(self, mk: MockKukaProcess) -> None:
        self.mk = mk
        self.keys = mk.keys
        self.session = open_session(mk.endpoints())
        self._events: queue.Queue[Any] = queue.Queue()
        self.events_seen: list[Any] = []
        self._subs = [
            self.session.declare_subscriber(
                self.keys.project(ProjectTopic.SIM_EVENTS),
                lambda s: self._events.put(s.payload.to_bytes()),
            )
        ]
        block = zenoh.CongestionControl.BLOCK  # a test's control or truth must not be dropped at the sender
        self._control = self.session.declare_publisher(
            self.keys.project(ProjectTopic.SIM_CONTROL), congestion_control=block
        )
        self._truth = self.session.declare_publisher(
            self.keys.project(ProjectTopic.SIM_TRUTH), congestion_control=block
        )

    def subscribe_raw(self, key: str) -> queue.Queue[tuple[float, bytes]]:
        """Queue of (monotonic arrival time [s], payload) of every sample on ``key``."""
        q: queue.Queue[tuple[float, bytes]] = queue.Queue()
        self._subs.append(
            self.session.declare_subscriber(key, lambda s: q.put((time.monotonic(), s.payload.to_bytes())))
        )
        return q

    def publish(self, key: str, msg_type: MsgType, msg: Any) -> None:
        self.session.put(key, encode(msg_type, msg))

    def control(self, action: str) -> None:
        msg = new(MsgType.SIM_CONTROL, header=header(time.time()), action=action)
        self._control.put(encode(MsgType.SIM_CONTROL, msg))

    def truth(self, attachment: Any, T_flange_tcp: Any, radius: float, dwell: float, seed: int = 0) -> None:
        from sim_mock.sim_wire import sim_truth_msg

        msg = sim_truth_msg(time.time(), attachment, T_flange_tcp, radius, dwell, seed)
        self._truth.put(encode(MsgType.SIM_TRUTH, msg))

    def wait_event(self, kind: str, timeout_s: float = 2.0, contains: str = "") -> Any:
        """The next SimEvent of ``kind`` (``contains`` in its detail); AssertionError past the timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            for ev in self.events_seen:
                if ev.kind == kind and contains in ev.detail:
                    self.events_seen.remove(ev)
                    return ev
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                kinds = [(e.kind, e.detail) for e in self.events_seen]
                raise AssertionError(f"no SimEvent {kind!r} ({contains!r}) within {timeout_s} s; seen {kinds}")
            try:
                raw = self._events.get(timeout=min(remaining, 0.05))
            except queue.Empty:
                continue
            self.events_seen.append(decode(MsgType.SIM_EVENT, raw))

    def drain_events(self, settle_s: float = 0.0) -> list[Any]:
        """Every event received so far (after waiting ``settle_s``), and forget them."""
        time.sleep(settle_s)
        while True:
            try:
                self.events_seen.append(decode(MsgType.SIM_EVENT, self._events.get_nowait()))
            except queue.Empty:
                break
        out, self.events_seen = self.events_seen, []
        return out

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()


@pytest.fixture
def wire(mock_kuka: MockKukaProcess) -> Iterator[WireProbe]:
    probe = WireProbe(mock_kuka)
    yield probe
    probe.close()


@pytest.fixture
def wire_module(mock_kuka_module: MockKukaProcess) -> Iterator[WireProbe]:
    probe = WireProbe(mock_kuka_module)
    yield probe
    probe.close()


def export_homing_stack(out: Path, target: tuple[float, float, float], sigma: float) -> Path:
    """Export a real ONNX stack whose policy heads for ``target`` [m] (task frame) with raw-action std ``sigma``."""
    from models.defaults import paper_stack_spec
    from models.export import StackNetworks, export_stack
    from tests.planner_stacks import logit_of_position, set_constant_policy

    nets = StackNetworks.random(0)
    set_constant_policy(nets, logit_of_position(list(target)), sigma)
    spec = paper_stack_spec(data=f"hand-built policy homing to {target} (tests)", tool="tests", ood_threshold=1.0)
    export_stack(nets, spec, out)
    return out


@pytest.fixture(scope="session")
def homing_stack(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real exported ONNX stack whose policy provably heads for the task point (0, −0.40, 0.035) m.

    Random weights elsewhere, the policy's last layer set to a constant mean with a small std, and a
    permissive out-of-distribution threshold, so every trial with it plans, converges and moves — the
    trained stack's end-to-end success is tested separately.
    """
    from models.defaults import paper_stack_spec
    from models.export import StackNetworks, export_stack
    from tests.planner_stacks import logit_of_position, set_constant_policy

    nets = StackNetworks.random(0)
    set_constant_policy(nets, logit_of_position([0.0, -0.40, 0.035]), 0.05)
    out = tmp_path_factory.mktemp("stacks") / "homing"
    export_stack(nets, paper_stack_spec(data="hand-built homing policy (tests)", tool="tests", ood_threshold=1.0), out)
    return out
