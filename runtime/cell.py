"""The cell factory: the one place that chooses between real and mock hardware.

``open_cell(config)`` returns a :class:`Cell` holding the camera, the arm link, the cautery line, the robot
kinematics with the calibrated tool, the calibrated frames, the e-stop latch (fed over zenoh) and, in the sim
cell only, the scene's ground truth. Everything else in the runtime sees the ``hardware`` Protocols only.

Sim cell: the camera is the virtual D405 filming a tissue scene generated from ``config.sim``; the arm and the
electrosurgical unit are the mock KUKA process (``cautery sim kuka``), spawned here when none answers on the
cell's endpoint (``spawn_mock``), reached over the same zenoh wire as the real cell; the mock ESU is told the
scene's true attachment point over the sim-only key ``<ns>/sim/truth`` so it can register the cut. The sim cell's
frames are its true geometry (nominal unless a calibration file is configured).

Real cell: the RealSense D405 (by serial: a ``.db3`` recording is refused by the config), the arm over zenoh
(lbr_fri_ros2_stack via zenoh-bridge-ros2dds), the cautery adapter over zenoh; the calibration file is loaded
and refused when missing, malformed, for another camera or robot, above its residual bounds or stale.
"""

from __future__ import annotations

import logging
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from datetime import timedelta
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

from hardware.arm import Arm
from hardware.camera import Camera
from hardware.cautery import CauteryUnit
from hardware.command_claim import CommandClaim
from hardware.cpu_affinity import available_cpus, rest_of_cell_cpus
from hardware.errors import DeviceTimeoutError, HardwareError
from hardware.kinematics import RobotKinematics
from hardware.ros_messages import MsgType, decode, encode, header, new
from hardware.wire_keys import ProjectTopic, WireKeys
from hardware.zenoh_arm import ZenohArm
from hardware.zenoh_cautery import ZenohCautery
from hardware.zenoh_session import open_session, put_blocking
from runtime.cell_config import CellConfig, CellKind
from runtime.errors import CauteryRuntimeError
from runtime.estop_acknowledger import latch_query_handler
from runtime.exit_guard import watch_cell
from runtime.zenoh_endpoints import ADDRESS_IN_USE, client_endpoints, runtime_endpoints
from safety.estop import EStopLatch, EStopSource

__all__ = [
    "CellError",
    "CommandClaimRefused",
    "CellFrames",
    "SimTruth",
    "Cell",
    "runtime_endpoints",
    "tool_transform",
    "open_camera",
    "open_cell",
    "CUT_RADIUS",
    "CUT_DWELL",
    "wait_commandable",
    "rearm_hint",
    "terminate_process",
]

#: The mock ESU registers the cut when the energised tip stays within this radius of the attachment [m] ...
CUT_RADIUS = 0.005
#: ... for this long, summed within one energised burst [s] (see ``sim_mock.cut_physics``).
CUT_DWELL = 1.0


class CellError(CauteryRuntimeError):
    """The cell could not be opened (a device missing, the mock not answering, bad calibration)."""


class CommandClaimRefused(CellError):
    """The arm's command claim was not granted (another runtime commands it, or the claim could not be
    confirmed): nothing was sent (:mod:`hardware.command_claim`)."""


