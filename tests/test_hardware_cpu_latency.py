"""The CPUs' wake-up latency request (hardware.cpu_latency) and the control loop's settings for it.

The kernel is asked for real, on its PM QoS device: a request either holds (then the limit in force, read back
from the device, is the request's while it is open and what it was once it is released) or is refused (then
the result says why). Which of the two happens depends on the machine's privileges; both are asserted.
"""

from __future__ import annotations

import copy
import os
import pickle
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hardware import cpu_latency
from hardware.cpu_latency import (
    CPU_LATENCY_DEVICE,
    CPU_LATENCY_MAX_US,
    CpuLatencyRequest,
    CpuLatencyResult,
    CpuLatencyStatus,
    cpu_latency_limit,
    cpuidle_driver,
    request_cpu_latency,
)
from hardware.errors import HardwareError
from runtime.cell_config import load_cell_config
from runtime.errors import ConfigError
from runtime.executor.errors import ExecutorError
from runtime.executor.streaming_loop import LoopSettings

_WRITABLE = os.access(CPU_LATENCY_DEVICE, os.W_OK)


def test_a_request_holds_its_limit_while_open_and_the_kernel_drops_it_at_release() -> None:
    # 37: written as text instead of the 4-byte binary value, the kernel would read it as hex (0x37 = 55 µs)
    before = cpu_latency_limit()
    req = request_cpu_latency(37)
    try:
        if _WRITABLE:
            assert req.result == CpuLatencyResult(CpuLatencyStatus.APPLIED, 37)
            assert req.held
            now = cpu_latency_limit()
            assert now is not None and now <= 37  # the limit in force: ours, or a lower one of another process
            assert "held at 37 µs" in req.result.summary()
        else:  # refused by this machine: said, not raised, and nothing held
            assert req.result.status in (CpuLatencyStatus.NOT_PERMITTED, CpuLatencyStatus.UNSUPPORTED)
            assert CPU_LATENCY_DEVICE in req.result.detail and not req.held
    finally:
        req.release()
    assert not req.held
    if before == CPU_LATENCY_MAX_US:  # no other process held a limit: none is in force once ours is closed
        assert cpu_latency_limit() == CPU_LATENCY_MAX_US
    req.release()  # twice is once


def test_the_context_manager_releases_the_request() -> None:
    before = cpu_latency_limit()
    with request_cpu_latency(0) as req:
        if _WRITABLE:
            assert req.held and cpu_latency_limit() == 0
    assert not req.held
    if before == CPU_LATENCY_MAX_US:
        assert cpu_latency_limit() == CPU_LATENCY_MAX_US


def test_the_limit_is_written_as_the_kernels_4_byte_binary_value(monkeypatch: pytest.MonkeyPatch) -> None:
    written: list[bytes] = []

    def record(fd: int, data: bytes) -> int:
        written.append(bytes(data))
        return len(data)

    monkeypatch.setattr(cpu_latency, "_write", record)
    with request_cpu_latency(37, device=os.devnull) as req:  # a character device anyone may open
        assert req.held
    assert written == [struct.pack("=i", 37)]


def test_a_forked_child_does_not_keep_the_request() -> None:
    with request_cpu_latency(5, device=os.devnull) as req:
        assert req.held
        fd = req._fd
        assert fd is not None
        pid = os.fork()
        if pid == 0:  # the child: its inherited copy was closed at the fork
            try:
                os.fstat(fd)
                closed = False
            except OSError:
                closed = True
            os._exit(0 if closed and not req.held else 1)
        _, status = os.waitpid(pid, 0)
        assert os.waitstatus_to_exitcode(status) == 0, "the child still held the request"
        assert req.held
        os.fstat(fd)  # the parent's is open


def test_a_request_cannot_be_copied_or_pickled() -> None:
    with request_cpu_latency(5, device=os.devnull) as req:
        for dup in (copy.copy, copy.deepcopy, pickle.dumps):
            with pytest.raises(TypeError, match="open file"):
                dup(req)
        assert req.held


def test_the_summary_names_the_cpuidle_driver_or_its_absence(tmp_path: os.PathLike[str]) -> None:
    path = os.path.join(tmp_path, "current_driver")
    for text, expected in (("haltpoll\n", "haltpoll"), ("none\n", None), ("", None)):
        with open(path, "w", encoding="ascii") as f:
            f.write(text)
        assert cpuidle_driver(path) == expected
    assert cpuidle_driver(os.path.join(tmp_path, "missing")) is None
    with request_cpu_latency(5, device=os.devnull) as req:
        line = req.result.summary()
    driver = cpuidle_driver()
    assert (f"cpuidle driver {driver}" if driver else "no cpuidle driver") in line


