"""Who may let the arm move from the command line (``runtime.cli.motion_gate``) and the commands that use it.

``--yes`` only on a loopback (mock) cell, a real cell only from a terminal, ``move`` on a real cell only on
the typed word: each refusal exits before any cell is opened, with a message naming the reason.
"""

from __future__ import annotations

import ipaddress
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from runtime.cell_config import load_cell_config
from runtime.cli.exit_codes import ExitCode
from runtime.cli.main import app
from runtime.cli.motion_gate import is_loopback_endpoint, non_loopback_endpoints, typed_confirmation
from tests.conftest import free_port

runner = CliRunner()


@pytest.mark.parametrize(
    ("endpoint", "loopback"),
    [
        ("tcp/127.0.0.1:7447", True),
        ("tcp/127.3.4.5:7447", True),
        ("udp/[::1]:7447", True),
        ("tcp/localhost:7447", True),
        ("tcp/127.0.0.1:7447#iface=lo", True),
        ("unixsock-stream//tmp/cautery.sock", True),
        ("tcp/10.0.0.5:7447", False),
        ("tcp/0.0.0.0:7447", False),  # listening on every interface lets a remote node in
        ("tcp/[::]:7447", False),
        ("tcp/kuka-cell.local:7447", False),  # a host name may resolve anywhere: fail closed
        ("tls/192.168.1.20:7447", False),
        ("garbage", False),
    ],
)
def test_loopback_endpoints(endpoint: str, loopback: bool) -> None:
    assert is_loopback_endpoint(endpoint) is loopback


@given(st.ip_addresses(), st.integers(1, 65535), st.sampled_from(["tcp", "udp", "tls", "quic"]))
@settings(max_examples=200, deadline=None)
def test_an_ip_endpoint_is_loopback_exactly_when_its_address_is(
    ip: ipaddress.IPv4Address | ipaddress.IPv6Address, port: int, proto: str
) -> None:
    host = f"[{ip}]" if ip.version == 6 else str(ip)
    e = f"{proto}/{host}:{port}"
    assert is_loopback_endpoint(e) is ip.is_loopback
    assert non_loopback_endpoints([e]) == ([] if ip.is_loopback else [e])


@given(st.text(max_size=20))
@settings(max_examples=300, deadline=None)
def test_only_the_typed_word_confirms(answer: str) -> None:
    assert typed_confirmation(lambda _p: answer, "?", "move") is (answer.strip().lower() == "move")


@pytest.mark.parametrize("answer", ["move", " MOVE ", "Move\n"])
def test_the_word_confirms_in_any_case(answer: str) -> None:
    assert typed_confirmation(lambda _p: answer, "?", "move")


def test_end_of_input_declines() -> None:
    def eof(_p: str) -> str:
        raise EOFError

    assert typed_confirmation(eof, "?", "move") is False


# ------------------------------------------------------------------------------------------- the commands
def _sim_cell(tmp_path: Path, **zenoh: object) -> Path:
    data = load_cell_config("sim").model_dump(mode="json")
    data["zenoh"].update(zenoh)
    data["log"] = {"dir": str(tmp_path / "logs"), "min_free_mb": 1}
    f = tmp_path / "cell.yaml"
    f.write_text(yaml.safe_dump(data))
    return f


def _real_cell(tmp_path: Path) -> Path:
    f = tmp_path / "real.yaml"
    f.write_text(
        yaml.safe_dump(
            {
                "name": "lab",
                "kind": "real",
                "calibration": {"file": "cal.json"},
                "log": {"dir": str(tmp_path)},
                "zenoh": {"connect": [f"tcp/127.0.0.1:{free_port()}"]},  # nothing answers there
            }
        )
    )
    return f


@pytest.mark.parametrize("zenoh", [{"connect": ["tcp/10.0.0.5:7447"]}, {"listen": ["tcp/0.0.0.0:7447"]}])
def test_trial_yes_is_refused_when_the_sim_cell_leaves_this_machine(
    tmp_path: Path, zenoh: dict[str, list[str]]
) -> None:
    r = runner.invoke(app, ["trial", "--cell", str(_sim_cell(tmp_path, **zenoh)), "--yes"])
    assert r.exit_code == ExitCode.USAGE, r.output
    assert "--yes is refused" in r.output and "leave this machine" in r.output
    assert not (tmp_path / "logs").exists()  # refused before the trial (and its log) started


def test_trial_on_a_real_cell_needs_a_terminal(tmp_path: Path) -> None:
    r = runner.invoke(app, ["trial", "--cell", str(_real_cell(tmp_path))], input="move\ncut\n")
    assert r.exit_code == ExitCode.USAGE, r.output
    assert "needs the operator at a terminal" in r.output
    assert not list(tmp_path.glob("*.mcap"))