def _check_T(T: npt.ArrayLike, name: str) -> npt.NDArray[np.float64]:
    a = np.asarray(T, dtype=np.float64)
    if a.shape != (4, 4) or not np.all(np.isfinite(a)):
        raise CellError(f"{name} must be a finite 4x4 transform, got shape {a.shape}")
    R = a[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0 or not np.allclose(a[3], [0, 0, 0, 1]):
        raise CellError(f"{name} is not a rigid transform")
    a = a.copy()
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class CellFrames:
    """The calibrated frames of a cell (``T_a_b`` maps frame-b coordinates to frame a), [m], each (4, 4).

    Attributes:
        T_base_task: the models' task frame in the robot base.
        T_base_camera: the D405 depth optical frame in the robot base.
        T_flange_tcp: the cautery tip in ``link_ee``.
        source: where they came from (``"sim-truth"`` or the calibration file path).
    """

    T_base_task: npt.NDArray[np.float64]
    T_base_camera: npt.NDArray[np.float64]
    T_flange_tcp: npt.NDArray[np.float64]
    source: str

    def __post_init__(self) -> None:
        for name in ("T_base_task", "T_base_camera", "T_flange_tcp"):
            object.__setattr__(self, name, _check_T(getattr(self, name), name))

    @property
    def T_task_camera(self) -> npt.NDArray[np.float64]:
        """Camera in the task frame, inv(T_base_task) @ T_base_camera [m], shape (4, 4)."""
        return np.linalg.inv(self.T_base_task) @ self.T_base_camera

    def task_to_base(self, p_task: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Points from the task frame to the base frame [m], shape (..., 3)."""
        p = np.asarray(p_task, dtype=np.float64)
        return p @ self.T_base_task[:3, :3].T + self.T_base_task[:3, 3]

    def base_to_task(self, p_base: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Points from the base frame to the task frame [m], shape (..., 3)."""
        p = np.asarray(p_base, dtype=np.float64)
        R, t = self.T_base_task[:3, :3], self.T_base_task[:3, 3]
        return (p - t) @ R


@dataclass(frozen=True)
class SimTruth:
    """Ground truth of the sim cell — for evaluation and the mock hardware only, never for planning.

    Attributes:
        scene: the generated tissue scene (``sim_mock.scene.Scene``).
        attachment_task: true attachment point [m], task frame, shape (3,).
        attachment_base: the same in the base frame [m], shape (3,).
        frames: the true frames of the mock cell.
    """

    scene: Any
    attachment_task: npt.NDArray[np.float64]
    attachment_base: npt.NDArray[np.float64]
    frames: CellFrames


def tool_transform(xyz: tuple[float, float, float], rpy: tuple[float, float, float]) -> npt.NDArray[np.float64]:
    """``T_flange_tcp`` from a tip offset [m] and URDF roll-pitch-yaw [rad], shape (4, 4)."""
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    T[:3, 3] = xyz
    return T


@dataclass
class Cell:
    """An opened cell. Use as a context manager; closing disables the cautery first, then releases the rest.

    Attributes:
        config: the validated cell configuration.
        frames: calibrated frames (what the runtime believes).
        kinematics: Pinocchio model of the arm with the calibrated tool.
        urdf: that model's URDF text (the safety supervisor builds its own model from it).
        session: the zenoh session shared by the arm, cautery and e-stop links.
        arm, cautery, camera: the hardware behind its Protocols.
        estop: latched by any e-stop message on ``<ns>/estop`` (and by the CLI).
        keys: the wire's key expressions.
        truth: sim cell only — the ground truth (evaluation and mock hardware only).
        mock_process: sim cell only — the mock KUKA process this cell spawned (None if one was running).
        command_claim: this process's claim to command the arm (:class:`hardware.command_claim.CommandClaim`),
            held while the cell is open; None when opened with ``claim_command=False``.
    """

    config: CellConfig
    frames: CellFrames
    kinematics: RobotKinematics
    urdf: str
    session: Any
    arm: Arm
    cautery: CauteryUnit
    camera: Camera
    estop: EStopLatch
    keys: WireKeys
    truth: SimTruth | None = None
    mock_process: subprocess.Popen[bytes] | None = None
    command_claim: CommandClaim | None = None
    _subscribers: list[Any] = field(default_factory=list, repr=False)
    _closed: bool = field(default=False, repr=False)

    @property
    def is_sim(self) -> bool:
        return self.config.kind is CellKind.SIM

    @property
    def is_closed(self) -> bool:
        """True once :meth:`close` has run."""
        return self._closed

    def trigger_estop(self, source: EStopSource, reason: str) -> None:
        """Latch the e-stop locally and announce it on the wire (so every node sees it)."""
        self.estop.trigger(source, reason)
        try:
            msg = new(MsgType.ESTOP, header=header(time.time()), source=EStopSource(source).value, reason=reason)
            # BLOCK: a congested link makes it wait for room instead of dropping it after DROP_WAIT_US
            put_blocking(self.session, self.keys.project(ProjectTopic.ESTOP), encode(MsgType.ESTOP, msg))
        except Exception:  # noqa: BLE001 - the local latch already holds; the wire is best effort
            pass

    def close(self) -> None:
        """Cautery off first, then the camera, the arm link, the session and the spawned mock. Never raises."""
        if self._closed:
            return
        self._closed = True
        for step in (
            self.cautery.disable,
            self.cautery.disconnect,
            self.camera.disconnect,
            self.arm.disconnect,
            *([self.command_claim.release] if self.command_claim is not None else []),
            *[s.undeclare for s in self._subscribers],
            self.session.close,
        ):
            try:
                step()
            except Exception:  # noqa: BLE001, S112 - closing must go on
                continue
        if self.mock_process is not None:
            _stop_process(self.mock_process)

    def __enter__(self) -> Cell:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


_log = logging.getLogger(__name__)

_MOCK_DIRS: dict[int, Path] = {}
"""The temporary directory (its cell file, its stderr) of each mock KUKA process this process spawned, by pid."""
_MOCK_DIRS_LOCK = threading.Lock()


def terminate_process(p: subprocess.Popen[Any], timeout_s: float) -> int:
    """End ``p`` if it still runs: terminate (SIGTERM), wait up to ``timeout_s`` [s], then kill (SIGKILL) and
    wait up to ``timeout_s`` [s] more. Returns its exit code (negative: the signal that ended it).

    Raises:
        subprocess.TimeoutExpired: it still ran ``timeout_s`` [s] after the kill.
    """
    if p.poll() is None:
        p.terminate()
        try:
            p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=timeout_s)
    return p.returncode


def _stop_process(p: subprocess.Popen[bytes], keep_files: bool = False) -> None:
    """End ``p`` (terminate, then kill after 5 s); a spawned mock's temporary files go with it, unless it
    exited with an error (its stderr says why: kept, and named by whoever reports the failure) or
    ``keep_files``."""
    terminate_process(p, timeout_s=5.0)
    with _MOCK_DIRS_LOCK:
        workdir = _MOCK_DIRS.pop(p.pid, None)
    if workdir is None:
        return
    if not keep_files and p.returncode == 0:
        shutil.rmtree(workdir, ignore_errors=True)
    elif not keep_files:  # ended with an error or by a signal: what it said is kept, and where is said
        _log.warning("the mock KUKA process exited with %s; its stderr is kept in %s", p.returncode, workdir)


def _spawn_mock(config: CellConfig, listen: str, ready_timeout_s: float) -> subprocess.Popen[bytes]:
    """Start ``cautery sim kuka`` for this cell, listening on ``listen``; wait for its ready line.

    Its cell file and its stderr live in a temporary directory (the stderr named in errors), removed when the
    process is stopped after a clean exit; its stdout is drained by a daemon thread so the mock can never
    block on a full pipe.

    The mock runs in a session of its own: the terminal's Ctrl-C (and its hang-up) reaches the runtime, whose
    safe stop then runs against a live arm, as on the real cell — in the terminal's process group the mock
    died with the same keystroke, and the stop ran against an arm that was gone. This process stops it
    itself; should this process die without doing so, the mock stops on its own (``--parent-pid``).

    When the cell puts the control thread on a CPU of its own (``control.cpu``) and another is available, the
    mock runs on the others (``--cpus``), as a real arm's controller runs on a machine of its own.
    """
    workdir = Path(tempfile.mkdtemp(prefix="cautery-mock-"))
    cell_file = workdir / "cell.yaml"
    with cell_file.open("w") as f:
        yaml.safe_dump(config.model_dump(mode="json"), f)
    err_path = workdir / "mock.stderr"
    cmd = [
        *(sys.executable, "-m", "runtime.cli.main", "sim", "kuka", "--cell", str(cell_file), "--listen", listen),
        *("--parent-pid", str(os.getpid())),
    ]
    # the mock off the control thread's CPU: its 1 kHz work would evict the loop's caches between cycles
    mock_cpus = rest_of_cell_cpus(config.control.cpu, available_cpus())
    if mock_cpus:
        cmd += ["--cpus", ",".join(str(c) for c in sorted(mock_cpus))]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    try:
        with err_path.open("wb") as err:
            p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, env=env, start_new_session=True)
    except OSError:
        shutil.rmtree(workdir, ignore_errors=True)
        raise
    with _MOCK_DIRS_LOCK:
        _MOCK_DIRS[p.pid] = workdir
    assert p.stdout is not None
    ready = threading.Event()
    stdout = p.stdout

    def pump() -> None:
        for line in iter(stdout.readline, b""):
            if b"mock-kuka ready" in line:
                ready.set()

    threading.Thread(target=pump, name="mock-kuka-stdout", daemon=True).start()
    deadline = time.monotonic() + ready_timeout_s
    while not ready.wait(0.1):
        exited = p.poll() is not None  # by itself (before this process stops it)
        if exited or time.monotonic() > deadline:
            _stop_process(p, keep_files=True)  # the error names its stderr
            tail = err_path.read_text(errors="replace")[-2000:]
            if exited and ADDRESS_IN_USE.search(tail):
                raise CellError(
                    f"no arm state on {WireKeys(config.robot.namespace).state!r} from {listen}, and no mock KUKA "
                    f"could be started there: something already listens on {listen} without publishing that key "
                    "(a mock or bridge of another robot.namespace, or a frozen one?); the spawned mock exited "
                    f"{p.returncode}; stderr ({err_path}):\n{tail}"
                )
            raise CellError(
                f"the mock KUKA process did not become ready within {ready_timeout_s} s on {listen} "
                f"(exit {p.returncode}); stderr ({err_path}):\n{tail}"
            )
    return p


