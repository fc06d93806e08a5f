"""The cell configuration: one validated YAML file describes a cell, real or mock.

A built-in ``sim`` cell (``runtime/cells/sim.yaml``) is used when no file is given. Every field is validated
when the file is loaded; an invalid file raises :class:`~runtime.errors.ConfigError` naming the dotted field,
the value and what is allowed. Unknown fields are refused (a typo must not silently fall back to a default).

Values are taken as written, not coerced (pydantic's strict mode on the file's JSON form): a number written as
text (``tool_speed: "0.05"``), a ``true`` where a number belongs (it would read as 1) or a ``2.0`` where a
count belongs are refused, not guessed at. A whole number is a valid real (``rate_hz: 500``). Exponents
without a decimal point (``1e-3``, which YAML 1.1 reads as text) are read as numbers.

Units are SI (m, rad, s) unless a field name says otherwise (``*_deg``, ``*_hz``, ``*_mm``).
"""

from __future__ import annotations

import json
import math
import re
from enum import Enum
from pathlib import Path, PurePath
from typing import Annotated, Any, Literal, TypedDict, get_args

import numpy as np
import yaml
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from hardware.cpu_latency import CPU_LATENCY_MAX_US
from hardware.d405_modes import depth_mode_problem
from hardware.robot_description import robot_spec
from hardware.zenoh_session import endpoint_set_problem
from runtime.endpoint_scope import is_loopback_endpoint
from runtime.errors import ConfigError
from sim_mock.errors import SimError
from sim_mock.mock_kuka_ranges import MOCK_ESU_COMMAND_TIMEOUT, MOCK_ESU_RANGES, MOCK_KUKA_RANGES
from sim_mock.scene_params import SceneParams

__all__ = [
    "parse_config_yaml",
    "CellKind",
    "RobotConfig",
    "ToolConfig",
    "DepthFilterConfig",
    "CameraConfig",
    "CalibrationConfig",
    "ModelStackConfig",
    "TlsFiles",
    "TlsConfig",
    "ZenohConfig",
    "ControlConfig",
    "SafetyLimitsConfig",
    "CutConfig",
    "LogConfig",
    "SimSceneConfig",
    "CellConfig",
    "SIM_CELL_PATH",
    "TOOL_SPEED_HEADROOM",
    "CUT_DISTANCE_HEADROOM",
    "STATE_TIMEOUT_PERIODS",
    "load_cell_config",
    "cell_config_from_dict",
]

SIM_CELL_PATH = Path(__file__).with_name("cells") / "sim.yaml"


def _finite(v: Any, name: str) -> None:
    for x in v if isinstance(v, (tuple, list)) else (v,):
        if isinstance(x, float) and not math.isfinite(x):
            raise ValueError(f"{name} must be finite, got {v}")


def _all_finite(v: tuple[float, ...]) -> tuple[float, ...]:
    _finite(v, "every entry")
    return v


Vec3 = Annotated[tuple[float, float, float], AfterValidator(_all_finite), Field(description="3-vector [m] or [rad]")]
WORKSPACE_REACH = 2.0
"""Bound on every workspace-box coordinate [m] (task frame): an LBR Med reaches ~0.8 m, so a larger value is
a box written in millimetres, or no box at all."""
TOOL_SPEED_HEADROOM = 1.2
"""[-] ``safety.max_tool_speed`` must be at least this times ``control.tool_speed``: the command runs a little
ahead of the reference (pose feedback), and a limit at the planned speed itself would stop motions."""

CUT_DISTANCE_HEADROOM = 1.25
"""[-] ``safety.cautery_max_distance`` must be at least this times ``cut.amplitude``: the interlock measures
the tip's distance from the stroke's centre, so a stroke that reaches the distance would cut the energy off
at every stroke end (and latch: the operator must press the enable again) — a trial without a cut."""

STATE_TIMEOUT_PERIODS = 2.0
"""[-] ``safety.state_timeout`` must be at least this many control periods: the loop reads the newest arm
state once a period and stamps it with its previous read (a lower bound of its arrival), so every state looks
at least one period old; a timeout of one period or less stops every motion as stale."""


