"""The CPUs' wake-up latency while a control loop runs (Linux PM QoS, ``/dev/cpu_dma_latency``), best effort.

Between two cycles a 1 kHz loop sleeps most of each period. An idle CPU enters an idle state, and waking it
from there costs time: on a physical machine the exit latency of its C-state, in a virtual machine (this
project's CI) a halted virtual CPU that the hypervisor gives back later and with its caches cooled by other
guests. Linux's CPU-latency QoS lets a process bound that cost: while any process holds
``/dev/cpu_dma_latency`` open with a limit written to it, the idle governor only picks idle states that wake
within the limit; 0 keeps the CPUs polling instead of halting. ``cyclictest`` (rt-tests) asks for 0 for the
same reason, for as long as it measures.

Measured with ``benchmarks/executor_loop.py --seconds 30 --inproc-seconds 0`` on the 2-vCPU CI machine, four
30 s runs with the request held (0 µs) and four without, alternated: loop period p99 1.000–1.097 ms against
1.18–3.67 ms; deadline misses 59–118 against 148–2045; steal time 0.34–1.79 s against 0.73–6.76 s (a halted
virtual CPU waits for the hypervisor to run it again); loop compute p50 75–141 µs CPU against 102–108 µs. The
bare Pinocchio + Ruckig calls paced like the loop gained more (33–41 µs p50 against 49–61 µs), so the
benchmark holds the same request while it measures them.

The request lasts as long as the file stays open: :meth:`CpuLatencyRequest.release` closes it, and so does the
kernel when the process ends however it ends (a crash cannot leave the CPUs polling); a child forked without
``exec`` closes its inherited copy at once (``os.register_at_fork``), so it cannot keep the request alive
either. An applied request means the kernel recorded it; it bounds the idle states only where a cpuidle driver
chooses them (:func:`cpuidle_driver`, named in the summary; without one the request changes nothing). Holding 0
costs power and heat: the CPUs spin when idle. It does not delay this machine's runnable threads (a polling
idle CPU switches to one at once), but a polling CPU is a busy one to a hypervisor and, on a core shared by two
hardware threads, to its sibling. Refused (no permission to open the device, which is root's by default; no
such device: not Linux, a container without it), the loop runs anyway and the result says why — a choice of
availability over timing, not over safety: the loop's deadline counter and the supervisor's arm-state watchdog
guard every cycle whatever the idle states.
"""

from __future__ import annotations

import os
import stat
import struct
import threading
import weakref
from dataclasses import dataclass
from enum import Enum
from types import TracebackType
from typing import NoReturn

from hardware.value_checks import integer

__all__ = [
    "CPU_LATENCY_DEVICE",
    "CPU_LATENCY_MAX_US",
    "CpuLatencyStatus",
    "CpuLatencyResult",
    "CpuLatencyRequest",
    "request_cpu_latency",
    "cpu_latency_limit",
    "cpuidle_driver",
]

CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
CPU_LATENCY_MAX_US = 2_000_000_000
"""The largest limit [µs]: the kernel's ``PM_QOS_CPU_LATENCY_DEFAULT_VALUE`` (2000 s), no constraint."""
_S32 = struct.Struct("=i")  # the device's value: one native-endian signed 32-bit integer [µs]
_CPUIDLE_DRIVER = "/sys/devices/system/cpu/cpuidle/current_driver"
# the device's open and write, by name here so that a test can refuse them for this module alone
_open = os.open
_write = os.write


class CpuLatencyStatus(str, Enum):
    """Outcome of a request for a CPU wake-up latency limit."""

    APPLIED = "applied"
    """The request is held: no CPU enters an idle state that wakes slower than the limit until it is released."""
    NOT_PERMITTED = "not_permitted"
    """The device exists but this process may not open it for writing (it is root's by default)."""
    UNSUPPORTED = "unsupported"
    """No such device here (not Linux, a container without it) or the kernel refused the value."""
    NOT_REQUESTED = "not_requested"
    """No limit was asked for (the idle states are the machine's own choice)."""


@dataclass(frozen=True)
class CpuLatencyResult:
    """What :func:`request_cpu_latency` did.

    Attributes:
        status: the outcome.
        limit_us: the requested limit [µs], or None when none was requested.
        detail: the refusal (errno text and the device), "" otherwise.
    """

    status: CpuLatencyStatus
    limit_us: int | None
    detail: str = ""

    @property
    def applied(self) -> bool:
        """True when the kernel recorded the request."""
        return self.status is CpuLatencyStatus.APPLIED

    def summary(self) -> str:
        """One line for the log: 'CPU wake-up latency held at 0 µs (…, cpuidle driver haltpoll)' or why not."""
        if self.applied:
            driver = cpuidle_driver()
            where = f"cpuidle driver {driver}" if driver else "no cpuidle driver here: the idle states are not bounded"
            return f"CPU wake-up latency held at {self.limit_us} µs ({CPU_LATENCY_DEVICE}, {where})"
        if self.status is CpuLatencyStatus.NOT_REQUESTED:
            return "CPU idle states left alone (no wake-up latency requested)"
        return f"CPU idle states left alone: {self.limit_us} µs {self.status.value} ({self.detail})"