def _sim_truth(config: CellConfig, T_flange_tcp: npt.NDArray[np.float64]) -> SimTruth:
    """The sim cell's ground truth: its scene and its TRUE frames (``sim_mock.cell_truth.draw_true_frames``).

    With ``sim.perturb_frames`` the camera pose, the tool and the task frame are drawn perturbed from nominal
    (seeded by ``sim.seed``); otherwise they are exactly nominal (``T_flange_tcp``: the config's nominal tool).
    The scene (tissue, table) lies in the TRUE task frame; the virtual D405 films it from the TRUE camera pose.
    """
    from sim_mock.cell_truth import draw_true_frames
    from sim_mock.scene import generate_scene
    from sim_mock.scene_params import SceneParams

    sim = config.sim
    assert sim is not None
    params = SceneParams(
        seed=sim.seed,
        tissue_size=(sim.tissue_size[0], sim.tissue_size[1]),
        stiffness=sim.stiffness,
        attachment=None if sim.attachment is None else (sim.attachment[0], sim.attachment[1]),
        lift_height=sim.lift_height,
    )
    scene = generate_scene(params)
    true = draw_true_frames(sim.seed, sim.perturb_frames, T_flange_tcp)
    frames = CellFrames(
        T_base_task=true.T_base_task,
        T_base_camera=true.T_base_camera,
        T_flange_tcp=true.T_flange_tcp,
        source="sim-truth",
    )
    a_task = np.asarray(scene.attachment_task, dtype=np.float64)
    return SimTruth(scene=scene, attachment_task=a_task, attachment_base=frames.task_to_base(a_task), frames=frames)


