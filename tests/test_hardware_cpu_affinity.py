"""The control thread's CPU (hardware.cpu_affinity), the loop's settings for it, and the mock KUKA kept off it.

The kernel is asked for real: a thread that pins itself then runs on that CPU only, as the kernel reports for
that thread and for no other; a sim cell that pins its control thread spawns its mock KUKA on the other CPUs.
"""

from __future__ import annotations

import os
import subprocess
import threading
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st
from typer.testing import CliRunner

from hardware.cpu_affinity import (
    AffinityResult,
    AffinityStatus,
    available_cpus,
    control_cpu,
    other_cpus,
    pin_calling_thread,
    rest_of_cell_cpus,
)
from hardware.errors import HardwareError
from runtime.cell import open_cell
from runtime.cell_config import load_cell_config
from runtime.cli.main import app
from runtime.cli.sim_kuka import _cpu_list
from runtime.errors import ConfigError
from runtime.executor.errors import ExecutorError
from runtime.executor.streaming_loop import LoopSettings
from tests.conftest import CAUTERY, free_port, sim_cell_file

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="sched_setaffinity is Linux-only")


# ------------------------------------------------------------------------------------------ pure choices
def test_the_choice_resolves_against_the_available_cpus() -> None:
    assert control_cpu(None, {0, 1}) is None
    assert control_cpu("last", {0, 1, 3}) == 3
    assert control_cpu("last", {2}) is None  # one CPU: nothing to keep apart
    assert control_cpu("last", ()) is None
    assert control_cpu(5, {0, 1}) == 5  # whether it is available is the pin's to find out and report


@pytest.mark.parametrize("bad", [-1, 4096, "first", True, 1.5, "1"])
def test_a_choice_that_is_not_a_cpu_is_refused_with_the_value(bad: object) -> None:
    with pytest.raises(HardwareError, match="control CPU") as e:
        control_cpu(bad, {0, 1})  # type: ignore[arg-type]
    assert repr(bad) in str(e.value) or str(bad) in str(e.value)


@given(st.frozensets(st.integers(0, 63), max_size=8), st.one_of(st.none(), st.just("last"), st.integers(0, 63)))
def test_the_rest_of_the_cell_never_shares_the_control_cpu_when_another_is_available(
    available: frozenset[int], choice: Any
) -> None:
    cpu = control_cpu(choice, available)
    if choice == "last":
        assert cpu == (max(available) if len(available) >= 2 else None)
    rest = other_cpus(cpu, available)
    assert rest <= available
    if available:
        assert rest  # never nowhere to run
    if cpu in available and len(available) >= 2:
        assert cpu not in rest and rest == available - {cpu}
        assert rest_of_cell_cpus(choice, available) == rest  # the mock KUKA placed apart
    else:
        assert rest == available
        assert rest_of_cell_cpus(choice, available) == frozenset()  # no placement


@given(st.text(max_size=8))
def test_the_mocks_cpu_list_is_parsed_or_refused_by_name(text: str) -> None:
    try:
        cpus = _cpu_list(text)
    except ValueError as e:
        assert repr(text) in str(e) or "CPU numbers lie in [0, 4095]" in str(e)
    else:
        assert cpus and all(c >= 0 for c in cpus)
        assert cpus == {int(p) for p in text.split(",")}


# ------------------------------------------------------------------------------------------- the kernel
def _in_thread(cpu: int | None) -> tuple[AffinityResult, set[int]]:
    out: dict[str, Any] = {}

    def body() -> None:
        out["result"] = pin_calling_thread(cpu)
        out["cpus"] = os.sched_getaffinity(0)

    t = threading.Thread(target=body)
    t.start()
    t.join(5.0)
    return out["result"], out["cpus"]


