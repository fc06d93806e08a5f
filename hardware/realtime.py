"""Real-time scheduling of the calling thread (Linux ``SCHED_FIFO``), best effort, with the outcome reported.

A 1 kHz loop at the default time-sharing policy waits behind every other runnable task of its core: on a
2-core machine that shares them with the mock KUKA process and zenoh's threads, an independent process that
only sleeps to a 1 ms grid woke more than 2 ms late 20 times in 40 s at the default policy, and once at
``SCHED_FIFO`` priority 50 in the same run (``benchmarks/executor_loop.py`` prints both). lbr_fri_ros2_stack's
controller manager runs its update thread at ``SCHED_FIFO`` 50 for the same reason.

:func:`make_thread_realtime` asks the kernel for ``SCHED_FIFO`` at a priority for the *calling thread* only
(Linux: ``sched_setscheduler(0, ...)`` acts on the calling thread, not the process). When that is refused
(no ``CAP_SYS_NICE``, an ``RLIMIT_RTPRIO`` of 0, a container without real-time bandwidth) or not available
(not Linux), the thread keeps its policy and the result says why: the caller logs it. That is a choice of
availability over timing, not over safety — the loop's deadline counter and the supervisor's arm-state
watchdog stop the arm on late cycles whatever the policy. A ``SCHED_FIFO`` thread that never slept would
starve its core; the control loop sleeps between cycles, and the kernel's real-time throttling
(``/proc/sys/kernel/sched_rt_runtime_us``, 95 % by default) bounds it regardless.

A real-time loop in Python is still held up by the interpreter lock (GIL): after the kernel wakes it, it
waits for whichever thread of the process holds the lock, and a default-policy thread that the kernel
preempted while holding it (for the mock KUKA, the camera, anything else runnable) keeps it for as long as it
stays off the CPU — a priority inversion that no priority of the loop's own removes (measured:
``hardware.loop_pacer.CycleTiming.gil_wait``). :func:`raise_threads` puts *other* threads at ``SCHED_FIFO``
below the loop and :func:`zenoh_threads` names the ones that take the lock all the time while a cell streams:
zenoh's runtime threads and zenoh-python's callback threads, each woken by a message, each short. The control
loop raises them while it runs and puts them back when it ends (``LoopSettings.io_thread_priority``), with
the threads marked by :func:`mark_io_thread`: short, mostly sleeping helper threads that hold a lock the loop
also takes or that must run on time (the cautery link's keep-alive: its repeats and the lease's off), so
that one preempted while holding it cannot keep the loop waiting either. :func:`io_threads` lists both; the
loop reads the set once, when it starts (a thread started or marked later is not raised by that loop).
"""

from __future__ import annotations

import os
import re
import threading
import weakref
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum

from hardware.errors import HardwareError
from hardware.value_checks import integer

__all__ = [
    "RealtimeStatus",
    "RealtimeResult",
    "RaisedThreads",
    "fifo_priority_range",
    "make_thread_realtime",
    "raise_threads",
    "zenoh_threads",
    "mark_io_thread",
    "io_threads",
    "ZENOH_RUNTIME_THREADS",
    "ZENOH_CALLBACK_THREAD",
]

_LINUX_FIFO_RANGE = (1, 99)
# zenoh's runtime threads, by the name the kernel shows (/proc/self/task/*/comm): its tokio runtimes "app",
# "net", "rx", "tx", "acc", each thread named "<runtime>-<index>" (zenoh 1.x: zenoh-runtime's ZRuntime names)
ZENOH_RUNTIME_THREADS = ("app", "net", "rx", "tx", "acc")
_ZENOH_RUNTIME_NAME = re.compile(rf"(?:{'|'.join(ZENOH_RUNTIME_THREADS)})-\d+")
# zenoh-python runs each Python callback on a thread of its own, a Python thread named after its target
ZENOH_CALLBACK_THREAD = "(pyo3-closure)"


class RealtimeStatus(str, Enum):
    """Outcome of a request for real-time scheduling."""

    APPLIED = "applied"
    """The calling thread now runs at ``SCHED_FIFO`` with the requested priority."""
    NOT_PERMITTED = "not_permitted"
    """The kernel refused (EPERM: no ``CAP_SYS_NICE`` / ``RLIMIT_RTPRIO``, no real-time bandwidth)."""
    UNSUPPORTED = "unsupported"
    """This platform has no ``SCHED_FIFO`` through ``os`` (not Linux)."""
    NOT_REQUESTED = "not_requested"
    """No priority was asked for (the thread keeps the default policy)."""


