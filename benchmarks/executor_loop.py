"""The streaming loop at 1 kHz against the mock KUKA process, beside the bare Pinocchio + Ruckig calls.

What runs: the sim cell is opened on a free loopback port (``runtime.cell.open_cell``), which spawns the mock
KUKA as a subprocess (``cautery sim kuka``: 1 kHz state, command watchdog 0.1 s, mock ESU); an ``Executor`` at
``--rate`` streams back-to-back ``move_to`` motions between seeded random points of the task action box for
``--seconds`` (the loop never stops in between: it holds for a few cycles at each hand-over; when a safeguard
stops it — a deadline fault, a stale state — the stop is counted, the mock re-armed and a new executor goes
on). Every cycle is timed, wake → end of its work (state snapshot, e-stop/abort/deadline checks, Cartesian
reference, resolved-rate step, governor, supervisor check, CDR encode + zenoh put, cautery logic), in wall
time and in the loop thread's CPU time (which leaves out the time the OS gave to other work: on a shared
machine the gap between the two is the machine, not the code).

Beside it, in the same process and run (before and after the loop, so under the same machine load):
  * bare Ruckig: one 7-DoF ``update`` + ``pass_to_input`` with a new target every call, so that every call
    computes a trajectory (FACTS: ≈ 20 µs); the sampling-only update of an unchanged target is printed too;
  * bare Pinocchio: ``computeJointJacobians`` + ``updateFramePlacements`` + ``getFrameJacobian`` and the 6×6
    damped least-squares solve (FACTS: ≈ 17 µs);
  * the same two bare calls paced like the loop: one of each per control period, in a thread paced by the
    loop's own ``LoopPacer`` at the loop's scheduling (SCHED_FIFO), half before and half after the loop,
    with the mock running. Between periods the thread sleeps as the control thread does, so every call
    starts from the caches the other work left: on this 2-core VM that costs the same calls ~3x their
    back-to-back time (≈ 46-63 µs against ≈ 18 µs). A proxy for the conditions the loop's calls run in,
    not the loop's own calls (those are a 3-DoF Cartesian Ruckig, mostly sampling, and the compiled kernel);
  * the loop's own parts, in isolation (no zenoh, no threads): source step, supervisor check, CDR encode;
  * the machine, while the loop runs: independent processes that only sleep to a 1 ms grid — one at the
    default policy, one at the loop's SCHED_FIFO, and a *witness* pinned to each CPU one priority above the
    loop (nothing in the VM but the kernel delays it, and a hypervisor that stops one virtual CPU stops only
    what runs on it). Every loop period over 2 ms is matched against the witnesses' stalls on the
    system-wide CLOCK_MONOTONIC: the ones that overlap one were the machine's; for the others the benchmark
    prints where the time went (the previous cycle's work, wall and CPU, or the wake after it) and the
    cyclic collections of this process that overlapped them (``gc.callbacks``). Beside it, the steal time
    the kernel accounted over the run (``/proc/stat``).
Overhead ratio = loop compute / (bare Ruckig + bare Pinocchio), at p50 and p99.9, printed against both
baselines: back to back (the figure the issue's "≤ 2×" was first measured against) and paced like the loop.

Then, after the cell is closed, the same executor code in-process for ``--inproc-seconds``: the loop thread at
``--rate`` against a loopback arm (perfect tracking; it CDR-encodes each command with the rosbags encoder as
the zenoh arm does, and produces the next state, but publishes nothing) and a null cautery line. Its cycle
CPU time is printed with and without the arm link's share (the encode, building the next state), so that
the executor's own per-cycle cost is measured without the wire and without the mock process. Beside it, the
command encoding alone: rosbags (``encode(joint_position_command(q))``, what ``ZenohArm`` does today) and the
fixed layout (``hardware.lbr_codec`` when present, else a CDR header + 7 float64 ``struct`` written here),
checked byte for byte against it.

Targets (issue 5): compute p99.9 ≤ 0.3 ms, no cycle later than 2 ms, overhead ≤ 2×. The machine this runs on
may be shared: the figures say what they measured, nothing more.

Usage: ``.venv/bin/python benchmarks/executor_loop.py [--seconds 60] [--rate 1000] [--seed 0]``
"""

from __future__ import annotations

import argparse
import gc
import os
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable

import numpy as np
from bare_calls import BarePinocchio, BareRuckig7  # benchmarks/ (the script's own directory)

from hardware import lbr_codec
from hardware.arm import ArmState, ConnectionQuality, SessionState
from hardware.cautery import CauteryMode, CauteryState
from hardware.cpu_affinity import available_cpus, control_cpu, pin_calling_thread
from hardware.cpu_latency import request_cpu_latency
from hardware.lbr_codec import encode_joint_position_command, native_codec_available
from hardware.loop_pacer import LoopPacer
from hardware.realtime import io_threads, make_thread_realtime
from hardware.ros_messages import MsgType, encode, joint_position_command
from runtime.cell import open_cell, wait_commandable
from runtime.cell_config import load_cell_config
from runtime.executor import ReferenceLimits
from runtime.executor.executor import CartesianSource, Executor, MotionOutcome, Phase
from safety import CONNECTION_GOOD, ArmSnapshot, EStopLatch, SetpointSupervisor

BOX_LO = np.array([-0.08, -0.44, 0.035])
BOX_HI = np.array([0.08, -0.33, 0.095])


def _pct(x: np.ndarray) -> tuple[float, float, float]:
    p50, p999, mx = np.percentile(x, [50.0, 99.9, 100.0])
    return float(p50), float(p999), float(mx)