class CpuLatencyRequest:
    """A held (or refused) CPU wake-up latency request: :attr:`result` says which; :meth:`release` ends it.

    A context manager: the request is released on leaving the block, however it is left. It owns an open file:
    it cannot be copied or pickled (a copy's release would close a file descriptor the original still names).
    """

    def __init__(self, result: CpuLatencyResult, fd: int | None) -> None:
        self._result = result
        self._fd = fd
        if fd is not None:
            with _held_lock:
                _held.add(self)

    @property
    def result(self) -> CpuLatencyResult:
        """What the request did."""
        return self._result

    @property
    def held(self) -> bool:
        """True while the request is in force (applied and not yet released)."""
        return self._fd is not None

    def release(self) -> None:
        """End the request (close the device; the kernel drops the limit). Idempotent; never raises (it runs
        on a loop's way out)."""
        fd, self._fd = self._fd, None
        if fd is not None:
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> CpuLatencyRequest:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.release()

    def __copy__(self) -> NoReturn:
        raise TypeError("a CpuLatencyRequest owns an open file and cannot be copied")

    def __deepcopy__(self, memo: object) -> NoReturn:
        raise TypeError("a CpuLatencyRequest owns an open file and cannot be copied")

    def __reduce__(self) -> NoReturn:
        raise TypeError("a CpuLatencyRequest owns an open file and cannot be pickled")

    def __del__(self, _close: object = os.close) -> None:  # os.close bound now: at shutdown `os` may be gone
        fd, self._fd = getattr(self, "_fd", None), None
        if fd is not None and callable(_close):
            try:
                _close(fd)
            except Exception:  # noqa: S110 - a finaliser must not raise
                pass


# every request held in this process, so that a child forked from it (without exec) drops its copies at once
_held: weakref.WeakSet[CpuLatencyRequest] = weakref.WeakSet()
_held_lock = threading.Lock()


def _drop_in_child() -> None:
    """In a forked child: close the inherited copies of the parent's requests (the parent's stay held)."""
    for req in list(_held):
        req.release()  # this process's copy of the file only


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_drop_in_child)


def request_cpu_latency(limit_us: int | None, device: str = CPU_LATENCY_DEVICE) -> CpuLatencyRequest:
    """Ask that no CPU enter an idle state slower to wake than ``limit_us`` until the request is released;
    never raises for a refusal, only for bad input.

    Args:
        limit_us: the wake-up latency limit [µs] within [0, :data:`CPU_LATENCY_MAX_US`] (0: the CPUs poll
            when idle), or None to make no request.
        device: the PM QoS device (:data:`CPU_LATENCY_DEVICE`; another path for tests).

    Raises:
        HardwareError: ``limit_us`` is not an integer within the range (naming the value and the range).
    """
    if limit_us is None:
        return CpuLatencyRequest(CpuLatencyResult(CpuLatencyStatus.NOT_REQUESTED, None), None)
    limit = integer("CPU wake-up latency limit [µs]", limit_us, low=0, high=CPU_LATENCY_MAX_US)
    try:
        fd = _open(device, os.O_WRONLY | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:  # PermissionError: not ours to open; no such device; anything else the kernel says
        status = CpuLatencyStatus.NOT_PERMITTED if isinstance(e, PermissionError) else CpuLatencyStatus.UNSUPPORTED
        return CpuLatencyRequest(CpuLatencyResult(status, limit, f"{device}: {e.strerror}"), None)
    try:
        if not stat.S_ISCHR(os.fstat(fd).st_mode):
            raise OSError("not a character device (not the kernel's PM QoS device)")
        written = _write(fd, _S32.pack(limit))  # the binary form: 4 bytes (any other length reads as hex text)
        if written != _S32.size:
            raise OSError(f"wrote {written} of {_S32.size} bytes")
    except OSError as e:  # not the device; EINVAL from a device that is not the PM QoS one
        os.close(fd)
        detail = f"{device}: {e.strerror or e}"
        return CpuLatencyRequest(CpuLatencyResult(CpuLatencyStatus.UNSUPPORTED, limit, detail), None)
    return CpuLatencyRequest(CpuLatencyResult(CpuLatencyStatus.APPLIED, limit), fd)


def cpu_latency_limit(device: str = CPU_LATENCY_DEVICE) -> int | None:
    """The CPU wake-up latency limit in force now, over every process's requests [µs]
    (:data:`CPU_LATENCY_MAX_US`: none), or None when the device cannot be read here."""
    try:
        fd = os.open(device, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
    except OSError:
        return None
    try:
        data = os.read(fd, _S32.size)
    except OSError:
        return None
    finally:
        os.close(fd)
    if len(data) != _S32.size:
        return None
    value: int = _S32.unpack(data)[0]
    return value


def cpuidle_driver(path: str = _CPUIDLE_DRIVER) -> str | None:
    """The cpuidle driver choosing this machine's idle states ("intel_idle", "acpi_idle", "haltpoll"), or None
    when there is none (``cpuidle.off``, a kernel or VM without one, not Linux): then no latency request bounds
    the idle states."""
    try:
        with open(path, encoding="ascii") as f:
            name = f.read().strip()
    except (OSError, ValueError):
        return None
    return None if name in ("", "none") else name