@dataclass(frozen=True)
class RealtimeResult:
    """What :func:`make_thread_realtime` did.

    Attributes:
        status: the outcome.
        priority: the requested ``SCHED_FIFO`` priority, or None when none was requested.
        detail: the kernel's refusal (errno text), "" otherwise.
    """

    status: RealtimeStatus
    priority: int | None
    detail: str = ""

    @property
    def applied(self) -> bool:
        return self.status is RealtimeStatus.APPLIED

    def summary(self) -> str:
        """One line for the log: 'SCHED_FIFO 50' or why not."""
        if self.applied:
            return f"SCHED_FIFO {self.priority}"
        if self.status is RealtimeStatus.NOT_REQUESTED:
            return "default scheduling (no real-time priority requested)"
        return f"default scheduling: SCHED_FIFO {self.priority} {self.status.value} ({self.detail})"


def fifo_priority_range() -> tuple[int, int]:
    """The ``SCHED_FIFO`` priorities this kernel accepts, (min, max) — (1, 99) on Linux."""
    if not hasattr(os, "SCHED_FIFO"):
        return _LINUX_FIFO_RANGE
    return os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)


def make_thread_realtime(priority: int | None) -> RealtimeResult:
    """Put the calling thread at ``SCHED_FIFO`` ``priority``; never raises for a refusal, only for bad input.

    Args:
        priority: ``SCHED_FIFO`` priority within :func:`fifo_priority_range` (1..99 on Linux), or None to
            leave the thread as it is.

    Raises:
        HardwareError: ``priority`` is not an integer within the range (naming the value and the range).
    """
    if priority is None:
        return RealtimeResult(RealtimeStatus.NOT_REQUESTED, None)
    lo, hi = fifo_priority_range()
    p = integer("real-time (SCHED_FIFO) priority", priority, low=lo, high=hi)
    if not (hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_FIFO")):
        return RealtimeResult(RealtimeStatus.UNSUPPORTED, p, "os.sched_setscheduler/SCHED_FIFO not available")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(p))
    except PermissionError as e:
        return RealtimeResult(RealtimeStatus.NOT_PERMITTED, p, str(e))
    except OSError as e:  # EINVAL from a kernel without the policy; anything else the kernel says
        return RealtimeResult(RealtimeStatus.UNSUPPORTED, p, str(e))
    return RealtimeResult(RealtimeStatus.APPLIED, p)


def _start_time(tid: int) -> int | None:
    """When thread ``tid`` of this process started [clock ticks since boot] (``/proc/self/task/<tid>/stat``,
    field 22), or None when it is not a live thread of this process. A thread id is reused once its thread
    has ended; (id, start time) names one thread."""
    try:
        with open(f"/proc/self/task/{tid}/stat", encoding="utf-8") as f:
            stat = f.read()
        return int(stat[stat.rindex(")") + 2 :].split()[19])  # fields from 3 on follow the "(comm) "
    except (OSError, ValueError, IndexError):
        return None


def _thread_name(tid: int) -> str:
    try:
        with open(f"/proc/self/task/{tid}/comm", encoding="utf-8") as f:
            return f.read().strip()
    except OSError:  # the thread ended
        return ""


def zenoh_threads() -> dict[int, str]:
    """The zenoh threads of this process now: its runtime threads (kernel name ``<runtime>-<index>``, runtime
    one of :data:`ZENOH_RUNTIME_THREADS`) and zenoh-python's callback threads (Python name ending
    :data:`ZENOH_CALLBACK_THREAD`), as {thread id: name}; {} where ``/proc/self/task`` does not exist (not
    Linux). The set is read now: threads started later are not in it."""
    if not os.path.isdir("/proc/self/task"):
        return {}
    found = {
        t.native_id: t.name
        for t in threading.enumerate()
        if t.native_id is not None and t.name.endswith(ZENOH_CALLBACK_THREAD)
    }
    for entry in os.listdir("/proc/self/task"):
        tid = int(entry)
        name = _thread_name(tid)
        if tid not in found and _ZENOH_RUNTIME_NAME.fullmatch(name):
            found[tid] = name
    return found


# helper threads marked as I/O threads (mark_io_thread); weak: a thread that ended and was dropped leaves it
_marked: weakref.WeakSet[threading.Thread] = weakref.WeakSet()
_marked_lock = threading.Lock()


def mark_io_thread(thread: threading.Thread) -> None:
    """Count the started ``thread`` among :func:`io_threads`: the threads a real-time control loop raises to
    ``SCHED_FIFO`` below itself while it runs and puts back after. For short, mostly sleeping threads that
    hold a lock the loop also takes (a priority inversion otherwise: preempted at the default policy while
    holding it, they keep the loop waiting); never for a thread that computes for long (it would run above
    every default-policy thread). Marking twice is the same as once; a thread that has ended is left out.

    Raises:
        HardwareError: ``thread`` is not a started :class:`threading.Thread`.
    """
    if not isinstance(thread, threading.Thread):
        raise HardwareError(f"mark_io_thread: expected a threading.Thread, got {type(thread).__name__}")
    if thread.native_id is None:
        raise HardwareError(f"mark_io_thread: thread {thread.name!r} has not been started (no thread id yet)")
    with _marked_lock:
        _marked.add(thread)


