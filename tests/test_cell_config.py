"""Cell configuration: the built-in sim cell loads; bad values are refused naming field, value and rule."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import example, given, settings
from hypothesis import strategies as st

from runtime.cell_config import CellKind, cell_config_from_dict, load_cell_config
from runtime.errors import ConfigError

_PEM = {n: f"/etc/cell/{n}.pem" for n in ("root_ca", "cert", "key")}


def _sim() -> dict:
    return {"name": "t", "kind": "sim", "sim": {}}


def test_builtin_sim_cell_is_default() -> None:
    a, b = load_cell_config(None), load_cell_config("sim")
    assert a == b
    assert a.kind is CellKind.SIM and a.sim is not None
    assert a.robot.model == "med7" and a.camera.width == 848 and a.camera.height == 480
    assert a.zenoh.multicast_scouting is False


@pytest.mark.parametrize(
    ("patch", "field", "value_fragment"),
    [
        ({"robot": {"model": "med9"}}, "robot.model", "'med9'"),
        ({"control": {"rate_hz": 5000}}, "control.rate_hz", "5000"),
        ({"camera": {"width": 1000}}, "camera.width", "1000"),
        ({"camera": {"recording": "x.bag"}}, "camera.recording", "x.bag"),
        ({"zenoh": {"connect": ["127.0.0.1:7447"]}}, "zenoh.connect.0", "127.0.0.1"),
        ({"safety": {"workspace_min": [0, 0, 0], "workspace_max": [1, -1, 1]}}, "safety", "workspace_min.y"),
        ({"robot": {"tool": {"tcp_xyz": [0, 0, 0.9]}}}, "robot.tool.tcp_xyz", "0.9"),
        ({"robot": {"colour": "red"}}, "robot.colour", "red"),
        ({"sim": {"tissue_size": [0.01, 0.2]}}, "sim.tissue_size", "0.01"),
        ({"zenoh": {"tls": {"enabled": True}}}, "zenoh.tls", "root_ca"),
        # a box written in millimetres would make the safety fence ~300 m wide
        ({"safety": {"workspace_min": [-150, -600, 0], "workspace_max": [150, -200, 250]}}, "safety", "millimetres"),
        ({"safety": {"workspace_max": [0.15, -0.2, float("inf")]}}, "safety.workspace_max", "inf"),
        ({"robot": {"tool": {"tcp_rpy": [0.0, float("nan"), 0.0]}}}, "robot.tool.tcp_rpy", "nan"),
        ({"sim": {"attachment": [float("nan"), -0.4]}}, "sim.attachment", "nan"),
        ({"control": {"tool_speed": 0.01, "tool_speed_near_tissue": 0.02}}, "control", "tool_speed_near_tissue"),
        # values are taken as written, not coerced: lax validation read each of these as a number or a switch
        ({"control": {"tool_speed": "0.05"}}, "control.tool_speed", "without quotes"),
        ({"safety": {"workspace_max": ["0.15", -0.2, 0.25]}}, "safety.workspace_max.0", "without quotes"),
        ({"cut": {"amplitude": True}}, "cut.amplitude", "true/false is not a number"),
        ({"control": {"max_deadline_misses": 2.5}}, "control.max_deadline_misses", "integer"),
        ({"control": {"max_deadline_misses": 2.0}}, "control.max_deadline_misses", "integer"),
        ({"camera": {"filters": {"spatial": 1}}}, "camera.filters.spatial", "boolean"),
        ({"camera": {"filters": {"spatial": "yes"}}}, "camera.filters.spatial", "boolean"),
        ({"sim": {"perturb_frames": "false"}}, "sim.perturb_frames", "boolean"),
        ({"robot": {"home_joints": [0, "0.7", 0, -1.79, 0, 0.65, 0]}}, "robot.home_joints.1", "without quotes"),
        # the session's endpoint rules, at load (they were met only when the cell opened its session)
        ({"zenoh": {"tls": {"enabled": True, **_PEM}}}, "zenoh", "['tcp/127.0.0.1:7447'] are not tls/ or quic/"),
        ({"zenoh": {"connect": ["tls/127.0.0.1:7447"]}}, "zenoh", "['tls/127.0.0.1:7447'] need TLS"),
        ({"zenoh": {"connect": ["quic/127.0.0.1:7447"]}}, "zenoh", "['quic/127.0.0.1:7447'] need TLS"),
        ({"zenoh": {"connect": []}}, "zenoh", "neither connect nor listen"),
        ({"zenoh": {"mode": "client", "connect": [], "listen": ["tcp/127.0.0.1:7447"]}}, "zenoh", "client mode"),
        ({"zenoh": {"connect": ["tcp/127.0.0.1:7447 #x"]}}, "zenoh.connect.0", "7447 #x"),
    ],
)
def test_bad_value_names_field_and_value(patch: dict, field: str, value_fragment: str) -> None:
    data = _sim()
    for k, v in patch.items():
        data[k] = {**data.get(k, {}), **v}
    with pytest.raises(ConfigError) as ei:
        cell_config_from_dict(data, source="test.yaml")
    msg = str(ei.value)
    assert "test.yaml" in msg and field in msg and value_fragment in msg, msg


def test_the_real_cell_template_loads_as_a_real_cell_with_the_real_defaults(tmp_path: Path) -> None:
    """``runtime/cells/real.example.yaml``, copied beside its calibration: a real cell with no sim section, the
    real cell's watchdog (not the sim's relaxed one), its calibration file resolved beside the copy; what it
    marks FILL IN is said in it."""
    from runtime.cell_config import SIM_CELL_PATH

    template = SIM_CELL_PATH.with_name("real.example.yaml")
    text = template.read_text()
    assert text.count("FILL IN") >= 4
    copy = tmp_path / "or.yaml"
    copy.write_text(text)
    cfg = load_cell_config(copy)
    assert cfg.kind is CellKind.REAL and cfg.sim is None
    assert cfg.calibration.file == tmp_path / "or-cell-1-calibration.json"
    assert cfg.safety == cell_config_from_dict({"name": "r", "kind": "real", "calibration": {"file": "c"}}).safety
    assert cfg.safety.state_timeout < load_cell_config("sim").safety.state_timeout
    assert cfg.zenoh.connect == ("tcp/127.0.0.1:7447",) and not cfg.zenoh.tls.enabled


def test_real_cell_requires_calibration_and_no_sim_section() -> None:
    with pytest.raises(ConfigError, match="calibration.file"):
        cell_config_from_dict({"name": "r", "kind": "real"})
    with pytest.raises(ConfigError, match="sim"):
        cell_config_from_dict({"name": "r", "kind": "real", "calibration": {"file": "c.yaml"}, "sim": {}})


def test_a_real_cell_refuses_a_recorded_camera() -> None:
    """A recorded scene on a real cell would send the real arm and electrode to where the recorded tissue was."""
    real = {"name": "r", "kind": "real", "calibration": {"file": "c.json"}}
    cell_config_from_dict(real)
    with pytest.raises(ConfigError, match="plans from its live camera") as ei:
        cell_config_from_dict({**real, "camera": {"recording": "scene.db3"}})
    assert "scene.db3" in str(ei.value)


def test_a_real_cell_off_this_machine_needs_mutual_tls(tmp_path: Path) -> None:
    """In plain text, anyone on the cell's network could command the arm and the cautery."""
    real = {"name": "r", "kind": "real", "calibration": {"file": "c.json"}}
    for local in ("tcp/127.0.0.1:7447", "tcp/127.0.1.1:7447", "tcp/[::1]:7447", "tcp/localhost:7447"):
        cell_config_from_dict({**real, "zenoh": {"connect": [local]}})
    cell_config_from_dict({**real, "zenoh": {"connect": ["unixsock-stream//tmp/lbr.sock"]}})
    for remote, where in (
        ({"connect": ["tcp/192.168.1.10:7447"]}, "tcp/192.168.1.10:7447"),
        ({"connect": ["tcp/kuka-pc:7447"]}, "tcp/kuka-pc:7447"),
        ({"connect": ["tcp/127.0.0.1:7447"], "listen": ["tcp/0.0.0.0:7448"]}, "tcp/0.0.0.0:7448"),
        ({"connect": ["udp/[fe80::1]:7447#iface=eth0"]}, "udp/[fe80::1]:7447#iface=eth0"),
    ):
        with pytest.raises(ConfigError, match="reach beyond this machine in plain text") as ei:
            cell_config_from_dict({**real, "zenoh": remote})
        assert where in str(ei.value) and "zenoh.tls" in str(ei.value)
    pem = {n: str(tmp_path / f"{n}.pem") for n in ("root_ca", "cert", "key")}
    cfg = cell_config_from_dict(
        {**real, "zenoh": {"connect": ["tls/192.168.1.10:7447"], "tls": {"enabled": True, **pem}}}
    )
    assert cfg.zenoh.tls.enabled
    # the sim cell runs on this machine by construction: no rule
    sim = cell_config_from_dict({"name": "s", "kind": "sim", "sim": {}, "zenoh": {"connect": ["tcp/10.0.0.2:7447"]}})
    assert sim.zenoh.connect == ("tcp/10.0.0.2:7447",)