def test_trial_yes_on_a_real_cell_is_refused(tmp_path: Path) -> None:
    r = runner.invoke(app, ["trial", "--cell", str(_real_cell(tmp_path)), "--yes"])
    assert r.exit_code == ExitCode.USAGE and "--yes is refused on a real cell" in r.output


def test_move_on_a_real_cell_needs_a_terminal(tmp_path: Path) -> None:
    r = runner.invoke(app, ["move", "--cell", str(_real_cell(tmp_path)), "--to", "0", "-0.4", "0.05"], input="move\n")
    assert r.exit_code == ExitCode.USAGE, r.output
    assert "needs the operator at a terminal" in r.output


@pytest.mark.parametrize("routine", ["handeye", "pivot", "task", "check", "intrinsics"])
def test_calibrate_on_a_real_cell_needs_a_terminal(tmp_path: Path, routine: str) -> None:
    """``printf 'move\n' | cautery calibrate handeye --cell real.yaml`` must not move the arm through its poses
    with no one at the terminal: refused before the cell is opened (nothing answers on its endpoint: had it
    been opened, the message would be a connection failure instead)."""
    r = runner.invoke(app, ["calibrate", routine, "--cell", str(_real_cell(tmp_path))], input="move\n" * 20)
    assert r.exit_code == ExitCode.USAGE, r.output
    assert "needs the operator at a terminal" in r.output and "nothing was opened" in r.output


@pytest.mark.parametrize("bad", [["nan", "0", "0"], ["0", "inf", "0"]])
def test_move_refuses_a_non_finite_target_before_opening_the_cell(tmp_path: Path, bad: list[str]) -> None:
    r = runner.invoke(app, ["move", "--cell", str(_sim_cell(tmp_path)), "--to", *bad])
    assert r.exit_code == ExitCode.USAGE and "--to must be 3 finite numbers [m]" in r.output


PROMPT_END = b"to move (anything else cancels): "
"""The end of ``cautery move``'s confirmation prompt."""


def _on_a_terminal(args: list[str], typed: bytes | None, interrupt: bool = False) -> tuple[int, str]:
    """Run ``cautery ARGS`` with its stdin on a pseudo-terminal (a person at a keyboard), type ``typed`` (None:
    end of input, Ctrl-D) once the prompt is up, or press Ctrl-C; return (exit status, stderr)."""
    import os
    import pty
    import select
    import signal
    import subprocess
    import sys
    import time

    master, slave = pty.openpty()
    cautery = str(Path(sys.executable).with_name("cautery"))

    def default_signals() -> None:  # the child starts with default Ctrl-C handling, whatever this process has
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, signal.SIG_DFL)

    p = subprocess.Popen(
        [cautery, *args],
        stdin=slave,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        preexec_fn=default_signals,
    )
    os.close(slave)
    try:
        # wait for the prompt itself (input() flushes it to stdout), not a guessed delay: under load the
        # command may still be importing after seconds, and a Ctrl-C there is not "at the confirmation"
        assert p.stdout is not None
        seen = b""
        deadline = time.monotonic() + 60.0
        while PROMPT_END not in seen:
            assert time.monotonic() < deadline and p.poll() is None, f"no prompt; stdout so far: {seen!r}"
            if select.select([p.stdout], [], [], 0.5)[0]:
                seen += os.read(p.stdout.fileno(), 256)
        if interrupt:
            p.send_signal(signal.SIGINT)
        else:
            os.write(master, typed if typed is not None else b"\x04")
        _, err_b = p.communicate(timeout=60)
        err = err_b.decode(errors="replace")
    finally:
        os.close(master)
        if p.poll() is None:
            p.kill()
    return p.returncode, err


@pytest.mark.parametrize(
    ("typed", "interrupt", "code", "said"),
    [
        (b"y\n", False, ExitCode.REFUSED, "not confirmed: nothing was sent"),
        (b"\n", False, ExitCode.REFUSED, "not confirmed: nothing was sent"),
        (None, False, ExitCode.REFUSED, "not confirmed: nothing was sent"),
        (None, True, ExitCode.ABORTED, "Ctrl-C at the confirmation: nothing was sent"),
        (b"move\n", False, ExitCode.REFUSED, "move refused"),  # confirmed: the cell is opened (no arm here)
    ],
)
def test_move_on_a_real_cell_asks_for_the_word_at_the_terminal(
    tmp_path: Path, typed: bytes | None, interrupt: bool, code: ExitCode, said: str
) -> None:
    rc, err = _on_a_terminal(
        ["move", "--cell", str(_real_cell(tmp_path)), "--to", "0", "-0.4", "0.05"], typed, interrupt
    )
    assert rc == code, err
    assert said in err and "Traceback" not in err