def io_threads() -> dict[int, str]:
    """The I/O threads of this process now, {thread id: name}: :func:`zenoh_threads` and the live threads
    marked with :func:`mark_io_thread`. Read now: threads started (or marked) later are not in it."""
    found = zenoh_threads()
    with _marked_lock:
        marked = list(_marked)
    for t in marked:
        tid = t.native_id
        if tid is not None and t.is_alive():
            found.setdefault(tid, t.name)
    return found


@dataclass
class _Held:
    """One thread raised by one or more :func:`raise_threads` calls not yet restored."""

    start: int
    original: tuple[int, int]
    holders: int


# Every thread raised and not yet put back, process-wide: two loops that overlap (one closing while the next
# starts) must not record each other's SCHED_FIFO as the policy to put back.
_held: dict[int, _Held] = {}
_held_lock = threading.Lock()


@dataclass(frozen=True)
class RaisedThreads:
    """What :func:`raise_threads` did: the threads it put at ``SCHED_FIFO`` (to be put back) and the outcome.

    Attributes:
        priority: the ``SCHED_FIFO`` priority asked for.
        raised: {thread id: name} of the threads now at that priority.
        refused: {thread id: the kernel's refusal} of the threads left as they were (ended, or not permitted).
        previous: {thread id: (policy, priority)} each raised thread had before any raise, which
            :meth:`restore` puts back once no other raise holds it.
        starts: {thread id: start time} of each raised thread (tells a reused thread id apart).
    """

    priority: int
    raised: Mapping[int, str]
    refused: Mapping[int, str]
    previous: Mapping[int, tuple[int, int]]
    starts: Mapping[int, int]
    _restored: list[bool] = field(default_factory=list, repr=False, compare=False)

    def summary(self) -> str:
        """One line for the log: '9 I/O threads at SCHED_FIFO 49' (and the refusals)."""
        line = f"{len(self.raised)} I/O threads at SCHED_FIFO {self.priority}"
        if self.refused:
            line += f", {len(self.refused)} refused ({'; '.join(sorted(set(self.refused.values())))})"
        return line

    def restore(self) -> None:
        """Put every raised thread back at the policy and priority it had, once no other :func:`raise_threads`
        holds it; a thread that has ended (or whose id is now another thread's) is skipped. Idempotent; never
        raises (it runs on the loop's way out)."""
        with _held_lock:
            if self._restored:
                return
            self._restored.append(True)
            for tid, start in self.starts.items():
                held = _held.get(tid)
                if held is None or held.start != start:
                    continue
                held.holders -= 1
                if held.holders > 0:
                    continue
                del _held[tid]
                if _start_time(tid) != start:  # ended; the id may be another thread's now
                    continue
                try:
                    os.sched_setscheduler(tid, held.original[0], os.sched_param(held.original[1]))
                except OSError:
                    pass


def raise_threads(threads: Mapping[int, str], priority: int) -> RaisedThreads:
    """Put each of ``threads`` ({thread id: name}) at ``SCHED_FIFO`` ``priority``; never raises for a refusal.

    With ``SCHED_RESET_ON_FORK``: a thread one of them starts runs at the default policy, not inherited real
    time that no :meth:`RaisedThreads.restore` would put back. A thread already raised by another call not yet
    restored is held by both and put back by the last restore. A thread is named by its id and start time, so
    an id reused after its thread ended is never touched (the check and the call are not atomic: a thread
    ending and its id being reused in between, within microseconds, is not excluded).

    Args:
        threads: the threads, e.g. :func:`io_threads`; ids of threads of this process.
        priority: ``SCHED_FIFO`` priority within :func:`fifo_priority_range`.

    Raises:
        HardwareError: ``priority`` is not an integer within the range.
    """
    lo, hi = fifo_priority_range()
    p = integer("real-time (SCHED_FIFO) priority of the I/O threads", priority, low=lo, high=hi)
    raised: dict[int, str] = {}
    refused: dict[int, str] = {}
    previous: dict[int, tuple[int, int]] = {}
    starts: dict[int, int] = {}
    if not (hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_FIFO")):
        return RaisedThreads(p, {}, {t: "os.sched_setscheduler/SCHED_FIFO not available" for t in threads}, {}, {})
    policy = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
    with _held_lock:
        for tid, name in threads.items():
            start = _start_time(tid)
            if start is None:
                refused[tid] = f"{name}: not a live thread of this process"
                continue
            held = _held.get(tid)
            if held is not None and held.start != start:  # a thread that ended unrestored: its id is reused
                del _held[tid]
                held = None
            try:
                before = (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
                os.sched_setscheduler(tid, policy, os.sched_param(p))
            except OSError as e:  # ProcessLookupError: ended; PermissionError: not permitted
                refused[tid] = f"{name}: {e.strerror or e}"
                continue
            if held is None:
                held = _held[tid] = _Held(start, before, 0)
            held.holders += 1
            raised[tid] = name
            previous[tid] = held.original
            starts[tid] = start
    return RaisedThreads(p, raised, refused, previous, starts)