def test_file_relative_paths_resolve_against_file(tmp_path: Path) -> None:
    f = tmp_path / "cell.yaml"
    f.write_text(yaml.safe_dump({"name": "r", "kind": "real", "calibration": {"file": "cal/c.yaml"}}))
    cfg = load_cell_config(f)
    assert cfg.calibration.file == tmp_path / "cal" / "c.yaml"
    assert cfg.log.dir == tmp_path / "logs"


def test_relative_tls_files_resolve_against_the_cell_file_from_any_working_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`cautery estop --cell /opt/cell/real.yaml` run from another folder: the PEM files named relative to the
    cell file are found (they were looked up in the working directory: "the e-stop was NOT sent")."""
    from runtime.cell import runtime_endpoints

    cell_dir = tmp_path / "cell"
    (cell_dir / "certs").mkdir(parents=True)
    for n in ("ca", "cert", "key"):
        (cell_dir / "certs" / f"{n}.pem").write_text("-----BEGIN CERTIFICATE-----\n")
    tls = {"enabled": True, "root_ca": "certs/ca.pem", "cert": "certs/cert.pem", "key": str(cell_dir / "certs/key.pem")}
    f = cell_dir / "real.yaml"
    f.write_text(
        yaml.safe_dump(
            {
                "name": "r",
                "kind": "real",
                "calibration": {"file": "c.json"},
                "zenoh": {"connect": ["tls/192.168.1.10:7447"], "tls": tls},
            }
        )
    )
    elsewhere = tmp_path / "home"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    cfg = load_cell_config(f)
    assert cfg.zenoh.tls.enabled
    assert (cfg.zenoh.tls.root_ca, cfg.zenoh.tls.cert, cfg.zenoh.tls.key) == (
        cell_dir / "certs" / "ca.pem",
        cell_dir / "certs" / "cert.pem",
        cell_dir / "certs" / "key.pem",  # an absolute path is kept as written
    )
    ep = runtime_endpoints(cfg.zenoh)  # checks that each file exists
    assert ep.tls_root_ca == cell_dir / "certs" / "ca.pem"


def test_missing_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_cell_config(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="is a directory"):
        load_cell_config(tmp_path)
    binary = tmp_path / "cell.yaml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ConfigError, match="cannot be read as a text file|not valid YAML"):
        load_cell_config(binary)
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_cell_config(bad)
    top = tmp_path / "list.yaml"
    top.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_cell_config(top)


def test_overrides_are_validated() -> None:
    cfg = load_cell_config("sim")
    assert cfg.with_overrides(sim={"seed": 7}).sim.seed == 7
    with pytest.raises(ConfigError, match="sim.seed"):
        cfg.with_overrides(sim={"seed": -1})
    with pytest.raises(ConfigError, match="unknown config section"):
        cfg.with_overrides(bogus={})


@settings(max_examples=200, deadline=None)
@given(
    rate=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**6, 10**6), st.text(max_size=5)),
    speed=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.none()),
)
@example(rate=10, speed=0.0078125)  # found by CI: a tool speed below the default near-tissue speed (0.01 m/s)
def test_validator_accepts_only_in_range_values(rate: object, speed: object) -> None:
    """Property: the config either validates to in-range values or raises ConfigError — nothing else."""
    data = _sim()
    data["control"] = {"rate_hz": rate}
    if speed is not None:
        data["control"]["tool_speed"] = speed
    try:
        cfg = cell_config_from_dict(data)
    except ConfigError as e:
        # a field out of range names it; a tool speed below the near-tissue speed names both
        assert "control." in str(e) or ("tool_speed_near_tissue" in str(e) and "must not exceed" in str(e)), e
        return
    assert 10.0 <= cfg.control.rate_hz <= 1000.0
    assert cfg.control.tool_speed_near_tissue <= cfg.control.tool_speed <= 0.25


def test_whole_numbers_are_reals_and_paths_and_enums_are_text() -> None:
    data = _sim()
    data["control"] = {"rate_hz": 500, "tool_speed": 0.05}
    data["log"] = {"dir": Path("/tmp/x")}
    data["kind"] = CellKind.SIM
    cfg = cell_config_from_dict(data)
    assert cfg.control.rate_hz == 500.0 and isinstance(cfg.control.rate_hz, float)
    assert cfg.log.dir == Path("/tmp/x") and cfg.kind is CellKind.SIM


def test_numpy_values_from_python_callers_are_their_python_values() -> None:
    """A sweep over ``np.arange`` seeds or a box from an array: taken as the numbers they hold (a numpy bool is
    still not a number)."""
    import numpy as np

    cfg = load_cell_config("sim").with_overrides(
        sim={"seed": np.int64(3), "camera_noise": np.float32(0.001)},
        safety={"workspace_min": np.array([-0.15, -0.6, 0.015])},
    )
    assert cfg.sim.seed == 3 and abs(cfg.sim.camera_noise - 0.001) < 1e-9
    assert cfg.safety.workspace_min == (-0.15, -0.6, 0.015)
    with pytest.raises(ConfigError, match="cut.amplitude = True.*true/false is not a number"):
        load_cell_config("sim").with_overrides(cut={"amplitude": np.bool_(True)})


def test_a_yaml_value_that_is_no_config_value_is_named(tmp_path: Path) -> None:
    f = tmp_path / "cell.yaml"
    f.write_text("name: t\nkind: sim\nsim: {}\ncalibration:\n  max_age_days: 2026-01-01\n")
    with pytest.raises(ConfigError, match=r"calibration\.max_age_days = datetime\.date\(2026, 1, 1\)"):
        load_cell_config(f)


def test_a_file_reads_exponents_as_numbers_and_quoted_numbers_as_text(tmp_path: Path) -> None:
    f = tmp_path / "cell.yaml"
    f.write_text("name: t\nkind: sim\nsim: {}\nsafety:\n  state_timeout: 5e-2\n  max_step: 1E-3\n")
    cfg = load_cell_config(f)
    assert cfg.safety.state_timeout == 0.05 and cfg.safety.max_step == 0.001
    f.write_text("name: t\nkind: sim\nsim: {}\nsafety:\n  state_timeout: '5e-2'\n")
    with pytest.raises(ConfigError, match=r"safety\.state_timeout = '5e-2'.*without quotes"):
        load_cell_config(f)


_REAL_FIELDS = [("control", "tool_speed"), ("control", "rate_hz"), ("safety", "max_step"), ("cut", "duration")]


@settings(max_examples=300, deadline=None)
@given(
    where=st.sampled_from(_REAL_FIELDS),
    value=st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.integers(-10**3, 10**3),
        st.booleans(),
        st.text(max_size=6),
        st.none(),
        st.lists(st.floats(0, 1), max_size=2),
    ),
)
@example(where=("control", "tool_speed"), value="0.05")
@example(where=("cut", "duration"), value=True)
def test_a_real_field_takes_only_a_real_number(where: tuple[str, str], value: object) -> None:
    """Property: a number field validates only from a (non-bool) number, and then to exactly that number."""
    section, name = where
    data = _sim()
    data[section] = {name: value}
    if section == "control" and name == "tool_speed":
        data[section]["tool_speed_near_tissue"] = 0.0001
    try:
        cfg = cell_config_from_dict(data)
    except ConfigError as e:
        # the field names itself, or the cross-field rule it broke names it
        assert f"{section}.{name}" in str(e) or (f"  {section}: " in str(e) and name in str(e)), e
        return
    assert type(value) in (int, float), f"{value!r} accepted for {section}.{name}"
    assert getattr(getattr(cfg, section), name) == float(value)


@pytest.mark.parametrize(
    ("text", "key", "lines"),
    [
        # the second value won without a word: a tenfold tool speed
        ("name: t\nkind: sim\nsim: {}\ncontrol:\n  tool_speed: 0.02\n  tool_speed: 0.2\n", "'tool_speed'", (5, 6)),
        ("name: t\nkind: sim\nsim: {}\nsafety: {}\nsim: {seed: 3}\n", "'sim'", (3, 5)),
    ],
)
def test_a_key_written_twice_is_refused_naming_it_and_both_lines(
    tmp_path: Path, text: str, key: str, lines: tuple
) -> None:
    f = tmp_path / "cell.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as ei:
        load_cell_config(f)
    msg = str(ei.value)
    assert f"the key {key} a second time (first on line {lines[0]})" in msg, msg
    assert f'"{f}", line {lines[1]}' in msg, msg


def test_a_merge_key_may_be_overridden_once(tmp_path: Path) -> None:
    """``<<`` merges are not duplicates: the mapping's own key overrides the merged one, as YAML says."""
    h = tmp_path / "override.yaml"
    h.write_text("name: t\nkind: sim\nsim:\n  <<: {seed: 3, perturb_frames: false}\n  seed: 5\n")
    cfg = load_cell_config(h)
    assert cfg.sim is not None and cfg.sim.seed == 5 and cfg.sim.perturb_frames is False
    # an anchored mapping that itself merges and overrides, merged again further down: PyYAML rewrites the
    # anchored node in place when it builds the later mapping first (a check at construction saw a duplicate)
    from runtime.cell_config import parse_config_yaml

    text = "defaults:\n  cut: &cut\n    <<: {speed: 1, depth: 2}\n    speed: 3\ncontrol:\n  <<: *cut\n"
    assert parse_config_yaml(text) == yaml.safe_load(text) == {
        "defaults": {"cut": {"speed": 3, "depth": 2}},
        "control": {"speed": 3, "depth": 2},
    }