MOCK_ACK_TIMEOUT_S = 3.0
"""A sim cell waits this long for the mock cell to acknowledge its truth [s] before it refuses to open."""


def _publish_truth(session: Any, keys: WireKeys, truth: SimTruth, seed: int, endpoint: str) -> None:
    """Publish the sim truth and wait until the mock cell acknowledges it (its ``truth`` sim event).

    This is also the check that the arm answering on a sim cell's endpoint IS the mock: a sim cell confirms
    its plans with ``--yes``, so a sim cell file pointed at a real arm's bridge must not drive it. A real
    bridge never sends the acknowledgement, and the cell refuses to open (fail closed).

    Raises:
        CellError: the mock refused the truth (its ``truth_refused`` event, with its reason), or no
            acknowledgement within :data:`MOCK_ACK_TIMEOUT_S`.
    """
    from sim_mock.sim_wire import SimEventKind, sim_truth_msg

    acked = threading.Event()
    refusals: list[str] = []

    def on_event(sample: Any) -> None:
        try:
            m = decode(MsgType.SIM_EVENT, bytes(sample.payload.to_bytes()))
        except Exception:  # noqa: BLE001 - a malformed event acknowledges nothing
            return
        if m.kind == SimEventKind.TRUTH_REFUSED.value:
            refusals.append(str(m.detail))  # the mock answered, but no: say why, now (not after the timeout)
            acked.set()
        elif m.kind == SimEventKind.TRUTH.value:
            acked.set()

    sub = session.declare_subscriber(keys.project(ProjectTopic.SIM_EVENTS), on_event)
    try:
        msg = sim_truth_msg(time.time(), truth.attachment_base, truth.frames.T_flange_tcp, CUT_RADIUS, CUT_DWELL, seed)
        data = encode(MsgType.SIM_TRUTH, msg)
        deadline = time.monotonic() + MOCK_ACK_TIMEOUT_S
        while not acked.is_set() and time.monotonic() < deadline:
            session.put(keys.project(ProjectTopic.SIM_TRUTH), data)  # idempotent: re-sent until acknowledged
            acked.wait(0.25)
    finally:
        sub.undeclare()
    if refusals:
        raise CellError(f"the mock cell on {endpoint} refused the sim truth: {refusals[0]}")
    if not acked.is_set():
        raise CellError(
            f"the arm answering on {endpoint} is not the mock cell: it did not acknowledge the sim truth within "
            f"{MOCK_ACK_TIMEOUT_S} s (a sim cell, whose plans --yes may confirm, drives only the mock KUKA) — or it "
            "is a mock KUKA started without its mock unit (`cautery sim kuka --no-esu`): the unit is what "
            "acknowledges it"
        )


