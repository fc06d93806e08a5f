"""Which CPU the control thread runs on, and keeping the rest of a cell off it (Linux ``sched_setaffinity``).

A 1 kHz loop sleeps most of each period, and every other thread that runs on its CPU in the meantime evicts its
code and data from that CPU's caches: its next cycle starts cold. Pinning the control thread to a CPU of its
own, and the busiest other work (in the mock cell, the mock KUKA process) to the others, keeps them warm — the
usual practice for a real-time thread (with ``isolcpus`` on a control PC, the isolated CPU). Measured with
``benchmarks/executor_loop.py --seconds 30 --inproc-seconds 0 [--cpu none]`` on the 2-vCPU CI machine, six runs
with the loop on CPU 1 and the mock KUKA on CPU 0 (the first three pinned by a draft after the first motion)
against six with neither pinned, alternated: loop compute p50 38.5, 93.5, 47.0, 43.1, 44.7, 84.4 µs CPU against
81.1, 77.6, 63.4, 70.4, 64.9, 68.6 µs — lower by a third or more in four of the six, higher in two; p99.9 223,
345, 224, 185, 201, 296 µs against 384, 294, 372, 253, 218, 204 µs; deadline misses 26, 31, 29, 53, 56, 30
against 74, 46, 48, 33, 43, 40 (the tails did not clearly change).

:func:`control_cpu` resolves the configured choice (a CPU number, ``"last"``: the highest CPU this process may
use when it may use two or more, or None) against the CPUs available; :func:`pin_calling_thread` pins the
calling thread only (Linux: ``sched_setaffinity(0, ...)`` acts on the calling thread) and reports the outcome
instead of raising on a refusal — a choice of availability over timing, not over safety: the loop's deadline
counter and the supervisor's arm-state watchdog guard every cycle wherever it runs.
"""

from __future__ import annotations

import errno
import os
from collections.abc import Collection
from dataclasses import dataclass
from enum import Enum
from typing import Literal

from hardware.errors import HardwareError
from hardware.value_checks import integer

__all__ = [
    "CpuChoice",
    "AffinityStatus",
    "AffinityResult",
    "available_cpus",
    "control_cpu",
    "other_cpus",
    "rest_of_cell_cpus",
    "pin_calling_thread",
]

CpuChoice = int | Literal["last"] | None
"""A configured CPU for the control thread: a CPU number, "last" (the highest available), or None (any)."""
_MAX_CPU = 4095  # the kernel's CONFIG_NR_CPUS ceiling on x86-64 (8192 on some arm64 builds; far beyond a cell)


def available_cpus() -> frozenset[int]:
    """The CPUs the calling thread may run on now (``os.sched_getaffinity(0)``), or an empty set where that is
    not available (not Linux, or refused)."""
    if not hasattr(os, "sched_getaffinity"):
        return frozenset()
    try:
        return frozenset(os.sched_getaffinity(0))
    except OSError:  # a sandbox that refuses the call
        return frozenset()


def control_cpu(choice: CpuChoice, available: Collection[int]) -> int | None:
    """The CPU the control thread should run on, for ``choice`` among the ``available`` CPUs.

    ``None`` → None (any CPU). ``"last"`` → the highest available CPU when two or more are available (so that
    the others remain for everything else), None with one or none. A CPU number → that number (whether it is
    available is :func:`pin_calling_thread`'s to find out and report).

    Raises:
        HardwareError: ``choice`` is neither None, "last" nor an integer CPU number in [0, 4095].
    """
    if choice is None:
        return None
    if choice == "last":
        cpus = sorted(available)
        return cpus[-1] if len(cpus) >= 2 else None
    if isinstance(choice, str):
        raise HardwareError(f"control CPU must be a CPU number, 'last' or None, got {choice!r}")
    return integer("control CPU", choice, low=0, high=_MAX_CPU)