def test_an_unknown_field_lists_the_fields_of_its_section() -> None:
    with pytest.raises(ConfigError) as ei:
        cell_config_from_dict({**_sim(), "control": {"toolspeed": 0.05}, "colour": "red"}, source="t.yaml")
    msg = str(ei.value)
    assert "control.toolspeed = 0.05" in msg and "the fields of control are: rate_hz," in msg, msg
    assert "tool_speed," in msg and "colour = 'red'" in msg and "the fields of the top level are: name, kind" in msg
    with pytest.raises(ConfigError) as ei:
        cell_config_from_dict({**_sim(), "sim": {"sed": 3}}, source="t.yaml")
    assert "the fields of sim are:" in str(ei.value) and "seed" in str(ei.value), str(ei.value)


def test_a_rule_over_a_whole_section_names_the_section_not_a_dump_of_it() -> None:
    with pytest.raises(ConfigError) as ei:
        cell_config_from_dict({**_sim(), "control": {"tool_speed": 0.01, "tool_speed_near_tissue": 0.02}})
    line = next(x for x in str(ei.value).splitlines() if x.strip().startswith("control"))
    assert line.startswith("  control: ") and "{" not in line and "tool_speed_near_tissue" in line, line


def _sections(model: type, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    from typing import get_args

    from pydantic import BaseModel

    out = []
    for name, f in model.model_fields.items():
        for t in (f.annotation, *get_args(f.annotation)):
            if isinstance(t, type) and issubclass(t, BaseModel):
                out.append((*prefix, name))
                out += _sections(t, (*prefix, name))
    return out


def test_every_section_written_empty_loads_as_its_defaults() -> None:
    """``log: {}`` was refused: strict validation took the default log folder (a path) for a wrong value."""
    from runtime.cell_config import CellConfig

    sections = _sections(CellConfig)
    assert ("log",) in sections and ("robot", "tool") in sections and ("zenoh", "tls") in sections
    base = cell_config_from_dict(_sim())
    for path in sections:
        data = _sim()
        cur = data
        for k in path[:-1]:
            cur = cur.setdefault(k, {})
        cur[path[-1]] = {}
        assert cell_config_from_dict(data) == base, path


def test_the_cells_tls_files_reach_every_session_made_from_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """One mapping of the ``zenoh.tls`` section (``TlsConfig.session_files``) for the runtime's session, the mock
    KUKA's and the e-stop command's: a session built without the files would not reach a TLS cell at all (the
    e-stop NOT delivered), or — were TLS dropped on one side — talk in plain text."""
    import typer

    import hardware.zenoh_session
    import runtime.estop_sender
    from hardware.zenoh_session import ZenohEndpoints, ZenohMode
    from runtime.cli.estop import estop
    from runtime.cli.sim_rearm import rearm
    from runtime.estop_sender import EStopSendError
    from runtime.zenoh_endpoints import client_endpoints, mock_endpoints, runtime_endpoints

    pem = {n: tmp_path / f"{n}.pem" for n in ("root_ca", "cert", "key")}
    for p in pem.values():
        p.write_text("-----BEGIN CERTIFICATE-----\n")
    raw = {
        "name": "r",
        "kind": "real",
        "calibration": {"file": "c.json"},
        "zenoh": {
            "connect": ["tls/192.168.1.10:7447"],
            "tls": {"enabled": True, **{n: str(p) for n, p in pem.items()}},
        },
    }
    cfg = cell_config_from_dict(raw)
    want = (pem["root_ca"], pem["cert"], pem["key"])

    def files(ep: ZenohEndpoints) -> tuple[Path | None, ...]:
        return ep.tls_root_ca, ep.tls_cert, ep.tls_key

    assert files(runtime_endpoints(cfg.zenoh)) == want
    assert files(mock_endpoints(cfg.zenoh)) == want
    assert files(client_endpoints(cfg.zenoh)) == want
    sent: list[ZenohEndpoints] = []

    def capture(endpoints: ZenohEndpoints, *args: object, **kwargs: object) -> None:
        sent.append(endpoints)
        raise EStopSendError("captured before sending")

    monkeypatch.setattr(runtime.estop_sender, "send_estop", capture)
    cell = tmp_path / "cell.yaml"
    cell.write_text(yaml.safe_dump(raw))
    with pytest.raises(typer.Exit):
        estop(cell=str(cell), reason="test", wait=0.1)
    assert len(sent) == 1 and sent[0].mode is ZenohMode.CLIENT and files(sent[0]) == want
    assert sent[0].connect == ("tls/192.168.1.10:7447",) and sent[0].listen == ()
    # the mock's pendant (`cautery sim rearm`) reaches a sim cell with TLS the same way
    opened: list[ZenohEndpoints] = []

    def capture_session(endpoints: ZenohEndpoints) -> None:
        opened.append(endpoints)
        raise hardware.zenoh_session.HardwareError("captured before opening")

    monkeypatch.setattr(hardware.zenoh_session, "open_session", capture_session)
    sim = {**raw, "kind": "sim", "name": "s", "sim": {}}
    sim.pop("calibration")
    sim_cell = tmp_path / "sim.yaml"
    sim_cell.write_text(yaml.safe_dump(sim))
    with pytest.raises(typer.Exit):
        rearm(cell=str(sim_cell), wait=0.1)
    assert len(opened) == 1 and opened[0].mode is ZenohMode.CLIENT and files(opened[0]) == want
    # TLS off: no files, even when the section names them (and the endpoints are plain tcp/)
    off = cell_config_from_dict(
        {**raw, "zenoh": {"connect": ["tcp/127.0.0.1:7447"], "tls": {**raw["zenoh"]["tls"], "enabled": False}}}
    )
    assert off.zenoh.tls.cert == pem["cert"] and not off.zenoh.tls.enabled
    assert files(runtime_endpoints(off.zenoh)) == files(mock_endpoints(off.zenoh)) == (None, None, None)
    assert files(client_endpoints(off.zenoh)) == (None, None, None)


# the D405's depth modes, written out from librealsense's D405 device description (unit-tests/dds/d405.py)
_D405 = {(1280, 720, f) for f in (5, 15, 30)} | {
    (w, h, f) for w, h in ((848, 480), (640, 480), (640, 360), (480, 270), (424, 240)) for f in (5, 15, 30, 60, 90)
}


@settings(max_examples=300, deadline=None)
@given(
    width=st.sampled_from([424, 480, 640, 848, 1280]),
    height=st.sampled_from([240, 270, 360, 480, 720]),
    fps=st.sampled_from([5, 15, 30, 60, 90]),
)
@example(width=1280, height=720, fps=60).via("the largest size streams at 30 fps at most")
@example(width=848, height=720, fps=30).via("a width and a height of two modes")
def test_a_camera_mode_is_accepted_exactly_when_the_d405_streams_it(width: int, height: int, fps: int) -> None:
    """Each of width, height, fps is a valid value alone; together they must be one of the device's modes —
    else the cell's file is refused now, naming the modes, not at the camera's start on the day of a trial."""
    data = {"name": "s", "kind": "sim", "sim": {}, "camera": {"width": width, "height": height, "fps": fps}}
    if (width, height, fps) in _D405:
        assert cell_config_from_dict(data).camera.width == width
        return
    with pytest.raises(ConfigError) as e:
        cell_config_from_dict(data)
    msg = str(e.value)
    assert f"camera: Value error, width, height, fps: {width}x{height} at {fps} fps is not a depth mode" in msg
    assert "1280x720 at 5/15/30 fps; 848x480 at 5/15/30/60/90 fps" in msg
    recorded = {**data, "camera": {**data["camera"], "recording": "scene.db3"}}  # streams the mode it holds
    assert cell_config_from_dict(recorded).camera.recording is not None


# ------------------------------------------------------------- values that loaded and failed on first use
_SIM = {"name": "s", "kind": "sim", "sim": {}}


@settings(max_examples=300, deadline=None)
@given(ns=st.text(alphabet="ab_1/*$ ", max_size=12))
@example(ns="lbr//x").via("an empty segment: the wire keys refuse it, and `cautery estop` crashed on it")
@example(ns="lbr/").via("a trailing '/'")
@example(ns="robots/left")
def test_a_namespace_loads_exactly_when_the_wire_keys_take_it_as_it_is(ns: str) -> None:
    from hardware.errors import HardwareError
    from hardware.wire_keys import normalize_namespace

    try:
        wire_ok = normalize_namespace(ns) == ns
    except HardwareError:
        wire_ok = False
    data = {**_SIM, "robot": {"namespace": ns}}
    if wire_ok:
        assert cell_config_from_dict(data).robot.namespace == ns
    else:
        with pytest.raises(ConfigError, match="robot.namespace"):
            cell_config_from_dict(data)


def test_a_home_pose_outside_the_joint_limits_less_the_margin_is_refused() -> None:
    import math

    home = [0.0, 0.7034, 0.0, -1.7907, 0.0, 0.6475, 0.0]
    edge = math.radians(120.0 - 5.0)  # A2's limit less the default 5° margin
    ok = cell_config_from_dict({**_SIM, "robot": {"home_joints": [home[0], edge - 1e-6, *home[2:]]}})
    assert ok.robot.home_joints[1] == pytest.approx(edge - 1e-6)
    for bad, joint in (([10.0, *home[1:]], "A1 = 10.0000"), ([home[0], edge + 1e-3, *home[2:]], "A2 = 2.0081")):
        with pytest.raises(ConfigError, match=f"robot.home_joints {joint} rad is outside the med7's limit"):
            cell_config_from_dict({**_SIM, "robot": {"home_joints": bad}})
    with pytest.raises(ConfigError, match="less safety.joint_margin_deg 10.0"):  # a wider margin leaves less
        cell_config_from_dict(
            {**_SIM, "robot": {"home_joints": [home[0], edge - 1e-3, *home[2:]]}, "safety": {"joint_margin_deg": 10}}
        )


def test_a_rate_the_controller_cannot_run_is_refused_by_the_file() -> None:
    """10–19 Hz loaded, then every motion was refused by the executor (its pose feedback needs kp·dt ≤ 1)."""
    from runtime.executor.resolved_rate import RateGains

    slow = {**_SIM, "control": {"rate_hz": 20}, "safety": {"state_timeout": 0.1}}  # two periods: see below
    assert cell_config_from_dict(slow).control.rate_hz == 20
    assert RateGains().kp / 20.0 <= 1.0 and RateGains().kr / 20.0 <= 1.0  # the floor is the executor's own
    with pytest.raises(ConfigError, match=r"control.rate_hz.*greater than or equal to 20"):
        cell_config_from_dict({**_SIM, "control": {"rate_hz": 19.5}})


def test_a_planned_speed_the_supervisor_would_stop_is_refused_by_the_file() -> None:
    ok = cell_config_from_dict({**_SIM, "control": {"tool_speed": 0.05}, "safety": {"max_tool_speed": 0.06}})
    assert ok.safety.max_tool_speed == 0.06
    with pytest.raises(ConfigError, match=r"control.tool_speed 0.05 m/s must be at most safety.max_tool_speed 0.05"):
        cell_config_from_dict({**_SIM, "control": {"tool_speed": 0.05}, "safety": {"max_tool_speed": 0.05}})
    with pytest.raises(ConfigError, match="control.tool_speed 0.05 m/s must be at most safety.max_tool_speed 0.01"):
        cell_config_from_dict({**_SIM, "safety": {"max_tool_speed": 0.01}})


def test_a_sim_attachment_off_the_tissue_is_refused_by_the_file() -> None:
    """It loaded, and each command that opened the cell died in a traceback (SimError from the mock's scene)."""
    assert cell_config_from_dict({**_SIM, "sim": {"attachment": [0.0, -0.4]}}).sim.attachment == (0.0, -0.4)
    with pytest.raises(ConfigError, match=r"sim: Value error, attachment \(5.0, 5.0\) m must lie on the tissue"):
        cell_config_from_dict({**_SIM, "sim": {"attachment": [5.0, 5.0]}})


def test_an_infinite_free_space_floor_is_refused_by_the_file() -> None:
    """``log.min_free_mb: .inf`` loaded, and every trial then refused its log folder."""
    with pytest.raises(ConfigError, match="log.min_free_mb"):
        cell_config_from_dict({**_SIM, "log": {"min_free_mb": float("inf")}})
    assert cell_config_from_dict({**_SIM, "log": {"min_free_mb": 10_000_000}}).log.min_free_mb == 10_000_000


@pytest.mark.parametrize(
    ("patch", "field", "bound"),
    [
        ({"cut": {"amplitude": 0.0081}}, "cut.amplitude 0.0081 m", "0.008 m"),  # 10 mm / 1.25
        ({"cut": {"amplitude": 0.005}, "safety": {"cautery_max_distance": 0.006}}, "cut.amplitude 0.005 m", "0.0048 m"),
        ({"control": {"rate_hz": 20.0}, "safety": {"state_timeout": 0.05}}, "safety.state_timeout 0.05 s", "0.1 s"),
        ({"control": {"rate_hz": 100.0}, "safety": {"state_timeout": 0.019}}, "safety.state_timeout 0.019 s", "0.02 s"),
    ],
    ids=["stroke-past-energy-distance", "stroke-past-a-smaller-distance", "timeout-of-one-period", "just-short"],
)
def test_a_cell_whose_cut_or_watchdog_could_only_fail_in_motion_is_refused_at_load(
    patch: dict[str, dict[str, Any]], field: str, bound: str
) -> None:
    """A stroke wider than the interlock's energy distance (less headroom) ends every trial without a cut; a
    state watchdog of two periods or less stops every motion as stale (helper-60 found both on first use)."""
    with pytest.raises(ConfigError, match=re.escape(field)) as e:
        load_cell_config("sim").with_overrides(**patch)
    assert bound in str(e.value), e.value
    # at the bounds: taken
    ok = load_cell_config("sim").with_overrides(
        cut={"amplitude": 0.008}, control={"rate_hz": 20.0}, safety={"state_timeout": 0.1}
    )
    assert (ok.cut.amplitude, ok.safety.state_timeout) == (0.008, 0.1)


@pytest.mark.parametrize(
    ("patch", "field"),
    [
        ({"control": {"rate_hz": float("nan")}}, "control.rate_hz = nan"),
        ({"control": {"tool_speed": float("inf")}}, "control.tool_speed = inf"),
        ({"safety": {"workspace_max": [0.15, float("nan"), 0.25]}}, "safety.workspace_max.1 = nan"),
        ({"cut": {"duration": float("-inf")}}, "cut.duration = -inf"),
    ],
)
def test_a_non_finite_number_is_named_as_such_not_by_a_bound_it_fails(patch: dict[str, Any], field: str) -> None:
    """helper-59: ``rate_hz: .nan`` was refused with "Input should be less than or equal to 1000" — true of no
    NaN. Every number of a cell file must be finite, and the refusal says that."""
    with pytest.raises(ConfigError) as e:
        load_cell_config("sim").with_overrides(**patch)
    assert f"{field}: Input should be a finite number" in str(e.value), e.value