def _real_frames(config: CellConfig, serial: str, calibrating: bool = False) -> CellFrames:
    """The frames of the cell's calibration file, loaded with every check (serial, robot, age, cell,
    resolution, fit data). Unless ``calibrating``, also refused while the file's workbook holds a step redone
    since the file was written (``CalibrationWorkbook.pending``: the file no longer says what was measured
    last — e.g. the pivot redone, the task frame not yet); a calibration session opens with it, to finish."""
    from calibration.calibration_file import load_calibration
    from calibration.errors import CalibrationError
    from runtime.calibration_routines.workbook import CalibrationWorkbook

    path = config.calibration.file
    if path is None:
        raise CellError("calibration.file is not set; a real cell refuses to run without calibration")
    try:
        cal = load_calibration(
            path,
            expected_serial=serial,
            expected_robot=config.robot.model,
            max_age=timedelta(days=config.calibration.max_age_days),
            expected_cell=config.name,
            resolution=(config.camera.width, config.camera.height),
        )
        pending = []
        book = CalibrationWorkbook(Path(path).with_suffix(".json"), config.name, config.robot.model)
        if not calibrating:  # the workbook's parts beside the file (<stem>.data/parts), whatever its name now
            pending = book.pending(cal)
        if config.sim is not None:
            _same_sim_truth(config, path, book.sim_truth())
    except CalibrationError as e:
        raise CellError(f"calibration refused: {e}") from e
    except OSError as e:  # the workbook's parts beside the file cannot be read
        raise CellError(f"calibration refused: the parts beside {path} cannot be read: {e}") from e
    if pending:
        raise CellError(
            f"calibration refused: {path} is being redone and is not rewritten yet — " + "; ".join(pending)
            + " (the file holds the frames measured before; nothing was opened)"
        )
    return CellFrames(
        T_base_task=cal.T_base_task.matrix,
        T_base_camera=cal.T_base_camera.matrix,
        T_flange_tcp=cal.T_flange_tcp.matrix,
        source=str(path),
    )