def _within_headroom(
    value: tuple[str, float], limit: tuple[str, float], headroom: float, unit: str, why: str
) -> None:
    """ValueError unless ``value`` (name, number) is at most ``limit`` (name, number) / ``headroom``, naming
    both, the bound and ``why`` a larger value fails in motion."""
    bound = limit[1] / headroom
    if value[1] > bound:
        raise ValueError(
            f"{value[0]} {value[1]} {unit} must be at most {limit[0]} {limit[1]} {unit} / {headroom} = "
            f"{bound:.4g} {unit}: {why}"
        )


class _Strict(BaseModel):
    # every number finite: a NaN failed the range checks with the bound's message ("rate_hz = nan: Input should be
    # less than or equal to 1000"), now "Input should be a finite number"
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True, allow_inf_nan=False)


class CellKind(str, Enum):
    SIM = "sim"
    REAL = "real"


class ToolConfig(_Strict):
    """Nominal cautery tool: tip offset in ``link_ee`` (the calibrated value lives in the calibration file)."""

    tcp_xyz: Vec3 = (0.0, 0.0, 0.15)
    tcp_rpy: Vec3 = (0.0, 0.0, 0.0)

    @field_validator("tcp_xyz")
    @classmethod
    def _tcp_len(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        n = math.sqrt(sum(c * c for c in v))
        if not 0.0 <= n <= 0.5:
            raise ValueError(f"tool tip offset length must be within [0, 0.5] m, got {n:.4f} m")
        return v


class RobotConfig(_Strict):
    model: Literal["med7", "med14"] = "med7"
    namespace: str = Field(
        "lbr",
        pattern=r"^[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*$",
        description="zenoh key prefix: '/'-separated segments of letters, digits and '_' not starting with a "
        "digit (e.g. 'lbr', 'robots/left'); no empty segment, no leading or trailing '/'",
    )
    home_joints: tuple[float, float, float, float, float, float, float] = (
        0.0, 0.7034, 0.0, -1.7907, 0.0, 0.6475, 0.0,
    )
    tool: ToolConfig = ToolConfig()

    @field_validator("home_joints")
    @classmethod
    def _home(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        _finite(v, "home_joints")
        return v


class DepthFilterConfig(_Strict):
    """D405 post-processing (applied in librealsense's documented order)."""

    decimation: int = Field(1, ge=1, le=8)
    disparity: bool = False
    spatial: bool = True
    spatial_alpha: float = Field(0.5, ge=0.25, le=1.0)
    spatial_delta: int = Field(20, ge=1, le=50)
    temporal: bool = False
    hole_filling: bool = False
    min_depth: float = Field(0.07, ge=0.0, le=1.0, description="[m]")
    max_depth: float = Field(0.5, gt=0.0, le=2.0, description="[m]")

    @model_validator(mode="after")
    def _range(self) -> DepthFilterConfig:
        if self.min_depth >= self.max_depth:
            raise ValueError(f"min_depth {self.min_depth} m must be < max_depth {self.max_depth} m")
        return self


class CameraConfig(_Strict):
    serial: str = Field("", description="device serial; empty on a real cell picks the only D405 attached")
    width: Literal[424, 480, 640, 848, 1280] = 848
    height: Literal[240, 270, 360, 480, 720] = 480
    fps: Literal[5, 15, 30, 60, 90] = 30
    recording: Path | None = Field(None, description="play a recorded .db3 instead of a live device")
    filters: DepthFilterConfig = DepthFilterConfig()

    @field_validator("recording")
    @classmethod
    def _db3(cls, v: Path | None) -> Path | None:
        if v is not None and v.suffix != ".db3":
            raise ValueError(f"recording must be a rosbag2 .db3 file, got {str(v)!r}")
        return v

    @model_validator(mode="after")
    def _d405_mode(self) -> CameraConfig:
        """width × height at fps must be one of the D405's depth modes (librealsense refuses any other at start);
        a recording streams the mode it holds, and these are not used."""
        if self.recording is None and (problem := depth_mode_problem(self.width, self.height, self.fps)):
            raise ValueError(f"width, height, fps: {problem}")
        return self


class CalibrationConfig(_Strict):
    file: Path | None = Field(None, description="calibration file; sim cells generate one when None")
    max_age_days: float = Field(30.0, gt=0.0, le=3650.0)


class ModelStackConfig(_Strict):
    stack: Path | None = Field(None, description="ONNX stack folder; None = the shipped default stack")
    rollouts: int | None = Field(None, ge=1, le=10_000, description="None = the manifest's value")
    horizon: int | None = Field(None, ge=1, le=1000, description="None = the manifest's value")


class TlsFiles(TypedDict):
    """A cell's TLS files as :class:`~hardware.zenoh_session.ZenohEndpoints`'s keyword arguments."""

    tls_root_ca: Path | None
    tls_cert: Path | None
    tls_key: Path | None


class TlsConfig(_Strict):
    enabled: bool = False
    root_ca: Path | None = None
    cert: Path | None = None
    key: Path | None = None

    @model_validator(mode="after")
    def _files(self) -> TlsConfig:
        if self.enabled:
            missing = [n for n in ("root_ca", "cert", "key") if getattr(self, n) is None]
            if missing:
                raise ValueError(f"TLS enabled but {missing} not given (mutual TLS needs all three)")
        return self

    def session_files(self) -> TlsFiles:
        """The PEM files as :class:`~hardware.zenoh_session.ZenohEndpoints` takes them (``tls_root_ca``,
        ``tls_cert``, ``tls_key``): the three when TLS is enabled, None each when it is not — the one mapping
        of this section to a session, for the runtime, the mock and the e-stop command alike."""
        on = self.enabled
        return {
            "tls_root_ca": self.root_ca if on else None,
            "tls_cert": self.cert if on else None,
            "tls_key": self.key if on else None,
        }


_ENDPOINT = r"^(tcp|udp|tls|quic|unixsock-stream)/\S+$"  # as hardware.zenoh_session: no spaces


class ZenohConfig(_Strict):
    """Explicit zenoh session settings: no multicast scouting, fixed endpoints.

    A real cell whose endpoints leave the machine (not
    :func:`runtime.endpoint_scope.is_loopback_endpoint`) must enable mutual TLS: in plain text, anyone on that
    network could publish joint commands, cautery commands or an e-stop release, or read the arm's state.
    """

    mode: Literal["peer", "client"] = "peer"
    connect: tuple[Annotated[str, Field(pattern=_ENDPOINT)], ...] = ("tcp/127.0.0.1:7447",)
    listen: tuple[Annotated[str, Field(pattern=_ENDPOINT)], ...] = ()
    multicast_scouting: bool = False
    tls: TlsConfig = TlsConfig()

    @model_validator(mode="after")
    def _endpoint_set(self) -> ZenohConfig:
        # the session's own rules (hardware.zenoh_session), here so a file is refused when it is loaded
        problem = endpoint_set_problem(self.mode, self.connect, self.listen, tls=self.tls.enabled)
        if problem is not None:
            raise ValueError(problem)
        return self


class ControlConfig(_Strict):
    rate_hz: float = Field(
        200.0,
        ge=20.0,
        le=1000.0,
        description="setpoint rate [Hz]; lbr_fri_ros2_stack default; at least 20 Hz (the resolved-rate "
        "controller's pose feedback, 20 /s, must stay below one per period)",
    )
    max_deadline_misses: int = Field(10, ge=0, le=1000, description="consecutive misses before a fault")
    realtime_priority: int | None = Field(
        50,
        ge=1,
        le=99,
        description="SCHED_FIFO priority of the control thread (lbr_fri_ros2_stack's controller manager: 50); "
        "null keeps the default policy; refused by the OS -> default policy and a warning",
    )
    io_thread_priority: int | None = Field(
        49,
        ge=1,
        le=99,
        description="SCHED_FIFO priority of the process's I/O threads (zenoh's runtime and callback threads, "
        "the cautery keep-alive) while the control loop runs real-time, below realtime_priority: a "
        "default-policy thread preempted while holding the interpreter lock (or a lock the loop takes) delays "
        "the loop; null leaves them at their own policy",
    )
    cpu_latency_us: int | None = Field(
        0,
        ge=0,
        le=CPU_LATENCY_MAX_US,
        description="while the control loop runs, no CPU enters an idle state slower to wake than this [µs] "
        "(Linux PM QoS, /dev/cpu_dma_latency, as cyclictest does); 0: the CPUs poll when idle (more power, "
        "a steadier period); null leaves the idle states alone; refused by the OS -> a warning",
    )
    cpu: Annotated[int, Field(ge=0, le=4095)] | Literal["last"] | None = Field(
        None,
        description="the CPU the control thread runs on, alone among the cell's busy work (a CPU number, e.g. an "
        "isolcpus one; 'last': the highest CPU the process may use, when it may use two or more; null: any). "
        "A sim cell's mock KUKA then runs on the other CPUs. 'last' knows no core types: on a machine with "
        "efficiency cores or hyper-threads, name a performance core. Refused by the OS -> a warning",
    )
    tool_speed: float = Field(0.05, gt=0.0, le=0.25, description="Cartesian tip speed limit [m/s]")
    tool_speed_near_tissue: float = Field(
        0.01, gt=0.0, le=0.05, description="[m/s] within near_tissue_radius of the target"
    )
    near_tissue_radius: float = Field(0.03, ge=0.0, le=0.2, description="[m] around the final target")
    tool_acceleration: float = Field(0.25, gt=0.0, le=2.0, description="[m/s^2]")
    tool_jerk: float = Field(2.0, gt=0.0, le=50.0, description="[m/s^3]")
    retract_height: float = Field(0.08, ge=0.02, le=0.3, description="[m] above the cut point, task frame z")
    start_tolerance: float = Field(
        0.03,
        gt=0.0,
        le=0.1,
        description="[m] the tool tip must be this close to the model stack's start position when a trial "
        "captures its frame (the paper's fixed initial pose): a tool elsewhere — over the tissue after a "
        "retract — would be in the camera's view and the plan's first waypoint far from it",
    )

    @model_validator(mode="after")
    def _slow_near_tissue(self) -> ControlConfig:
        if self.tool_speed_near_tissue > self.tool_speed:
            raise ValueError(
                f"tool_speed_near_tissue ({self.tool_speed_near_tissue} m/s) must not exceed tool_speed "
                f"({self.tool_speed} m/s): the motion near the tissue is the slower one"
            )
        return self

    @model_validator(mode="after")
    def _io_below_loop(self) -> ControlConfig:
        rp, ip = self.realtime_priority, self.io_thread_priority
        if rp is not None and ip is not None and ip >= rp:
            raise ValueError(
                f"io_thread_priority ({ip}) must be below realtime_priority ({rp}): the I/O threads must never "
                "preempt the control loop (or null to leave them alone)"
            )
        return self


class SafetyLimitsConfig(_Strict):
    joint_margin_deg: float = Field(5.0, ge=1.0, le=30.0)
    joint_velocity_scale: float = Field(0.5, gt=0.0, le=1.0, description="fraction of the data-sheet limit")
    joint_acceleration: float = Field(5.0, gt=0.0, le=50.0, description="[rad/s^2]")
    max_step: float = Field(0.005, gt=0.0, le=0.05, description="per-setpoint joint step [rad]")
    max_tool_speed: float = Field(0.1, gt=0.0, le=0.5, description="[m/s]")
    # the floor: 10 mm below the reference cell's table top (task z 0.025, the fixture's mark plane) — the
    # calibration routines touch marks on the table while the task frame is known only nominally
    workspace_min: Vec3 = (-0.15, -0.6, 0.015)
    workspace_max: Vec3 = (0.15, -0.2, 0.25)
    min_manipulability: float = Field(0.02, ge=0.0, le=1.0)
    state_timeout: float = Field(0.05, gt=0.0, le=1.0, description="arm state watchdog [s]")
    max_tracking_error: float = Field(0.02, gt=0.0, le=0.5, description="commanded vs measured [rad]")
    cautery_max_distance: float = Field(0.01, gt=0.0, le=0.05, description="tip to target while energised [m]")
    stop_jerk: float = Field(50.0, gt=0.0, le=1000.0, description="joint jerk of the safe stop [rad/s^3]")
    max_plan_age: float = Field(
        120.0,
        gt=0.0,
        le=3600.0,
        description="[s] from the depth frame's capture to the motion's start; an older plan is refused (the "
        "tissue may have moved while the plan waited for the operator)",
    )

    @model_validator(mode="after")
    def _box(self) -> SafetyLimitsConfig:
        for name, corner in (("workspace_min", self.workspace_min), ("workspace_max", self.workspace_max)):
            for axis, v in zip("xyz", corner, strict=True):
                if abs(v) > WORKSPACE_REACH:
                    raise ValueError(
                        f"{name}.{axis} {v} is outside ±{WORKSPACE_REACH} m: the workspace box is in metres in "
                        "the task frame (written in millimetres?)"
                    )
        for i, axis in enumerate("xyz"):
            if self.workspace_min[i] >= self.workspace_max[i]:
                raise ValueError(
                    f"workspace_min.{axis} {self.workspace_min[i]} must be < workspace_max.{axis} "
                    f"{self.workspace_max[i]} (task frame, m)"
                )
        return self


class CutConfig(_Strict):
    """The heuristic cutting motion: left/right oscillation about the estimated attachment point."""

    amplitude: float = Field(0.004, gt=0.0, le=0.02, description="[m] half stroke")
    frequency: float = Field(1.0, gt=0.0, le=5.0, description="[Hz]")
    duration: float = Field(3.0, gt=0.0, le=30.0, description="[s]")
    depth: float = Field(0.0, ge=0.0, le=0.005, description="[m] below the planned end point")


class LogConfig(_Strict):
    # not re-validated: strict validation of the file's JSON form takes a path only as text, so an empty
    # ``log: {}`` section failed on the default itself
    dir: Path = Field(Path("logs"), validate_default=False)
    min_free_mb: float = Field(500.0, ge=0.0, le=10_000_000.0, description="[MB] free on the log's disk")


class SimSceneConfig(_Strict):
    """Parameters of the mock cell's tissue scene and virtual camera."""

    seed: int = Field(0, ge=0, le=2**31 - 1)
    tissue_size: tuple[float, float] = (0.20, 0.20)
    stiffness: float = Field(1.0, ge=0.01, le=100.0, description="relative stiffness [-]")
    attachment: Annotated[tuple[float, float], AfterValidator(_all_finite)] | None = Field(
        None, description="override (x, y) in task frame [m]"
    )
    lift_height: float = Field(0.06, ge=0.0, le=0.2, description="[m]")
    camera_noise: float = Field(0.0005, ge=0.0, le=0.02, description="depth noise std at 0.3 m [m]")
    perturb_frames: bool = Field(
        False,
        description="draw the true camera pose, tool and task frame perturbed from nominal (seeded by 'seed'; "
        "see sim_mock.cell_truth); False = exactly nominal",
    )
    mock_command_timeout: float = Field(
        0.1,
        ge=MOCK_KUKA_RANGES["command_timeout"][0],
        le=MOCK_KUKA_RANGES["command_timeout"][1],
        description="the mock KUKA's command watchdog [s]: no command for this long in COMMANDING_ACTIVE → it "
        "holds and leaves commanding, as the real arm's FRI does (`cautery sim kuka --cell` and the mock a sim "
        "cell spawns use it; --command-timeout overrides)",
    )
    mock_esu_command_timeout: float = Field(
        MOCK_ESU_COMMAND_TIMEOUT,
        ge=MOCK_ESU_RANGES["command_timeout"][0],
        le=MOCK_ESU_RANGES["command_timeout"][1],
        description="the mock electrosurgical unit's watchdog [s]: energised and no cautery command for this long → "
        "off, latched; 0.25 s, the runtime's cautery lease, bounds the energy after the runtime dies mid-cut "
        "(`cautery sim kuka --cell` and the mock a sim cell spawns use it; --esu-command-timeout overrides)",
    )

    @field_validator("tissue_size")
    @classmethod
    def _size(cls, v: tuple[float, float]) -> tuple[float, float]:
        if not (0.07 <= v[0] <= 0.5 and 0.0725 <= v[1] <= 0.5):
            raise ValueError(
                "tissue_size must be within [0.07, 0.5] x [0.0725, 0.5] m (it must hold the attachment "
                f"rectangle), got {v}"
            )
        return v

    @model_validator(mode="after")
    def _scene(self) -> SimSceneConfig:
        """The scene the mock builds from these values (an attachment off the tissue is refused here, not by
        the mock when a command opens the cell)."""
        try:
            SceneParams(
                seed=self.seed,
                tissue_size=self.tissue_size,
                stiffness=self.stiffness,
                attachment=self.attachment,
                lift_height=self.lift_height,
            )
        except SimError as e:
            raise ValueError(str(e)) from e
        return self


class CellConfig(_Strict):
    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$")
    kind: CellKind
    robot: RobotConfig = RobotConfig()
    camera: CameraConfig = CameraConfig()
    calibration: CalibrationConfig = CalibrationConfig()
    models: ModelStackConfig = ModelStackConfig()
    zenoh: ZenohConfig = ZenohConfig()
    control: ControlConfig = ControlConfig()
    safety: SafetyLimitsConfig = SafetyLimitsConfig()
    cut: CutConfig = CutConfig()
    log: LogConfig = LogConfig()
    sim: SimSceneConfig | None = None

    @model_validator(mode="after")
    def _home_within_margins(self) -> CellConfig:
        """The home pose inside the joint limits less the supervisor's margin: every motion starts there."""
        q_max = robot_spec(self.robot.model).q_max
        margin = math.radians(self.safety.joint_margin_deg)
        for i, (q, limit) in enumerate(zip(self.robot.home_joints, q_max, strict=True)):
            if abs(q) > limit - margin:
                raise ValueError(
                    f"robot.home_joints A{i + 1} = {q:.4f} rad is outside the {self.robot.model}'s limit "
                    f"±{limit:.4f} rad less safety.joint_margin_deg {self.safety.joint_margin_deg}° "
                    f"(±{limit - margin:.4f} rad): the supervisor would refuse every motion from it"
                )
        return self

    @model_validator(mode="after")
    def _speed_under_the_supervisors(self) -> CellConfig:
        """The reference's tool speed below the supervisor's tool speed limit, with room for tracking."""
        _within_headroom(
            ("control.tool_speed", self.control.tool_speed),
            ("safety.max_tool_speed", self.safety.max_tool_speed),
            TOOL_SPEED_HEADROOM,
            "m/s",
            "the supervisor would stop every motion that reaches the planned speed (the command overshoots the "
            "reference a little)",
        )
        return self

    @model_validator(mode="after")
    def _stroke_inside_the_energy_distance(self) -> CellConfig:
        """The cut's stroke well inside the distance the interlock allows energy at (its ends stay energised)."""
        _within_headroom(
            ("cut.amplitude", self.cut.amplitude),
            ("safety.cautery_max_distance", self.safety.cautery_max_distance),
            CUT_DISTANCE_HEADROOM,
            "m",
            "the interlock would turn the energy off at every stroke end and latch until the enable is pressed "
            "again (a trial without a cut)",
        )
        return self

    @model_validator(mode="after")
    def _state_timeout_over_the_period(self) -> CellConfig:
        """The arm state watchdog longer than the age every state has when the loop reads it (one period)."""
        bound = STATE_TIMEOUT_PERIODS / self.control.rate_hz
        if self.safety.state_timeout < bound:
            raise ValueError(
                f"safety.state_timeout {self.safety.state_timeout} s must be at least {STATE_TIMEOUT_PERIODS:g} "
                f"control periods at control.rate_hz {self.control.rate_hz:g} ({bound:.4g} s): the loop reads the "
                "arm state once a period, so every state is up to a period old when checked and the watchdog would "
                "stop every motion as stale (raise the timeout or the rate)"
            )
        return self

    @model_validator(mode="after")
    def _kind(self) -> CellConfig:
        if self.kind == CellKind.SIM and self.sim is None:
            raise ValueError("a sim cell needs a 'sim' section")
        if self.kind == CellKind.REAL:
            if self.sim is not None:
                raise ValueError("a real cell must not have a 'sim' section")
            if self.calibration.file is None:
                raise ValueError("a real cell needs calibration.file")
            if self.zenoh.multicast_scouting:
                raise ValueError("a real cell must not use multicast scouting (zenoh.multicast_scouting)")
            remote = [e for e in self.zenoh.connect + self.zenoh.listen if not is_loopback_endpoint(e)]
            if remote and not self.zenoh.tls.enabled:
                raise ValueError(
                    f"a real cell's zenoh endpoints {remote} reach beyond this machine in plain text: anyone on "
                    "that network could command the arm and the cautery; enable zenoh.tls (mutual TLS: root_ca, "
                    "cert, key; endpoints tls/…) or run the zenoh bridge on this machine (tcp/127.0.0.1:…)"
                )
            if self.camera.recording is not None:
                raise ValueError(
                    f"a real cell plans from its live camera, got camera.recording {str(self.camera.recording)!r}: "
                    "a recorded scene would send the real arm and electrode to where the recorded tissue was "
                    "(recordings feed hardware.realsense.RealSenseCamera directly; a trial's own frames are "
                    "replayed with 'cautery replay')"
                )
        return self

    def with_overrides(self, **sections: dict[str, Any]) -> CellConfig:
        """A validated copy with sections updated, e.g. ``with_overrides(sim={"seed": 3})``."""
        data = self.model_dump(mode="python")
        for key, patch in sections.items():
            if key not in data:
                raise ConfigError(f"unknown config section {key!r}; valid: {sorted(data)}")
            if isinstance(data[key], dict):
                data[key] = {**data[key], **patch}
            else:
                data[key] = patch
        return cell_config_from_dict(data, source=f"{self.name} with overrides")


_TYPE_ERRORS = frozenset({"float_type", "int_type", "bool_type", "int_from_float", "float_parsing", "int_parsing"})


def _section_model(loc: tuple[Any, ...]) -> type[BaseModel] | None:
    """The config model that holds the fields at ``loc`` (a section path, e.g. ``("control", "cut")``), or None."""
    model: type[BaseModel] = CellConfig
    for part in loc:
        field = model.model_fields.get(str(part))
        if field is None:
            return None
        candidates = [field.annotation, *get_args(field.annotation)]
        sub = next((c for c in candidates if isinstance(c, type) and issubclass(c, BaseModel)), None)
        if sub is None:
            return None
        model = sub
    return model


def _format_errors(e: ValidationError, source: str) -> str:
    lines = [f"invalid cell config {source}:"]
    for err in e.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "<root>"
        value = err.get("input")
        hint = ""
        if err["type"] in _TYPE_ERRORS and isinstance(value, str):
            hint = " (written as text: write the value without quotes)"
        elif err["type"] in _TYPE_ERRORS and isinstance(value, bool):
            hint = " (true/false is not a number)"
        elif err["type"] == "extra_forbidden":
            section = _section_model(tuple(err["loc"][:-1]))
            if section is not None:
                where = ".".join(str(p) for p in err["loc"][:-1]) or "the top level"
                hint = f"; the fields of {where} are: {', '.join(section.model_fields)}"
        if isinstance(value, dict):  # a rule over a whole section: the rule names its fields, not the dump
            lines.append(f"  {loc}: {err['msg']}{hint}")
            continue
        shown = repr(value)
        if len(shown) > 80:
            shown = shown[:77] + "..."
        lines.append(f"  {loc} = {shown}: {err['msg']}{hint}")
    return "\n".join(lines)


def _plain(value: Any, loc: str) -> Any:
    """``value`` as JSON data (mappings with text keys, lists, text, numbers, booleans, null); paths and enums
    become their text, numpy scalars and arrays their Python values. ``ConfigError`` naming ``loc`` for anything
    else (a YAML date, a set, a binary string)."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, np.generic):  # a numpy scalar: its Python value (np.bool_ stays a bool: refused as a number)
        return value.item()
    if isinstance(value, np.ndarray):
        return _plain(value.tolist(), loc)
    if isinstance(value, Enum):
        return value.value
    if isinstance(value, PurePath):
        return str(value)
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise ConfigError(f"{loc}: key {k!r} is a {type(k).__name__}, expected a field name (text)")
            out[k] = _plain(v, f"{loc}.{k}" if loc else k)
        return out
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{loc}.{i}") for i, v in enumerate(value)]
    raise ConfigError(
        f"{loc or '<root>'} = {value!r}: a {type(value).__name__} is not a config value "
        "(expected a number, text, true/false, null, a list or a mapping)"
    )


def cell_config_from_dict(data: dict[str, Any], source: str = "<dict>") -> CellConfig:
    """Validate a mapping into a :class:`CellConfig`; ``ConfigError`` naming field, value and rule.

    Strict: the values are taken as written (module docstring) — the mapping is validated in its JSON form,
    so lists stand for tuples and text for paths and enums, and nothing else is converted.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"cell config {source}: expected a mapping at the top level, got {type(data).__name__}")
    try:
        plain = _plain(data, "")
    except ConfigError as e:
        raise ConfigError(f"invalid cell config {source}: {e}") from e
    try:
        return CellConfig.model_validate_json(json.dumps(plain, allow_nan=True), strict=True)
    except ValidationError as e:
        raise ConfigError(_format_errors(e, source)) from e


class _YamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader, but ``1e-3`` (an exponent without a decimal point) is a number, as in YAML 1.2 and
    JSON: YAML 1.1 reads it as text, which the strict config would then refuse. And a key written twice in one
    mapping is an error, as YAML 1.2 says (PyYAML keeps the last one: ``tool_speed: 0.02`` then ``tool_speed:
    0.2`` would run at the second without a word); a key from a ``<<`` merge may still be overridden."""

    def get_single_data(self) -> Any:
        # checked on the composed tree, before anything is constructed: PyYAML's merge (``<<``) rewrites an
        # anchored mapping in place when another mapping that merges it is built first
        node = self.get_single_node()
        if node is None:
            return None
        _refuse_duplicate_keys(node)
        return self.construct_document(node)


def _refuse_duplicate_keys(root: yaml.Node) -> None:
    """``ConstructorError`` naming the first key written twice in one mapping of the tree (merge keys and
    their overrides excepted; keys compared as written, with their resolved tag)."""
    seen_nodes: set[int] = set()
    stack = [root]
    while stack:
        node = stack.pop()
        if id(node) in seen_nodes:  # an alias of a node already checked
            continue
        seen_nodes.add(id(node))
        if isinstance(node, yaml.MappingNode):
            first: dict[tuple[str, str], yaml.Mark] = {}
            for key_node, value_node in node.value:
                stack += [key_node, value_node]
                if key_node.tag == "tag:yaml.org,2002:merge" or not isinstance(key_node, yaml.ScalarNode):
                    continue
                key = (key_node.tag, key_node.value)
                if key in first:
                    raise yaml.constructor.ConstructorError(
                        "while constructing a mapping",
                        node.start_mark,
                        f"found the key {key_node.value!r} a second time (first on line {first[key].line + 1}); "
                        "each key may appear once",
                        key_node.start_mark,
                    )
                first[key] = key_node.start_mark
        elif isinstance(node, yaml.SequenceNode):
            stack += node.value


_YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+$"), list("-+0123456789")
)


def parse_config_yaml(text: str | bytes | Any) -> Any:
    """YAML text (or a readable text stream) as data, read the way a cell file is: ``1e-3`` a number, a key
    written twice an error (``yaml.YAMLError``, naming the key and its lines)."""
    return yaml.load(text, Loader=_YamlLoader)  # noqa: S506 - a SafeLoader


def load_cell_config(cell: str | Path | None = None) -> CellConfig:
    """Load a cell: ``None`` or ``"sim"`` → the built-in sim cell; otherwise a YAML file path.

    Relative paths inside the file (calibration, stack, log dir, recording, the zenoh TLS files) are resolved
    against the file's folder, except in the built-in sim cell, where the log dir is relative to the working
    directory.
    """
    if cell is None or str(cell) == "sim":
        path, builtin = SIM_CELL_PATH, True
    else:
        path, builtin = Path(cell), False
    if path.is_dir():
        raise ConfigError(f"cell config {str(path)!r} is a directory; expected 'sim' or a YAML file path")
    if not path.is_file():
        raise ConfigError(f"cell config file {str(path)!r} does not exist (use 'sim' or a YAML file path)")
    try:
        with path.open(encoding="utf-8") as f:  # a stream with a name: YAML errors name the file and line
            data = parse_config_yaml(f)
    except yaml.YAMLError as e:
        raise ConfigError(f"cell config {str(path)!r} is not valid YAML: {e}") from e
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"cell config {str(path)!r} cannot be read as a text file: {e}") from e
    cfg = cell_config_from_dict(data, source=repr(str(path)))
    if builtin:
        return cfg
    base = path.resolve().parent

    def rel(p: Path | None) -> Path | None:
        return None if p is None or p.is_absolute() else base / p

    patch: dict[str, dict[str, Any]] = {}
    if (p := rel(cfg.calibration.file)) is not None:
        patch["calibration"] = {"file": p}
    if (p := rel(cfg.models.stack)) is not None:
        patch["models"] = {"stack": p}
    if (p := rel(cfg.camera.recording)) is not None:
        patch["camera"] = {"recording": p}
    if (p := rel(cfg.log.dir)) is not None:
        patch["log"] = {"dir": p}
    tls = cfg.zenoh.tls
    tls_rel = {n: q for n in ("root_ca", "cert", "key") if (q := rel(getattr(tls, n))) is not None}
    if tls_rel:  # the PEM files beside the cell file, wherever the command runs (`cautery estop` from ~)
        patch["zenoh"] = {"tls": {**tls.model_dump(mode="python"), **tls_rel}}
    return cfg.with_overrides(**patch) if patch else cfg
