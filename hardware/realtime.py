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
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from enum import Enum

from hardware.value_checks import integer

__all__ = ["RealtimeStatus", "RealtimeResult", "fifo_priority_range", "make_thread_realtime"]

_LINUX_FIFO_RANGE = (1, 99)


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