def test_a_thread_pins_itself_and_no_other() -> None:
    before = os.sched_getaffinity(0)
    cpu = max(before)
    result, cpus = _in_thread(cpu)
    assert result == AffinityResult(AffinityStatus.APPLIED, cpu) and result.summary() == f"on CPU {cpu} only"
    assert cpus == {cpu}
    assert os.sched_getaffinity(0) == before  # this thread is where it was


def test_a_cpu_the_kernel_does_not_have_is_reported_not_raised() -> None:
    before = os.sched_getaffinity(0)
    absent = 4095  # asked of the kernel, which has no such CPU here (EINVAL)
    assert (os.cpu_count() or 1) < absent
    result, cpus = _in_thread(absent)
    assert result.status is AffinityStatus.UNAVAILABLE and str(sorted(before)) in result.detail
    assert f"CPU {absent} unavailable" in result.summary()
    assert cpus == before
    result, cpus = _in_thread(None)
    assert result.status is AffinityStatus.NOT_REQUESTED and cpus == before


def test_a_kernel_refusal_is_reported_not_raised(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(pid: int, cpus: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setaffinity", refuse)
    result = pin_calling_thread(0)
    assert result.status is AffinityStatus.NOT_PERMITTED and "not permitted" in result.detail


def test_loop_settings_and_the_cell_config_check_the_cpu() -> None:
    assert LoopSettings(rate_hz=200.0, cpu="last").cpu == "last"
    assert LoopSettings(rate_hz=200.0, cpu=1).cpu == 1
    assert LoopSettings(rate_hz=200.0).cpu is None
    for bad in (-1, "first", True, 2.0):
        with pytest.raises(ExecutorError, match="cpu"):
            LoopSettings(rate_hz=200.0, cpu=bad)  # type: ignore[arg-type]
    cfg = load_cell_config("sim")
    assert cfg.control.cpu == "last"  # the mock cell keeps the loop and the mock KUKA apart
    assert cfg.with_overrides(control={"cpu": None}).control.cpu is None
    assert cfg.with_overrides(control={"cpu": 0}).control.cpu == 0
    for bad in (-1, 4096, "first", True, 1.5):
        with pytest.raises(ConfigError, match="control.cpu"):
            cfg.with_overrides(control={"cpu": bad})


@pytest.mark.hil
def test_a_sim_cell_spawns_its_mock_kuka_off_the_control_cpu(tmp_path: Path) -> None:
    config = load_cell_config(sim_cell_file(tmp_path, f"tcp/127.0.0.1:{free_port()}"))
    available = available_cpus()
    loop_cpu = control_cpu(config.control.cpu, available)
    cell = open_cell(config, spawn_mock=True)
    try:
        assert cell.mock_process is not None
        pid = cell.mock_process.pid
        threads = {int(t): os.sched_getaffinity(int(t)) for t in os.listdir(f"/proc/{pid}/task")}
    finally:
        cell.close()
    assert len(threads) > 1  # its zenoh threads, started after it set its CPUs, inherited them
    expected = set(other_cpus(loop_cpu, available))
    assert set(map(frozenset, threads.values())) == {frozenset(expected)}, threads
    if len(available) >= 2:
        assert loop_cpu not in expected


def test_the_mock_refuses_a_cpu_list_that_is_not_one_by_name() -> None:
    runner = CliRunner()
    for bad in ("x", "0,-1", "5000", "0,,1"):
        result = runner.invoke(app, ["sim", "kuka", "--cpus", bad, "--duration", "0.1"])
        assert result.exit_code == 2, (bad, result.output)
        assert f"invalid --cpus {bad!r}" in result.output


@pytest.mark.hil
def test_a_mock_whose_cpus_the_kernel_refuses_runs_anyway_and_says_so() -> None:
    proc = subprocess.run(
        [CAUTERY, "sim", "kuka", "--listen", f"tcp/127.0.0.1:{free_port()}", "--cpus", "4000", "--duration", "0.5"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert "--cpus '4000' refused" in proc.stderr and "mock-kuka ready" in proc.stdout