def _same_sim_truth(config: CellConfig, path: Path, held: dict[str, Any] | None) -> None:
    """A sim cell runs with a calibration file only in the sim truth it was measured in (``sim.seed`` and
    ``sim.perturb_frames`` draw the TRUE frames): in another, the file's frames do not fit the scene — the
    OOD gate refused every plan, with nothing saying why. Parts that keep no sim truth (a real cell's) pass."""
    sim = config.sim
    assert sim is not None
    if held is None:
        return
    from runtime.calibration_routines.workbook import sim_truth_record

    if held != sim_truth_record(sim.seed, sim.perturb_frames):
        raise CellError(
            f"calibration refused: {path} was measured in the sim scene of sim.seed {held['seed']} with "
            f"sim.perturb_frames {str(held['perturb_frames']).lower()}; this cell has sim.seed {sim.seed} and "
            f"sim.perturb_frames {str(sim.perturb_frames).lower()} — its frames would not fit this scene "
            "(set both in the cell file, or calibrate this scene into a new file: cautery calibrate all --cell "
            f"FILE --seed {sim.seed}{'' if sim.perturb_frames else ' --nominal'} --out NEW.json)"
        )


def _filters(config: CellConfig) -> Any:
    """The driver's filter settings: the same fields as the config's ``camera.filters`` section."""
    from hardware.depth_filters import DepthFilterSettings

    return DepthFilterSettings(**config.camera.filters.model_dump())


def open_camera(
    config: CellConfig,
    truth: SimTruth | None = None,
    *,
    calibrating: bool = False,
    sim_file_frames: CellFrames | None = None,
) -> tuple[Camera, CellFrames, SimTruth | None]:
    """Open the cell's camera only (for capture and planning without the arm), connected.

    Returns (camera, frames, truth): the sim cell's virtual D405 filming its scene with the true frames (and
    the truth), or the real D405 with the frames from the calibration file (truth None). ``calibrating``: a
    calibration session, which may open with a file whose calibration is being redone (see ``_real_frames``).
    ``sim_file_frames``: a sim cell's frames already read from its calibration file (by ``open_cell``, before
    it opened anything else): used as they are, the file is not read twice (the frames it checked are the ones
    the cell runs with).

    Raises:
        CellError: the camera is missing or the calibration is refused.
    """
    if config.kind is CellKind.SIM:
        from sim_mock.virtual_d405 import VirtualD405

        if truth is None:
            truth = _sim_truth(config, tool_transform(config.robot.tool.tcp_xyz, config.robot.tool.tcp_rpy))
        assert config.sim is not None
        camera: Any = VirtualD405(
            truth.scene,
            T_task_camera=truth.frames.T_task_camera,
            noise_std=config.sim.camera_noise,
            seed=config.sim.seed,
            filters=_filters(config),
            serial=config.camera.serial or "sim-d405",
        )
        frames = truth.frames
        if sim_file_frames is not None:
            frames = sim_file_frames
        elif config.calibration.file is not None:  # the runtime believes the (recovered) file, not the truth
            try:
                frames = _real_frames(config, camera.serial, calibrating)
            except BaseException:
                camera.disconnect()
                raise
        camera.connect()
        return camera, frames, truth
    from hardware.realsense import RealSenseCamera

    camera = RealSenseCamera(
        serial=config.camera.serial,
        recording=config.camera.recording,
        width=config.camera.width,
        height=config.camera.height,
        fps=config.camera.fps,
        filters=_filters(config),
    )
    try:
        camera.connect()
    except HardwareError as e:
        raise CellError(f"camera: {e}") from e
    try:
        frames = _real_frames(config, camera.serial, calibrating)
    except BaseException:
        camera.disconnect()
        raise
    return camera, frames, None