def test_none_asks_for_nothing() -> None:
    req = request_cpu_latency(None)
    assert req.result == CpuLatencyResult(CpuLatencyStatus.NOT_REQUESTED, None)
    assert not req.held and "left alone" in req.result.summary()


def test_a_device_that_is_missing_or_not_the_kernels_is_reported_not_raised(tmp_path: os.PathLike[str]) -> None:
    missing = os.path.join(tmp_path, "no_such_device")
    req = request_cpu_latency(0, device=missing)
    assert req.result.status is CpuLatencyStatus.UNSUPPORTED and missing in req.result.detail and not req.held
    plain = os.path.join(tmp_path, "plain_file")
    with open(plain, "wb"):
        pass
    req = request_cpu_latency(0, device=plain)
    assert req.result.status is CpuLatencyStatus.UNSUPPORTED and "not a character device" in req.result.detail
    assert not req.held
    assert os.path.getsize(plain) == 0  # nothing written to it
    assert cpu_latency_limit(missing) is None


def test_a_permission_refusal_is_reported_not_raised(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(path: str, flags: int, *args: object) -> int:
        raise PermissionError(13, "Permission denied", path)

    monkeypatch.setattr(cpu_latency, "_open", refuse)
    req = request_cpu_latency(0)
    assert req.result.status is CpuLatencyStatus.NOT_PERMITTED
    assert "Permission denied" in req.result.detail and CPU_LATENCY_DEVICE in req.result.detail
    assert "left alone: 0 µs not_permitted" in req.result.summary()
    assert not req.held


@given(st.one_of(st.integers(-10, CPU_LATENCY_MAX_US + 10), st.floats(), st.booleans(), st.text(max_size=3)))
def test_only_an_integer_limit_in_range_is_taken(value: object) -> None:
    ok = isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= CPU_LATENCY_MAX_US
    device = "/nonexistent/cpu_dma_latency"  # never the real device: only the validation is under test here
    if ok:
        req = request_cpu_latency(value, device=device)  # type: ignore[arg-type]
        assert req.result.limit_us == value and req.result.status is CpuLatencyStatus.UNSUPPORTED
    else:
        with pytest.raises(HardwareError, match=r"CPU wake-up latency limit") as e:
            request_cpu_latency(value, device=device)  # type: ignore[arg-type]
        assert "integer" in str(e.value) or f"[0, {CPU_LATENCY_MAX_US}]" in str(e.value)


@given(st.one_of(st.integers(-10, CPU_LATENCY_MAX_US + 10), st.floats(), st.booleans()))
def test_loop_settings_validate_the_limit(value: object) -> None:
    ok = isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= CPU_LATENCY_MAX_US
    if ok:
        assert LoopSettings(rate_hz=200.0, cpu_latency_us=value).cpu_latency_us == value  # type: ignore[arg-type]
    else:
        with pytest.raises(ExecutorError, match="cpu_latency_us"):
            LoopSettings(rate_hz=200.0, cpu_latency_us=value)  # type: ignore[arg-type]
    assert LoopSettings(rate_hz=200.0).cpu_latency_us is None


def test_the_cell_config_holds_the_cpus_awake_by_default_and_checks_the_limit() -> None:
    cfg = load_cell_config("sim")
    assert cfg.control.cpu_latency_us == 0
    assert cfg.with_overrides(control={"cpu_latency_us": None}).control.cpu_latency_us is None
    assert cfg.with_overrides(control={"cpu_latency_us": 50}).control.cpu_latency_us == 50
    for bad in (-1, CPU_LATENCY_MAX_US + 1, "low", 1.5):
        with pytest.raises(ConfigError, match="cpu_latency_us"):
            cfg.with_overrides(control={"cpu_latency_us": bad})


def test_a_dropped_request_is_released() -> None:
    req: CpuLatencyRequest | None = request_cpu_latency(3, device=os.devnull)
    assert req is not None and req.held
    fd = req._fd
    assert fd is not None
    del req  # the last reference: the device is closed, as the kernel closes it when the process ends
    with pytest.raises(OSError):
        os.fstat(fd)