def other_cpus(cpu: int | None, available: Collection[int]) -> frozenset[int]:
    """The ``available`` CPUs without ``cpu`` — where the rest of a cell (the mock KUKA) should run; all of them
    when ``cpu`` is None or the only one."""
    rest = frozenset(available) - {cpu}
    return rest if rest else frozenset(available)


def rest_of_cell_cpus(choice: CpuChoice, available: Collection[int]) -> frozenset[int]:
    """Where the rest of a cell (the mock KUKA) runs when the control thread takes ``choice``: the ``available``
    CPUs but the control one, or an empty set — no placement — when the control thread takes none, one outside
    ``available`` (an isolcpus CPU: the others' default mask leaves it out already), or the only one.

    Raises:
        HardwareError: ``choice`` is not a CPU choice (:func:`control_cpu`).
    """
    cpu = control_cpu(choice, available)
    if cpu is None or cpu not in available or len(available) < 2:
        return frozenset()
    return other_cpus(cpu, available)


class AffinityStatus(str, Enum):
    """Outcome of a request to pin the calling thread to one CPU."""

    APPLIED = "applied"
    """The calling thread now runs on that CPU only."""
    UNAVAILABLE = "unavailable"
    """The kernel has no such CPU for this thread (EINVAL: offline, outside a container's cpuset, no such CPU)."""
    NOT_PERMITTED = "not_permitted"
    """The kernel refused (EPERM: a cpuset or sandbox that does not allow it)."""
    UNSUPPORTED = "unsupported"
    """No ``sched_setaffinity`` here (not Linux), or another refusal."""
    NOT_REQUESTED = "not_requested"
    """No CPU was asked for (the thread runs wherever the kernel puts it)."""


@dataclass(frozen=True)
class AffinityResult:
    """What :func:`pin_calling_thread` did.

    Attributes:
        status: the outcome.
        cpu: the requested CPU, or None when none was requested.
        detail: why it was not applied, "" otherwise.
    """

    status: AffinityStatus
    cpu: int | None
    detail: str = ""

    @property
    def applied(self) -> bool:
        """True when the calling thread runs on :attr:`cpu` only."""
        return self.status is AffinityStatus.APPLIED

    def summary(self) -> str:
        """One line for the log: 'on CPU 1 only' or why not."""
        if self.applied:
            return f"on CPU {self.cpu} only"
        if self.status is AffinityStatus.NOT_REQUESTED:
            return "on any CPU (no control CPU requested, or only one available)"
        return f"on any CPU: CPU {self.cpu} {self.status.value} ({self.detail})"


def pin_calling_thread(cpu: int | None) -> AffinityResult:
    """Pin the calling thread (only) to ``cpu``; never raises for a refusal, only for bad input.

    Args:
        cpu: a CPU number in [0, 4095], or None to leave the thread where it may run.

    Raises:
        HardwareError: ``cpu`` is not an integer CPU number (naming the value and the range).
    """
    if cpu is None:
        return AffinityResult(AffinityStatus.NOT_REQUESTED, None)
    c = integer("control CPU", cpu, low=0, high=_MAX_CPU)
    if not hasattr(os, "sched_setaffinity"):
        return AffinityResult(AffinityStatus.UNSUPPORTED, c, "os.sched_setaffinity not available")
    # asked of the kernel even when outside this thread's mask: a CPU kept free with isolcpus is in no default
    # mask, and is exactly the one to use
    before = sorted(available_cpus())
    try:
        os.sched_setaffinity(0, {c})
    except PermissionError as e:
        return AffinityResult(AffinityStatus.NOT_PERMITTED, c, str(e))
    except OSError as e:  # EINVAL: no such CPU online, or outside the cpuset
        status = AffinityStatus.UNAVAILABLE if e.errno == errno.EINVAL else AffinityStatus.UNSUPPORTED
        return AffinityResult(status, c, f"{e.strerror or e}; this thread may use CPUs {before}")
    return AffinityResult(AffinityStatus.APPLIED, c)