def open_cell(
    config: CellConfig,
    *,
    spawn_mock: bool = True,
    connect_timeout_s: float = 3.0,
    mock_ready_timeout_s: float = 30.0,
    calibrating: bool = False,
    claim_command: bool = True,
) -> Cell:
    """Open every device of the cell and return it (close it, or use it as a context manager).

    Args:
        config: the validated cell configuration.
        spawn_mock: sim cell only — start the mock KUKA process when none answers on the cell's endpoint.
        connect_timeout_s: wait this long for the arm's first state [s].
        mock_ready_timeout_s: wait this long for a spawned mock to come up [s].
        calibrating: a calibration session (``cautery calibrate``): the calibration file may be one being
            redone (a step refitted, the file not rewritten yet); anything else refuses such a file.
        claim_command: hold the arm's command claim while the cell is open (one commander per arm): refused
            when another runtime holds it. False only for a cell that never moves the arm.

    Raises:
        CellError: a device is missing or refused (the message says which and why); nothing stays open.
    """
    keys = WireKeys(config.robot.namespace)
    tool_nominal = tool_transform(config.robot.tool.tcp_xyz, config.robot.tool.tcp_rpy)
    truth: SimTruth | None = None
    file_frames: CellFrames | None = None
    mock: subprocess.Popen[bytes] | None = None
    opened: list[Any] = []
    try:
        if config.kind is CellKind.SIM:
            truth = _sim_truth(config, tool_nominal)
            if config.calibration.file is not None:  # the runtime believes the (recovered) file, not the truth
                file_frames = _real_frames(config, config.camera.serial or "sim-d405", calibrating)
        try:
            session = open_session(runtime_endpoints(config.zenoh))
        except HardwareError as e:
            raise CellError(f"cannot open the zenoh session: {e}") from e
        opened.append(session.close)
        estop = EStopLatch()
        subscribers: list[Any] = []

        def on_estop(sample: Any) -> None:
            try:
                m = decode(MsgType.ESTOP, bytes(sample.payload.to_bytes()))
                estop.trigger(EStopSource.ZENOH, f"{m.source or 'wire'}: {m.reason or 'e-stop message'}")
            except Exception:  # noqa: BLE001 - an undecodable e-stop still stops
                estop.trigger(EStopSource.ZENOH, "undecodable e-stop message")

        subscribers.append(session.declare_subscriber(keys.project(ProjectTopic.ESTOP), on_estop))

        latch_key = keys.project(ProjectTopic.ESTOP_LATCH)  # cautery estop's acknowledged e-stop
        subscribers.append(session.declare_queryable(latch_key, latch_query_handler(estop, latch_key, config.name)))

        probe_s = min(connect_timeout_s, 1.0) if config.kind is CellKind.SIM and spawn_mock else connect_timeout_s
        arm = ZenohArm(session=session, namespace=config.robot.namespace, connect_timeout_s=probe_s)
        try:
            arm.connect()
        except DeviceTimeoutError as e:
            if config.kind is not CellKind.SIM or not spawn_mock:
                raise CellError(f"the arm does not answer on {list(config.zenoh.connect)}: {e}") from e
            listen = (config.zenoh.listen or config.zenoh.connect)[0]
            mock = _spawn_mock(config, listen, mock_ready_timeout_s)
            # said, not silent: an engineer watching a standalone mock must not believe that one moved
            _log.warning(
                "cell %r: no mock KUKA answered on %s within %.1f s (no arm state on %r): started this command's "
                "own mock (pid %d), listening on %s; it stops with the command",
                config.name, list(config.zenoh.connect), probe_s, keys.state, mock.pid, listen,
            )  # fmt: skip
            arm = ZenohArm(session=session, namespace=config.robot.namespace, connect_timeout_s=10.0)
            try:
                arm.connect()
            except DeviceTimeoutError as e2:
                raise CellError(f"the spawned mock KUKA does not answer on {listen}: {e2}") from e2
        opened.append(arm.disconnect)
        claim: CommandClaim | None = None
        if claim_command:
            claim = _claim_command(session, config, keys, estop)
            opened.insert(0, claim.release)

        cautery = ZenohCautery(session=session, prefix=config.robot.namespace)
        cautery.connect()
        opened.insert(0, cautery.disconnect)

        camera, frames, _ = open_camera(config, truth=truth, calibrating=calibrating, sim_file_frames=file_frames)
        opened.append(camera.disconnect)
        if truth is not None and config.sim is not None:
            ep = runtime_endpoints(config.zenoh)
            _publish_truth(session, keys, truth, config.sim.seed, ", ".join(ep.connect or ep.listen) or "(none)")
        kin = RobotKinematics(config.robot.model, frames.T_flange_tcp)
        cell = Cell(
            config=config,
            frames=frames,
            kinematics=kin,
            urdf=kin.urdf,
            session=session,
            arm=arm,
            cautery=cautery,
            camera=camera,
            estop=estop,
            keys=keys,
            truth=truth,
            mock_process=mock,
            command_claim=claim,
            _subscribers=subscribers,
        )
        watch_cell(cell)  # closed at interpreter exit if its owner never closes it (runtime.exit_guard)
        return cell
    except BaseException:
        for close in opened:
            try:
                close()
            except Exception:  # noqa: BLE001, S112
                continue
        if mock is not None:
            _stop_process(mock)
        raise