def _line(name: str, seconds: np.ndarray) -> tuple[float, float]:
    p50, p999, mx = _pct(seconds * 1e6)
    print(f"  {name:<44} p50 {p50:8.1f} µs   p99.9 {p999:8.1f} µs   max {mx:9.1f} µs")
    return p50, p999


_Q_BARE = np.array([0.0, 0.7034, 0.0, -1.7907, 0.0, 0.6475, 0.0])  # [rad] where the bare Pinocchio calls run


def bare_costs(kin, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(7-DoF ruckig update with a trajectory calculation [s], sampling-only update [s], FK + Jacobian + 6×6
    DLS [s]) per call, ``n`` calls each, interleaved (:mod:`bare_calls`)."""
    otg = BareRuckig7(1e-3, rng)
    dls = BarePinocchio(kin.model, kin.tcp_id)
    t_r = np.empty(n)
    t_s = np.empty(n)
    t_p = np.empty(n)
    clock = time.perf_counter
    for k in range(n):
        t0 = clock()
        otg.new_target(k)  # a new target: computes a trajectory
        t1 = clock()
        res = otg.sample()  # same target: samples the trajectory
        t2 = clock()
        otg.restart_if_finished(res)
        dls(_Q_BARE)
        t3 = clock()
        t_r[k], t_s[k], t_p[k] = t1 - t0, t2 - t1, t3 - t2
    return t_r, t_s, t_p


def paced_bare_costs(
    kin,
    seconds: float,
    rate: float,
    priority: int | None,
    latency_us: int | None,
    cpu: int | None,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """The bare calls of :func:`bare_costs` as the loop runs its own: one Ruckig 7-DoF update with a new
    target, then one Pinocchio FK + Jacobian + 6×6 DLS, once per control period, in a thread paced by the
    loop's own :class:`hardware.loop_pacer.LoopPacer` at the loop's scheduling (SCHED_FIFO ``priority``),
    holding the CPU wake-up latency request the loop holds (``latency_us`` [µs], None: none), on the CPU
    the loop runs on (``cpu``, None: any).

    Between cycles the thread sleeps, as the control thread does, so each call starts with the caches and
    branch predictors the other threads and processes left (back to back, the same calls run hot and cost
    several times less). Returns (ruckig wall [s], pinocchio wall [s], both CPU time [s], scheduling)."""
    n = max(int(seconds * rate), 1)
    res: dict[str, object] = {}

    def run() -> None:
        res["sched"] = f"{make_thread_realtime(priority).summary()}, {pin_calling_thread(cpu).summary()}"
        with request_cpu_latency(latency_us) as latency:  # released however the thread ends
            res["latency"] = latency.result.summary()
            otg = BareRuckig7(1.0 / rate, rng)
            dls = BarePinocchio(kin.model, kin.tcp_id)
            t_r, t_p, t_c = np.empty(n), np.empty(n), np.empty(n)
            clock, cpu_clock = time.perf_counter, time.thread_time
            pacer = LoopPacer(rate, spin_s=2e-4, clock=time.monotonic)
            pacer.start()
            for k in range(n):
                pacer.wait()
                c0 = cpu_clock()
                t0 = clock()
                otg.restart_if_finished(otg.new_target(k))
                t1 = clock()
                dls(_Q_BARE)
                t2 = clock()
                t_c[k] = cpu_clock() - c0
                t_r[k], t_p[k] = t1 - t0, t2 - t1
            res["r"], res["p"], res["c"] = t_r, t_p, t_c

    th = threading.Thread(target=run, name="bare-calls-paced")
    th.start()
    th.join()
    return res["r"], res["p"], res["c"], f"{res['sched']}, {res['latency']}"  # type: ignore[return-value]


def part_costs(ex: Executor, n: int, gap_s: float = 0.0, label: str = "") -> dict[str, np.ndarray]:
    """The loop's parts in isolation: source step, supervisor check, CDR encode (no zenoh, no threads).

    With ``gap_s`` > 0 the thread sleeps that long before each iteration, as the loop does between cycles:
    on a shared machine the caches are then cold (the other jobs ran meanwhile) and the same code costs
    several times more than back to back."""
    cfg = ex.config
    sup = SetpointSupervisor(ex.urdf, ex.limits, "tcp", ex.dt)
    drive = ex.new_drive()
    q = np.array(cfg.robot.home_joints)
    R = drive.tip.pose(q)[1]
    limits = ReferenceLimits.from_control(cfg.control)
    wp = np.array([[0.05, -0.40, 0.08], [-0.05, -0.36, 0.05]])
    out = MotionOutcome(Phase.MOVE, wp[-1])
    src = CartesianSource(Phase.MOVE, drive, q, wp, ex.T_base_task, limits, R, 1e-4, 10**9, out)
    dt = ex.dt
    names = tuple(
        f"{x}{label}" for x in ("source step (reference + rate + governor)", "supervisor check", "CDR encode")
    )
    costs = {k: np.empty(n) for k in names}
    a, b, c = (costs[k] for k in names)
    clock = time.perf_counter
    t = 0.0
    for k in range(n):
        snap = ArmSnapshot(q, 4, t, connection_quality=CONNECTION_GOOD)
        if gap_s > 0.0:
            time.sleep(gap_s)
        t0 = clock()
        s = src.step(q, q)
        t1 = clock()
        v = sup.check(s.q_next, t, snap)
        t2 = clock()
        encode_joint_position_command(v.q)  # what ZenohArm.send_joint_position encodes with
        t3 = clock()
        a[k], b[k], c[k] = t1 - t0, t2 - t1, t3 - t2
        q = np.array(v.q)
        t += dt
    return costs


class LoopbackArm:
    """An in-process arm for the benchmark: tracks perfectly; each command is CDR-encoded (with
    ``hardware.lbr_codec``, as ``ZenohArm.send_joint_position`` does) and becomes the next state; nothing is
    published. The thread CPU time spent in the link (``latest_state`` + ``send_joint_position``) is recorded
    per cycle."""

    def __init__(self, q0: np.ndarray) -> None:
        self._state = self._make(np.array(q0, dtype=np.float64))
        self.link_cpu: list[int] = []  # [ns] per cycle (one latest_state call starts a cycle)

    @staticmethod
    def _make(q: np.ndarray) -> ArmState:
        return ArmState(
            q=q,
            q_commanded=q,
            session_state=SessionState.COMMANDING_ACTIVE,
            connection_quality=ConnectionQuality.EXCELLENT,
            sample_time=1e-3,
            stamp=time.time(),
            received=time.monotonic(),
        )

    def latest_state(self) -> ArmState:
        t0 = time.thread_time_ns()
        state = self._state
        self.link_cpu.append(time.thread_time_ns() - t0)
        return state

    def wait_for_state(self, timeout_s: float = 1.0) -> ArmState:
        """The next state: this arm tracks perfectly and answers at once (a fresh sample at the same joints)."""
        self._state = self._make(np.array(self._state.q, dtype=np.float64))
        return self._state

    def send_joint_position(self, q: np.ndarray) -> None:
        t0 = time.thread_time_ns()
        encode_joint_position_command(np.asarray(q, dtype=np.float64))
        self._state = self._make(np.array(q, dtype=np.float64))
        if self.link_cpu:
            self.link_cpu[-1] += time.thread_time_ns() - t0


class TimedArm:
    """The cell's arm link, unchanged, with the loop thread's CPU time in ``send_joint_position`` (the CDR
    encode and the zenoh put) recorded per call [ns], and the wall time of that call and of
    ``latest_state`` (to tell a stall inside the link from one elsewhere in the cycle); everything else is
    delegated."""

    def __init__(self, arm) -> None:
        self._arm = arm
        self.send_cpu: list[int] = []
        self.send_wall: list[int] = []
        self.read_wall: list[int] = []

    def __getattr__(self, name: str):
        return getattr(self._arm, name)

    def latest_state(self) -> ArmState | None:
        w0 = time.perf_counter_ns()
        try:
            return self._arm.latest_state()
        finally:
            self.read_wall.append(time.perf_counter_ns() - w0)

    def send_joint_position(self, q: np.ndarray) -> None:
        t0 = time.thread_time_ns()
        w0 = time.perf_counter_ns()
        try:
            self._arm.send_joint_position(q)
        finally:
            self.send_wall.append(time.perf_counter_ns() - w0)
            self.send_cpu.append(time.thread_time_ns() - t0)


class NullCautery:
    """A cautery line that records nothing (no cut in this benchmark)."""

    def enable(self, mode: CauteryMode = CauteryMode.CUT) -> None:
        pass

    def disable(self) -> None:
        pass

    def state(self) -> CauteryState:
        return CauteryState(False, CauteryMode.CUT, time.monotonic())


def inprocess_loop(
    cell_parts: tuple, seconds: float, rate: float, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    """The executor's loop against :class:`LoopbackArm` for ``seconds``: per-cycle CPU time [s], with and
    without the arm link's share, and the wall compute time [s]."""
    kinematics, urdf, T_base_task, config = cell_parts
    arm = LoopbackArm(np.array(config.robot.home_joints))
    ex = Executor(
        arm,
        NullCautery(),
        kinematics,
        urdf,
        T_base_task,
        config,
        estop=EStopLatch(),
        preflight=False,
        rate_hz=rate,
    )
    moves = 0
    t_end = time.monotonic() + seconds
    with ex:
        while time.monotonic() < t_end:
            res = ex.move_to(rng.uniform(BOX_LO, BOX_HI))
            moves += 1
            if res.status.value != "done":
                print(f"    in-process motion {moves}: {res.status.value}: {res.message[:120]}")
                break
        cpu = ex.loop.cpu_times()
        wall = ex.loop.compute_times()
        fast = getattr(ex.supervisor, "fast_accepts", 0)
        print(f"    supervisor: {ex.supervisor.accepted_count} setpoints accepted, {fast} by its fused pass")
    n = min(cpu.size, len(arm.link_cpu))
    link = np.array(arm.link_cpu[:n], dtype=np.float64) * 1e-9
    return {"cpu": cpu[:n], "link": link, "own": cpu[:n] - link, "wall": wall[:n], "moves": np.array([moves])}


_CDR_HEADER = b"\x00\x01\x00\x00"  # CDR little-endian encapsulation, options 0
_JOINT_COMMAND = struct.Struct("<4s7d")


def _fixed_layout_encoder() -> tuple[str, Callable[[np.ndarray], bytes]]:
    """``hardware.lbr_codec.encode_joint_position_command`` when the repository has it, else the same layout
    written here (CDR header + struct of 7 float64)."""
    try:
        from hardware.lbr_codec import encode_joint_position_command
    except ImportError:
        return "preencoded CDR header + struct 7 float64", lambda q: _JOINT_COMMAND.pack(
            _CDR_HEADER, *q.tolist()
        )
    return "hardware.lbr_codec.encode_joint_position_command", encode_joint_position_command


def encoding_costs(n: int, rng: np.random.Generator) -> tuple[str, np.ndarray, np.ndarray, bool]:
    """(name of the fixed-layout encoder, rosbags encode [s], fixed-layout encode [s], byte-identical on every
    call)."""
    name, fixed = _fixed_layout_encoder()
    t_r = np.empty(n)
    t_s = np.empty(n)
    same = True
    clock = time.perf_counter
    for k in range(n):
        q = rng.uniform(-2.0, 2.0, 7)
        t0 = clock()
        a = encode(MsgType.LBR_JOINT_POSITION_COMMAND, joint_position_command(q))
        t1 = clock()
        b = fixed(q)
        t2 = clock()
        same = same and a == b
        t_r[k], t_s[k] = t1 - t0, t2 - t1
    return name, t_r, t_s, same


STALL_S = 2e-4
"""[s] a sampler's wake-up later than this is a stall. A machine stall longer than a period plus this delays
at least one wake-up of a 1 ms grid by more than this, so every loop period over 2 ms that the machine
caused overlaps a stall of the witness on the loop's CPU; the witnesses' own p99.9 lateness is ≈ 0.05-0.1 ms."""

_SAMPLER = """
import signal
stop = []
signal.signal(signal.SIGTERM, lambda *_: stop.append(1))  # the benchmark's loop has ended: report (set first)
import os, sys, time
from hardware.realtime import make_thread_realtime  # what the control thread uses
period, seconds, fifo, cpu = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
stall = float(sys.argv[5])
policy = make_thread_realtime(fifo or None).summary()
if cpu >= 0:
    os.sched_setaffinity(0, {cpu})
    policy += f", pinned to CPU {cpu}"
late = []
stalls = []  # (deadline, wake) of every wake-up later than `stall`, on the system-wide CLOCK_MONOTONIC
t0 = time.monotonic(); k = 0
while True:
    k += 1
    deadline = t0 + k * period
    now = time.monotonic()
    if now - t0 > seconds or stop:
        break
    if deadline > now:
        time.sleep(deadline - now)
    wake = time.monotonic()
    late.append(wake - deadline)
    if wake - deadline > stall and len(stalls) < 20000:  # (a minute's run had at most ~60 per witness)
        stalls.append(f"{deadline!r}:{wake!r}")
    if wake - deadline > period:  # skip to the grid point after the stall
        k = int((wake - t0) // period)
late.sort()
n = len(late)
print(n, late[n // 2], late[min(n - 1, int(n * 0.999))], late[-1], sum(x > 2e-3 for x in late))
print(policy)
print(" ".join(stalls))
"""


def start_sampler(
    seconds: float, fifo_priority: int | None = None, period: float = 1e-3, cpu: int | None = None
) -> subprocess.Popen[str]:
    """An independent process that only sleeps to a 1 ms grid and records how late it wakes: a stall it sees
    too is the machine's (the VM, the host), not the loop's. With ``fifo_priority`` it runs at SCHED_FIFO
    (the policy the control thread asks for): what is left then is what no priority can remove. With ``cpu``
    it runs on that CPU only: a hypervisor that stops one virtual CPU stops only what runs on it, so only a
    witness on each CPU sees every such stall."""
    return subprocess.Popen(
        [sys.executable, "-c", _SAMPLER, str(period), str(seconds), str(fifo_priority or 0)]
        + [str(-1 if cpu is None else cpu), repr(STALL_S)],
        stdout=subprocess.PIPE,
        text=True,
    )


def sampler_line(proc: subprocess.Popen[str]) -> tuple[str, np.ndarray]:
    """Ends the sampler (SIGTERM: it reports and exits) and returns (its summary line, its stalls: (deadline,
    wake) [s, CLOCK_MONOTONIC] of every wake-up later than :data:`STALL_S`, shape (N, 2))."""
    proc.terminate()
    out, _ = proc.communicate(timeout=60)
    none = np.zeros((0, 2))
    try:
        first, policy, stalls = (out.rstrip("\n") + "\n").split("\n", 2)
        n, p50, p999, mx, over = first.split()
        pairs = [tuple(map(float, x.split(":"))) for x in stalls.split()]
    except ValueError:
        return f"independent sampler: no result ({out!r})", none
    return (
        f"independent sampler (own process, {policy}, sleeps to a 1 ms grid): {n} wake-ups, late p50 "
        f"{float(p50) * 1e3:.3f} ms, p99.9 {float(p999) * 1e3:.3f} ms, max {float(mx) * 1e3:.3f} ms; "
        f"{over} wake-ups later than 2 ms",
        np.array(pairs, dtype=np.float64).reshape(-1, 2),
    )


def steal_seconds() -> float:
    """Time the hypervisor ran something else while this VM's CPUs had work, summed over the CPUs, since
    boot [s] (``/proc/stat``, 'cpu' line, 8th value; 0 where the kernel does not account it)."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return float(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def thread_cpu_seconds() -> dict[int, tuple[str, float]]:
    """{thread id: (name, time on a CPU since it started [s])} for this process's I/O threads (the ones the
    loop raises: ``hardware.realtime.io_threads``), from ``/proc/self/task/<tid>/schedstat``."""
    out: dict[int, tuple[str, float]] = {}
    for tid, name in io_threads().items():
        try:
            with open(f"/proc/self/task/{tid}/schedstat") as f:
                out[tid] = (name, int(f.read().split()[0]) * 1e-9)
        except (OSError, IndexError, ValueError):
            pass
    return out


def long_periods_vs_stalls(
    wakes: np.ndarray, periods: np.ndarray, stalls: np.ndarray, bound: float
) -> tuple[int, int, np.ndarray]:
    """Which of the loop's periods longer than ``bound`` [s] overlap a stall of an independent sampler.

    A period k spans (wake_k − period_k, wake_k]; a sampler stall spans (deadline, late wake]; both on the
    system-wide CLOCK_MONOTONIC [s]. Args: ``wakes``, ``periods`` shape (N,); ``stalls`` shape (M, 2).
    Returns (long periods, of them overlapping a stall, the indices of those overlapping none, shape (K,)).
    """
    long_ = np.flatnonzero(periods > bound)
    shared = 0
    own: list[int] = []
    for k in long_:
        a, b = wakes[k] - periods[k], wakes[k]
        if stalls.size and bool(np.any((stalls[:, 0] < b) & (stalls[:, 1] > a))):
            shared += 1
        else:
            own.append(int(k))
    return int(long_.size), shared, np.array(own, dtype=np.int64)


class CollectionTimes:
    """The cyclic collector's runs in this process, (start, end) [s, CLOCK_MONOTONIC] (``gc.callbacks``): a
    collection holds the interpreter lock throughout, so a loop cycle that wants it waits."""

    def __init__(self) -> None:
        self.spans: list[tuple[float, float, int]] = []
        self._start = 0.0

    def __call__(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._start = time.monotonic()
        else:
            self.spans.append((self._start, time.monotonic(), int(info.get("generation", -1))))


def rearm(cell) -> None:
    """Re-arm the mock KUKA (its own command watchdog ends the commanding session when this process stalls
    for longer than 0.1 s) and wait until it commands again."""
    from hardware.ros_messages import header, new
    from hardware.wire_keys import ProjectTopic
    from runtime.cell import CellError

    msg = new(MsgType.SIM_CONTROL, header=header(time.time()), action="rearm")
    cell.session.put(cell.keys.project(ProjectTopic.SIM_CONTROL), encode(MsgType.SIM_CONTROL, msg))
    time.sleep(0.05)
    try:
        wait_commandable(cell.arm, timeout_s=5.0)
    except CellError as e:
        print(f"    the mock did not re-arm: {e}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, help="how long the loop streams [s]")
    ap.add_argument("--rate", type=float, default=1000.0, help="control rate [Hz]")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--bare-calls", type=int, default=20000, help="calls of each bare function per pass")
    ap.add_argument(
        "--paced-seconds",
        type=float,
        default=10.0,
        help="the bare calls paced at --rate, half before and half after the loop [s]",
    )
    ap.add_argument(
        "--inproc-seconds", type=float, default=10.0, help="in-process loop duration [s] (0: skip)"
    )
    ap.add_argument(
        "--skip-wire", action="store_true", help="skip the loop against the mock (in-process only)"
    )
    ap.add_argument(
        "--realtime-priority",
        default="config",
        help="SCHED_FIFO priority of the control thread: 'config' (the cell's control.realtime_priority), "
        "an int 1..99, or 'none' (default policy)",
    )
    ap.add_argument(
        "--io-thread-priority",
        default="config",
        help="SCHED_FIFO priority of the process's I/O threads (zenoh's, the cautery keep-alive) while the loop "
        "runs: 'config' (the cell's "
        "control.io_thread_priority), an int below the control thread's, or 'none' (left at their own policy)",
    )
    ap.add_argument(
        "--cpu-latency",
        default="config",
        help="the CPUs' wake-up latency limit [µs] held while the loop (and the paced bare calls) run: 'config' "
        "(the cell's control.cpu_latency_us), an int >= 0, or 'none' (idle states left alone): the A/B of it",
    )
    ap.add_argument(
        "--cpu",
        default="config",
        help="the CPU of the control thread (and of the paced bare calls; the mock KUKA on the others): 'config' "
        "(the cell's control.cpu), an int, 'last', or 'none' (any CPU, the mock too): the A/B of it",
    )
    ap.add_argument(
        "--python-codec",
        action="store_true",
        help="decode the arm's state and encode its command in Python only (lbr_codec without hardware._lbr_wire): "
        "the A/B of the compiled codec",
    )
    args = ap.parse_args()
    if args.python_codec:
        lbr_codec._native_decode = None
        lbr_codec._native_encode = None

    rng = np.random.default_rng(args.seed)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    control: dict[str, object] = {"rate_hz": args.rate}
    if args.realtime_priority != "config":
        control["realtime_priority"] = None if args.realtime_priority == "none" else int(args.realtime_priority)
    if args.io_thread_priority != "config":
        control["io_thread_priority"] = None if args.io_thread_priority == "none" else int(args.io_thread_priority)
    if args.cpu != "config":
        control["cpu"] = None if args.cpu == "none" else ("last" if args.cpu == "last" else int(args.cpu))
    if args.cpu_latency != "config":
        control["cpu_latency_us"] = None if args.cpu_latency == "none" else int(args.cpu_latency)
    cfg = load_cell_config("sim").with_overrides(zenoh={"connect": [f"tcp/127.0.0.1:{port}"]}, control=control)
    rt_priority = cfg.control.realtime_priority
    latency_us = cfg.control.cpu_latency_us
    loop_cpu = control_cpu(cfg.control.cpu, available_cpus())
    moves = 0
    statuses: dict[str, int] = {}
    stops: list[str] = []
    computes: list[np.ndarray] = []
    cpus: list[np.ndarray] = []
    periods: list[np.ndarray] = []
    wakes: list[np.ndarray] = []
    misses = skipped = over = 0
    latest_wake = 0.0
    gil_waits: list[np.ndarray] = []
    parts: dict[str, np.ndarray] = {}
    sends: list[np.ndarray] = []
    send_walls: list[np.ndarray] = []
    read_walls: list[np.ndarray] = []
    natives: list[str] = []
    scheduling: list[str] = []
    io_scheduling: list[str] = []
    cpu_latency: list[str] = []
    cpu_affinity: list[str] = []
    mock_cpus = "?"
    load_wire = os.getloadavg()
    collections = CollectionTimes()
    gc.callbacks.append(collections)
    with open_cell(cfg, spawn_mock=True) as cell:
        if cell.mock_process is None:
            raise SystemExit(f"something else answers on port {port}: refusing to benchmark against it")
        wait_commandable(cell.arm)
        if hasattr(os, "sched_getaffinity"):
            mock_cpus = str(sorted(os.sched_getaffinity(cell.mock_process.pid)))
        cell_parts = (cell.kinematics, cell.urdf, cell.frames.T_base_task, cell.config)
        r1, s1, p1 = bare_costs(cell.kinematics, args.bare_calls, rng)
        paced_as_loop = (args.paced_seconds / 2, args.rate, rt_priority, latency_us, loop_cpu, rng)
        paced = [paced_bare_costs(cell.kinematics, *paced_as_loop)]
        t_end = time.monotonic() + (0.0 if args.skip_wire else args.seconds)
        sampler = None if args.skip_wire else start_sampler(args.seconds + 60.0)
        rt_sampler = None if args.skip_wire or rt_priority is None else start_sampler(args.seconds + 60.0, rt_priority)
        # one witness per CPU, above the loop's priority: nothing in this VM but the kernel delays it, so a
        # stall it sees is the machine's (a stopped virtual CPU, the host), on that CPU
        w_priority = min((rt_priority or 0) + 1, 99)
        cpus_here = sorted(os.sched_getaffinity(0))
        witnesses = [] if args.skip_wire else [start_sampler(args.seconds + 60.0, w_priority, cpu=c) for c in cpus_here]
        steal0 = steal_seconds()
        io_cpu0, io_t0 = thread_cpu_seconds(), time.monotonic()
        while time.monotonic() < t_end:
            # one executor until a safeguard stops it; then a fresh one (after re-arming the mock)
            timed = TimedArm(cell.arm)
            ex = Executor.from_cell(cell, arm=timed, preflight=False)  # type: ignore[arg-type]
            with ex:
                if not natives:
                    rate = "yes" if ex.native else "NO (the log warning says why)"
                    natives.append(f"rate kernel {rate}; supervisor kernel {getattr(ex.supervisor, 'native', '?')}")
                if not parts:
                    parts = part_costs(ex, min(args.bare_calls, 5000), 0.0, ", back to back")
                    parts.update(part_costs(ex, min(args.bare_calls, 2000), 7e-4, ", 0.7 ms sleep before"))
                while time.monotonic() < t_end:
                    res = ex.move_to(rng.uniform(BOX_LO, BOX_HI))
                    moves += 1
                    statuses[res.status.value] = statuses.get(res.status.value, 0) + 1
                    if res.status.value != "done":
                        stops.append(f"motion {moves}: {res.status.value}: {res.message}")
                        break
            tm = ex.loop.timing()
            scheduling.append(tm.scheduling)
            io_scheduling.append(tm.io_scheduling)
            cpu_latency.append(tm.cpu_latency)
            cpu_affinity.append(tm.cpu_affinity)
            computes.append(ex.loop.compute_times())
            cpu_ex = ex.loop.cpu_times()
            cpus.append(cpu_ex)
            m = min(cpu_ex.size, len(timed.send_cpu))
            sends.append(np.array(timed.send_cpu[-m:], dtype=np.float64) * 1e-9 if m else np.zeros(0))
            send_walls.append(np.array(timed.send_wall, dtype=np.float64) * 1e-9)
            read_walls.append(np.array(timed.read_wall, dtype=np.float64) * 1e-9)
            periods.append(ex.loop.period_times())
            wakes.append(ex.loop.wake_times())
            gil_waits.append(ex.loop.gil_wait_times())
            misses, skipped, over = misses + tm.missed, skipped + tm.skipped, over + tm.over_budget
            latest_wake = max(latest_wake, tm.lateness_max)
            if time.monotonic() < t_end:
                rearm(cell)
        load_wire = os.getloadavg()
        stolen = steal_seconds() - steal0
        io_cpu1, io_span = thread_cpu_seconds(), time.monotonic() - io_t0
        sampled, stalls = ("", np.zeros((0, 2))) if sampler is None else sampler_line(sampler)
        rt_sampled, rt_stalls = ("", np.zeros((0, 2))) if rt_sampler is None else sampler_line(rt_sampler)
        witnessed = [sampler_line(w) for w in witnesses]
        r2, s2, p2 = bare_costs(cell.kinematics, args.bare_calls, rng)
        paced.append(paced_bare_costs(cell.kinematics, *paced_as_loop))
    inproc: dict[str, np.ndarray] = {}
    if args.inproc_seconds > 0.0:
        inproc = inprocess_loop(cell_parts, args.inproc_seconds, args.rate, rng)
    load_inproc = os.getloadavg()
    enc_name, enc_r, enc_s, enc_same = encoding_costs(min(args.bare_calls, 5000), rng)

    rr = np.concatenate([r1, r2])
    pp = np.concatenate([p1, p2])
    r50, r999 = float(np.percentile(rr, 50)) * 1e6, float(np.percentile(rr, 99.9)) * 1e6
    q50, q999 = float(np.percentile(pp, 50)) * 1e6, float(np.percentile(pp, 99.9)) * 1e6
    ms = 1e3
    print(
        f"machine: {os.cpu_count()} cores, shared; load average (1 / 5 min) {load_wire[0]:.2f} / {load_wire[1]:.2f}"
    )
    print("bare calls (same process, before | after the loop):")
    _line("ruckig 7-DoF update, new target (before)", r1)
    _line("ruckig 7-DoF update, new target (after)", r2)
    _line("ruckig 7-DoF update, sampling only", np.concatenate([s1, s2]))
    _line("pinocchio FK + J + 6x6 DLS (before)", p1)
    _line("pinocchio FK + J + 6x6 DLS (after)", p2)
    pr = np.concatenate([x[0] for x in paced])
    pq = np.concatenate([x[1] for x in paced])
    pc = np.concatenate([x[2] for x in paced])
    print(
        f"bare calls paced like the loop (one ruckig + one pinocchio per {1e3 / args.rate:g} ms period, "
        f"{pr.size} periods, {paced[0][3]}, mock running):"
    )
    _line("ruckig 7-DoF update, new target, paced", pr)
    _line("pinocchio FK + J + 6x6 DLS, paced", pq)
    pw50, pw999 = _line("both (wall), paced", pr + pq)
    pc50, pc999 = _line("both (thread CPU time), paced", pc)
    if computes:
        compute = np.concatenate(computes)
        cpu = np.concatenate(cpus)
        period = np.concatenate(periods)
        print(f"executor loop at {args.rate:g} Hz for {args.seconds:g} s against the mock KUKA subprocess")
        print(f"  motions: {moves} ({statuses}); each stop below was a safeguard firing (first 8 shown):")
        for line in stops[:8]:
            print(f"    {line[:160]}")
        print("  loop (every cycle, wake → end of work):")
        codec = "compiled (hardware._lbr_wire)" if native_codec_available() else "Python (lbr_codec)"
        print(f"  compiled kernels: {natives[0] if natives else '?'}; the arm link's codec: {codec}")
        print(f"  control thread scheduling: {'; '.join(sorted(set(scheduling))) or '?'}")
        io_line = "; ".join(sorted(set(io_scheduling))) or "?"
        print(f"  I/O threads (zenoh's, the cautery keep-alive) while it ran: {io_line}")
        print(f"  CPU idle states while it ran: {'; '.join(sorted(set(cpu_latency))) or '?'}")
        print(f"  control thread {'; '.join(sorted(set(cpu_affinity))) or '?'}; the mock KUKA on CPUs {mock_cpus}")
        io_used = sorted(
            ((v[1] - io_cpu0.get(t, (v[0], 0.0))[1], v[0]) for t, v in io_cpu1.items()), reverse=True
        )
        if io_used and io_span > 0:
            print(
                f"    their CPU time over the {io_span:.0f} s: {sum(u for u, _ in io_used) / io_span * 100:.1f} % of "
                f"one CPU in all, the busiest {', '.join(f'{n} {u / io_span * 100:.1f} %' for u, n in io_used[:3])}"
            )
        lp50, lp999 = _line("compute (wall time)", compute)
        cp50, cp999 = _line("compute (loop thread CPU time)", cpu)
        send = np.concatenate(sends) if sends else np.zeros(0)
        if send.size:
            _line("  of which send (CDR encode + zenoh put), CPU", send)
            m = min(send.size, cpu.size)
            own = cpu[-m:] - send[-m:]
            op50, op999 = _line("  the loop without the send, CPU", own)
        if send_walls:
            sw = np.concatenate(send_walls)
            rw = np.concatenate(read_walls)
            _line("  send, wall time", sw)
            _line("  state read (latest_state), wall time", rw)
            slow_c = int(np.count_nonzero(compute > 1.0 / args.rate))
            waited = int(np.count_nonzero(compute - cpu > 0.5 / args.rate))
            print(
                f"    cycles whose work took over one period (wall): {slow_c}; sends over half a period (wall): "
                f"{int(np.count_nonzero(sw > 0.5 / args.rate))}; state reads over half a period (wall): "
                f"{int(np.count_nonzero(rw > 0.5 / args.rate))}; cycles with wall − CPU over half a period "
                f"(waiting: GIL, a lock, or off the CPU): {waited}"
            )
        jit = np.abs(period - 1.0 / args.rate)
        print(
            f"  period p50 {np.percentile(period, 50) * ms:.3f} ms   p99 "
            f"{np.percentile(period, 99) * ms:.3f} ms   max {period.max() * ms:.3f} ms;  jitter "
            f"|period − {1e3 / args.rate:.3f} ms| p99 "
            f"{np.percentile(jit, 99) * ms:.3f} ms   max {jit.max() * ms:.3f} ms"
        )
        print(
            f"  cycles {len(compute)}; deadline misses {misses} (late > half a period), skipped deadlines "
            f"{skipped}; work over one period {over}; latest wake {latest_wake * ms:.3f} ms"
        )
        gw = np.concatenate(gil_waits) if gil_waits else np.zeros(0)
        gw = gw[~np.isnan(gw)]
        if gw.size:
            g50, g999 = (float(x) * 1e6 for x in np.percentile(gw, [50.0, 99.9]))
            print(
                f"  GIL wait after the kernel woke the loop (hardware._precise_sleep): p50 {g50:.1f} µs   p99.9 "
                f"{g999:.1f} µs   max {gw.max() * 1e6:.1f} µs; over 0.2 ms: {int(np.count_nonzero(gw > 2e-4))}, "
                f"over 0.5 ms: {int(np.count_nonzero(gw > 5e-4))} of {gw.size} cycles"
            )
        else:
            print("  GIL wait after the kernel woke the loop: not measured (hardware._precise_sleep not built)")
        print(f"  {sampled}")
        if rt_sampled:
            print(f"  {rt_sampled}")
        print(
            f"  steal time (the hypervisor ran other guests) during the loop, all {os.cpu_count()} CPUs: "
            f"{stolen * ms:.0f} ms"
        )
        for line, _ in witnessed:
            print(f"  witness: {line}")
        w_stalls = np.concatenate([x for _, x in witnessed]) if witnessed else np.zeros((0, 2))
        all_wakes = np.concatenate(wakes)
        bound = 2.0 / args.rate
        n_long, n_shared, own = long_periods_vs_stalls(all_wakes, period, w_stalls, bound)
        own_max = float(period[own].max()) if own.size else 0.0
        # the loop's CPU is not recorded: a stall of the witness on the other CPU overlaps a loop period by
        # chance at about this rate (each pair whose intervals could meet, over the run's span)
        long_len = period[period > bound]
        span = float(all_wakes.max() - all_wakes.min()) if all_wakes.size else 0.0
        stall_len = w_stalls[:, 1] - w_stalls[:, 0] if w_stalls.size else np.zeros(0)
        chance = (len(stall_len) * long_len.sum() + long_len.size * stall_len.sum()) / span if span > 0 else 0.0
        per_cpu = [long_periods_vs_stalls(all_wakes, period, x, bound)[1] for _, x in witnessed]
        print(
            f"  periods over {2e3 / args.rate:g} ms: {n_long}; of them while a per-CPU witness (SCHED_FIFO "
            f"{w_priority}) was stalled too (woke > {STALL_S * ms:g} ms late; {len(w_stalls)} such stalls in the run): "
            f"{n_shared} (by CPU: {per_cpu}; ≈ {chance:.2f} such overlaps expected by chance); longest period with "
            f"no witness stalled: {own_max * ms:.3f} ms"
        )
        if own.size > 20:
            print(f"    (the first 20 of {own.size} shown)")
        for k in own[:20]:  # where such a period went: the previous cycle's work, or the wake after it
            prev = k - 1 if k > 0 else k
            a_, b_ = all_wakes[k] - period[k], all_wakes[k]
            gcs = [f"gen {g} {(e - s) * ms:.2f} ms" for s, e, g in collections.spans if s < b_ and e > a_]
            print(
                f"    period {period[k] * ms:.3f} ms (cycle {k}): the cycle before worked {compute[prev] * ms:.3f} ms "
                f"wall / {cpu[prev] * ms:.3f} ms CPU; its end to this wake {(period[k] - compute[prev]) * ms:.3f} ms; "
                f"collections in this process during it: {', '.join(gcs) or 'none'}"
            )
        n_gc = len(collections.spans)
        gc_max = max((e - s for s, e, _ in collections.spans), default=0.0)
        print(f"  cyclic collections in this process during the run: {n_gc}, longest {gc_max * ms:.2f} ms")
        print("  the loop's parts in isolation (no zenoh, no threads; wall time):")
        for name, x in parts.items():
            _line(name, x)
        print(
            f"  overhead ratio loop / (ruckig + pinocchio): wall p50 {lp50 / (r50 + q50):.2f}x, p99.9 "
            f"{lp999 / (r999 + q999):.2f}x;  CPU p50 {cp50 / (r50 + q50):.2f}x, "
            f"p99.9 {cp999 / (r999 + q999):.2f}x"
        )
        print("  targets:")
        print(
            f"    compute p99.9 <= 0.3 ms: wall {'met' if lp999 <= 300.0 else 'NOT met'} ({lp999 / 1e3:.3f} ms), "
            f"CPU {'met' if cp999 <= 300.0 else 'NOT met'} ({cp999 / 1e3:.3f} ms)"
        )
        late = max(float(period.max()), 1.0 / args.rate + latest_wake)
        print(
            f"    no cycle later than 2 ms: {'met' if late <= 2e-3 else 'NOT met'} "
            f"(longest period {late * ms:.3f} ms)"
        )
        print(
            f"    overhead <= 2x (p50), against the bare calls back to back: "
            f"{'met' if lp50 <= 2 * (r50 + q50) else 'NOT met'} (wall {lp50 / (r50 + q50):.2f}x, send included)"
        )
        print(
            f"    overhead <= 2x (p50), against the bare calls paced like the loop: "
            f"{'met' if lp50 <= 2 * pw50 else 'NOT met'} (wall {lp50 / pw50:.2f}x, CPU {cp50 / pc50:.2f}x; "
            f"send included; p99.9 wall {lp999 / pw999:.2f}x)"
        )
        if send.size:
            print(
                f"    without the zenoh send (CPU): p50 {op50 / (r50 + q50):.2f}x the bare calls, p99.9 "
                f"{op999 / 1e3:.3f} ms"
            )
    if inproc:
        print(
            f"in-process loop at {args.rate:g} Hz for {args.inproc_seconds:g} s (loopback arm, no zenoh, no mock "
            f"process; {int(inproc['moves'][0])} motions; load {load_inproc[0]:.2f}):"
        )
        _line("compute (wall time)", inproc["wall"])
        i50, i999 = _line("compute (loop thread CPU time)", inproc["cpu"])
        _line("  of which the arm link (CDR encode, state)", inproc["link"])
        o50, o999 = _line("  the executor's own (CPU minus link)", inproc["own"])
        print(
            f"  overhead ratio / (ruckig + pinocchio): CPU p50 {i50 / (r50 + q50):.2f}x, p99.9 "
            f"{i999 / (r999 + q999):.2f}x;  own p50 {o50 / (r50 + q50):.2f}x, p99.9 {o999 / (r999 + q999):.2f}x"
        )
    print("joint command encoding (LBRJointPositionCommand, 60 bytes):")
    _line("rosbags encode(joint_position_command(q))", enc_r)
    _line(enc_name, enc_s)
    print(f"  byte-identical on every call: {enc_same}")


if __name__ == "__main__":
    main()
