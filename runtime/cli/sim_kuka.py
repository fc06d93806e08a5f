"""``cautery sim kuka``: run the mock KUKA node (its own process) on zenoh, with the mock ESU beside it.

The mock *listens* and the runtime *connects*: by default the mock listens on the cell's ``zenoh.listen``
endpoints, or, when that list is empty, on the cell's ``zenoh.connect`` endpoints (the ones the runtime will
dial). ``--listen`` overrides both. Its command watchdog is the cell's ``sim.mock_command_timeout`` (0.1 s;
``--command-timeout`` overrides). Once running it prints one line ``mock-kuka ready listen=<endpoints>
namespace=<ns> command_timeout=<s>`` on stdout (tests wait for it), and on exit a summary of the loop timing.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import typer

from hardware.errors import HardwareError
from runtime.cell_config import CellConfig, SimSceneConfig, load_cell_config
from runtime.errors import ConfigError
from runtime.zenoh_endpoints import ADDRESS_IN_USE, mock_endpoints
from sim_mock.mock_kuka_ranges import MOCK_ESU_RANGES, MOCK_KUKA_RANGES

__all__ = ["mock_endpoints", "kuka"]


def _cpu_list(text: str) -> set[int]:
    """``"0,2"`` → {0, 2}; ValueError naming the text and what is expected otherwise."""
    try:
        cpus = {int(part) for part in text.split(",")}
    except ValueError as e:
        raise ValueError(f"expected comma-separated CPU numbers in [0, 4095], e.g. 0,1; got {text!r}") from e
    if any(not 0 <= c <= 4095 for c in cpus):
        raise ValueError(f"CPU numbers lie in [0, 4095], got {sorted(cpus)}")
    return cpus


def _mock_settings(cfg: CellConfig) -> SimSceneConfig:
    """The cell's ``sim`` section, whose ``mock_command_timeout`` (0.1 s) and ``mock_esu_command_timeout``
    (0.25 s) the mock runs with; a real cell's file (no sim section) gives the defaults."""
    return cfg.sim or SimSceneConfig()


# the mock's own bounds, checked as options (a usage error naming --rate, not the mock's rate_hz)
_RATE = MOCK_KUKA_RANGES["rate_hz"]
_TIMEOUT = MOCK_KUKA_RANGES["command_timeout"]
_ESU_TIMEOUT = MOCK_ESU_RANGES["command_timeout"]