def _claim_command(session: Any, config: CellConfig, keys: WireKeys, estop: EStopLatch) -> CommandClaim:
    """The arm's command claim held on ``session``, asked and watched through a client of the cell's connect
    endpoints, open while the claim is held (:mod:`hardware.command_claim`: a peer would not see the tokens of
    the node's other peers); a listen-only cell, or a client cell, asks on its own session. Another runtime's
    token appearing while it is held latches the cell's e-stop."""
    query = None
    if config.zenoh.connect and config.zenoh.mode != "client":
        try:
            query = open_session(client_endpoints(config.zenoh))
        except HardwareError as e:
            raise CommandClaimRefused(f"cannot open a zenoh client to claim the arm's command: {e}") from e

    def conflict(key: str) -> None:
        estop.trigger(EStopSource.ZENOH, f"another runtime claimed this arm while this one commands it ({key})")

    try:
        claim = CommandClaim(session, keys.commanders, query_session=query, owns_query=True, on_conflict=conflict)
    except BaseException:
        if query is not None:
            query.close()  # type: ignore[no-untyped-call]
        raise
    try:
        claim.claim()  # a refused claim is released: its query session closed with it
    except HardwareError as e:  # CommandClaimedError: another runtime commands this arm
        raise CommandClaimRefused(str(e)) from e
    return claim


def rearm_hint(config: CellConfig) -> str:
    """What to do when a sim cell's arm answers but does not command (its mock left commanding when the last
    command stream stopped, as the real arm's FRI session does); "" for a real cell (its pendant says)."""
    if config.kind is not CellKind.SIM:
        return ""
    return (
        "a mock KUKA leaves commanding when the commands stop, as the arm's FRI does: `cautery sim rearm` (with "
        "this command's --cell) restarts its session, as the pendant would"
    )


def wait_commandable(arm: Arm, timeout_s: float = 5.0, hint: str = "") -> None:
    """Block until the arm reports a commandable session; ``CellError`` naming the state otherwise (also when
    no state arrives at all within ``timeout_s`` [s]: the arm link's ``DeviceTimeoutError`` is its cause);
    ``hint`` (e.g. :func:`rearm_hint`) is appended when a state arrived that does not command."""
    deadline = time.monotonic() + timeout_s
    st = arm.latest_state()
    while time.monotonic() < deadline:
        try:
            st = arm.wait_for_state(timeout_s=max(0.05, deadline - time.monotonic()))
        except HardwareError as e:  # DeviceTimeoutError: the arm stopped publishing (or the link is closed)
            raise CellError(f"the arm sent no state within {timeout_s} s: {e}") from e
        if st.commandable:
            return
    state = "no state" if st is None else f"{st.session_state.name} / {st.connection_quality.name}"
    then = f": {hint}" if hint and st is not None else ""
    raise CellError(
        f"the arm is not commandable after {timeout_s} s ({state}); needs COMMANDING_ACTIVE / GOOD{then}"
    )