def kuka(
    cell: str = typer.Option("sim", "--cell", help="cell config: 'sim' or a YAML file"),
    listen: list[str] = typer.Option(
        [], "--listen", help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable; overrides the cell)"
    ),
    rate: float = typer.Option(
        1000.0, "--rate", min=_RATE[0], max=_RATE[1], help="simulation and state rate in Hz, 100..1000"
    ),
    command_timeout: float | None = typer.Option(
        None,
        "--command-timeout",
        min=_TIMEOUT[0],
        max=_TIMEOUT[1],
        help="command watchdog in seconds, 0.005..10 (default: the cell's sim.mock_command_timeout, 0.1)",
    ),
    esu_command_timeout: float | None = typer.Option(
        None,
        "--esu-command-timeout",
        min=_ESU_TIMEOUT[0],
        max=_ESU_TIMEOUT[1],
        help="the mock electrosurgical unit's watchdog in seconds, 0.05..5 (default: the cell's "
        "sim.mock_esu_command_timeout, 0.25)",
    ),
    no_commanding: bool = typer.Option(
        False, "--no-commanding", help="stay in MONITORING_READY until a sim/control 'rearm'"
    ),
    no_esu: bool = typer.Option(
        False,
        "--no-esu",
        help="do not run the mock electrosurgical unit (for tests of the arm alone: the unit acknowledges a sim "
        "cell's scene, so trial, move and calibrate on a sim cell refuse a mock without it; plan needs no mock)",
    ),
    duration: float = typer.Option(
        0.0, "--duration", min=0.0, max=1e7, help="stop after this many seconds (at most 1e7); 0 = until Ctrl-C"
    ),
    parent_pid: int | None = typer.Option(
        None, "--parent-pid", min=1, help="stop when this process is no longer the parent (set by a spawning runtime)"
    ),
    cpus: str = typer.Option(
        "",
        "--cpus",
        help="run on these CPUs only, comma-separated (set by a spawning runtime: the CPUs other than its control "
        "thread's); '' = any",
    ),
) -> None:
    """Run the mock KUKA LBR Med node (and the mock ESU) over zenoh until Ctrl-C / SIGTERM."""
    if cpus and hasattr(os, "sched_setaffinity"):
        # first, before zenoh's threads start (they inherit it), and for every thread already running (the
        # numeric libraries' workers, started at import)
        try:
            wanted = _cpu_list(cpus)
        except ValueError as e:
            typer.echo(f"invalid --cpus {cpus!r}: {e}", err=True)
            raise typer.Exit(code=2) from e
        try:
            for task in os.listdir("/proc/self/task"):  # the main thread among them
                try:
                    os.sched_setaffinity(int(task), wanted)
                except ProcessLookupError:  # a thread that ended meanwhile
                    pass
        except OSError as e:  # refused by the kernel: the mock runs anyway, wherever it may
            typer.echo(f"mock KUKA: --cpus {cpus!r} refused ({e}); running on any CPU", err=True)
    # imported here: pinocchio and the typestore are only needed by this command
    from sim_mock.errors import SimError
    from sim_mock.mock_kuka import MockKukaConfig, run_mock_kuka

    try:
        cfg = load_cell_config(None if cell == "sim" else Path(cell))
    except ConfigError as e:
        typer.echo(str(e), err=True)
        raise typer.Exit(code=2) from e
    try:
        endpoints = mock_endpoints(cfg.zenoh, listen)
        sim = _mock_settings(cfg)
        config = MockKukaConfig(
            model=cfg.robot.model,
            namespace=cfg.robot.namespace,
            home=tuple(cfg.robot.home_joints),
            rate_hz=rate,
            command_timeout=command_timeout if command_timeout is not None else sim.mock_command_timeout,
            commanding=not no_commanding,
        )
    except (HardwareError, SimError) as e:
        typer.echo(f"invalid mock KUKA option: {e}", err=True)
        raise typer.Exit(code=2) from e

    esu_timeout = esu_command_timeout if esu_command_timeout is not None else sim.mock_esu_command_timeout

    def ready() -> None:
        eps = ",".join(endpoints.listen)
        unit = "none" if no_esu else f"{esu_timeout:g}"
        print(
            f"mock-kuka ready listen={eps} namespace={config.namespace} command_timeout={config.command_timeout:g} "
            f"esu_command_timeout={unit}",
            flush=True,
        )

    try:
        report = run_mock_kuka(
            config,
            endpoints,
            esu=not no_esu,
            esu_command_timeout=esu_timeout,
            duration_s=duration,
            on_ready=ready,
            parent_pid=parent_pid,
        )
    except (HardwareError, SimError) as e:
        text = str(e)
        if ADDRESS_IN_USE.search(text):  # said first; zenoh's own text after it (a spawning cell reads it)
            where = ", ".join(endpoints.listen)
            typer.echo(
                f"mock KUKA failed: something already listens on {where} — another mock (`cautery sim kuka`) or "
                "a bridge? Stop it, or give another endpoint with --listen",
                err=True,
            )
        typer.echo(f"mock KUKA failed: {text}", err=True)
        raise typer.Exit(code=1) from e
    summary = report.pacer.summary() if report.pacer is not None else "no cycles"
    print(
        f"mock-kuka stopped after {report.duration:.1f} s: {summary}; commands accepted {report.accepted}, "
        f"rejected {report.rejected}, ignored {report.ignored}, undecodable {report.decode_errors}",
        flush=True,
    )
    sys.stdout.flush()
