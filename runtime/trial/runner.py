"""The trial state machine: preflight → capture → plan → review → approach → cut → retract → done.

Every state can end in a refusal (before motion), an abort (operator, Ctrl-C, e-stop) or a fault; once the
arm may move, every ending goes through the executor's safe stop: cautery off first, jerk-limited stop, hold.
One MCAP log per trial records the inputs of the decision (depth frame, intrinsics, frames, cloud, seed,
model hashes, planner settings), the decision (all rollouts, returns, chosen, truncation), the wire traffic
(joint states, commands, FRI state, cautery command and status, e-stops, sim events), safety events, trial
events and operator actions, and the cell config, calibration and model manifest as attachments. The log is
written off the control thread and is closed on every path, so a refused or aborted trial leaves its log too.
"""

from __future__ import annotations

import json
import queue
import threading
import time
import uuid
from collections.abc import Callable
from contextlib import suppress
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from hardware.ros_messages import MsgType, decode
from hardware.wire_keys import ProjectTopic
from runtime.cell_config import CellConfig, CellKind
from runtime.errors import CauteryRuntimeError
from runtime.trial.operator_console import OperatorConsole
from runtime.trial.preflight import PreflightCheck, PreflightRefused, check_log_dir
from runtime.trial.states import TrialOutcome, TrialState
from safety import ViolationKind
from safety.estop import EStopSource

__all__ = ["TrialOptions", "TrialResult", "TrialRunner", "FRAMES_ATTACHMENT"]

#: Attachment holding the exact (float64) frames the trial planned and moved with.
FRAMES_ATTACHMENT = "frames.json"

ProgressCallback = Callable[[TrialState, str], None]

_LOG_CHECK_S = 0.1
"""How often the trial looks at its log writer during the motion [s]: a log that stopped recording (a full
disk, a dead drive) stops the motion — safety and the record over finishing the cut."""

_FAULT_STATUSES = frozenset({"stopped_safety", "fault"})
"""Executor statuses that are a fault of the trial whatever else happened (``ExecutionStatus`` values): the
supervisor, the deadline counter or the watchdog stopped the arm, or the cycle failed. An operator's Ctrl-C
pressed after such a stop must not turn it into an abort (exit 4 instead of 5, and ``aborted`` in the log)."""


@dataclass(frozen=True)
class TrialOptions:
    """What the operator chose for this trial.

    Attributes:
        seed: the planner's seed (logged; replay uses it). In the sim cell also the scene seed unless the
            config override says otherwise.
        models: model stack folder (None: the cell's, else the shipped default).
        spawn_mock: sim cell only — start the mock KUKA process when none answers.
        state_timeout: wait this long for a commandable arm in preflight [s].
        cell_file: the cell's file as the operator named it (None: the built-in sim cell, or not known), for the
            commands the trial's messages suggest.
    """

    seed: int
    models: Path | None = None
    spawn_mock: bool = True
    state_timeout: float = 5.0
    cell_file: Path | None = None


@dataclass(frozen=True)
class TrialResult:
    """How a trial ended.

    Attributes:
        trial_id: unique id (also the log's file stem).
        outcome: see :class:`TrialOutcome`.
        state: the state the trial ended in (DONE, REFUSED, ABORTED, FAULT) and ``last_state`` the last
            regular state it reached.
        reason: one line for humans ("" on success).
        log_path: the trial's MCAP file (None only when the log directory itself was refused).
        plan: the plan summary shown to the operator (empty before planning).
        execution: the executor's summary (empty before motion).
        timings: wall time per state [s].
        sim: sim cell only — true attachment, distance of the planned end point, cut registered by the mock.
        safety_events: one line per safety event (value and bound; an e-stop's or abort's: its message).
        log_error: None when the log was closed whole (nothing dropped); else why it is not (a disk error,
            dropped messages): the file keeps what was flushed (``cautery log recover``).
    """

    trial_id: str
    outcome: TrialOutcome
    state: TrialState
    last_state: TrialState
    reason: str
    log_path: Path | None
    plan: dict[str, Any] = field(default_factory=dict)
    execution: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    sim: dict[str, Any] = field(default_factory=dict)
    safety_events: tuple[str, ...] = ()
    log_error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "trial_id": self.trial_id,
            "outcome": self.outcome.value,
            "state": self.state.value,
            "last_state": self.last_state.value,
            "reason": self.reason,
            "log_path": None if self.log_path is None else str(self.log_path),
            "plan": self.plan,
            "execution": self.execution,
            "timings_s": self.timings,
            "sim": self.sim,
            "safety_events": list(self.safety_events),
            "log_error": self.log_error,
        }


class _Abort(CauteryRuntimeError):
    """Raised inside the runner when an abort was requested outside motion."""


class _Refuse(CauteryRuntimeError):
    def __init__(self, state: TrialState, reason: str) -> None:
        super().__init__(reason)
        self.state = state
        self.reason = reason


# wire key → log topic for the traffic logged verbatim (CDR bytes as received)
def _wire_topics(keys: Any) -> list[tuple[str, str]]:
    from runtime.trial_log.topics import LogTopic

    return [
        (keys.state, LogTopic.LBR_STATE.value),
        (keys.joint_states, LogTopic.JOINT_STATES.value),
        (keys.command, LogTopic.JOINT_COMMAND.value),
        (keys.project(ProjectTopic.CAUTERY_COMMAND), LogTopic.CAUTERY_COMMAND.value),
        (keys.project(ProjectTopic.CAUTERY_STATUS), LogTopic.CAUTERY_STATUS.value),
        (keys.project(ProjectTopic.ESTOP), LogTopic.ESTOP.value),
        (keys.project(ProjectTopic.SIM_TRUTH), LogTopic.SIM_TRUTH.value),
        (keys.project(ProjectTopic.SIM_EVENTS), LogTopic.SIM_EVENTS.value),
    ]


def _frames_json(frames: Any) -> bytes:
    return json.dumps(
        {
            "source": frames.source,
            "T_base_task": frames.T_base_task.tolist(),
            "T_base_camera": frames.T_base_camera.tolist(),
            "T_flange_tcp": frames.T_flange_tcp.tolist(),
        },
        indent=1,
    ).encode()


class TrialRunner:
    """Runs one trial on a cell configuration.

    Args:
        config: the validated cell configuration.
        options: the operator's choices.
        operator: the operator console (terminal, or pre-approved for the mock cell only).
        progress: called on every state change with a one-line detail (the CLI shows it).

    Raises:
        CauteryRuntimeError: a pre-approved operator on a real cell (refused: ``--yes`` is for the mock only).
    """

    def __init__(
        self,
        config: CellConfig,
        options: TrialOptions,
        operator: OperatorConsole,
        progress: ProgressCallback | None = None,
    ) -> None:
        from runtime.trial.operator_console import PreapprovedOperator

        if isinstance(operator, PreapprovedOperator) and config.kind is not CellKind.SIM:
            raise CauteryRuntimeError(
                "a pre-approved operator (--yes) is refused on a real cell: the operator must confirm the plan "
                "and hold the cautery enable"
            )
        self.config = config
        self.options = options
        self.operator = operator
        self._progress = progress or (lambda s, d: None)
        now = datetime.now(timezone.utc)
        self.trial_id = f"trial-{now:%Y%m%dT%H%M%S}-{config.name}-s{options.seed}-{uuid.uuid4().hex[:6]}"
        self._abort = threading.Event()
        self._finished = threading.Event()  # set when the trial starts shutting down (the e-stop listener stops)
        self._abort_reason = ""
        self._lock = threading.RLock()  # abort() may run while this thread holds it (a signal handler)
        self._executor: Any = None
        self._cell: Any = None
        self._writer: Any = None
        self._state = TrialState.PREFLIGHT
        self._last_state = TrialState.PREFLIGHT
        self._timings: dict[str, float] = {}
        self._t_state = time.monotonic()
        self._safety_lines: list[str] = []
        self._cut_registered = threading.Event()
        self._cut_missed: str | None = None  # the mock unit's account of the latest burst that did not cut
        self._phase_seen = ""
        self._truth: Any = None
        self._plan_summary: dict[str, Any] = {}
        self._execution: dict[str, Any] = {}
        # the executor's phase labels (str) and the cautery's output turning on/off (bool), from the loop thread
        self._phases: queue.SimpleQueue[str | bool | None] = queue.SimpleQueue()
        self._energy_seen = False
        self._display_error: str | None = None  # why the progress display failed (it is then not used again)
        self._log_error: str | None = None

    # ------------------------------------------------------------------------------------------- abort
    def abort(self, reason: str = "operator abort") -> None:
        """Abort from any thread (Ctrl-C handler): motion → safe stop; otherwise the trial ends before moving."""
        ex = self._latch_abort(reason)
        if ex is not None:  # first: the stop (cautery off first) must not wait for the console's reader
            ex.abort(reason)
        self.operator.release_cautery_enable()

    @property
    def plan_summary(self) -> dict[str, Any]:
        """The plan summary shown for review (empty before the plan; a copy)."""
        return dict(self._plan_summary)

    @property
    def in_motion(self) -> bool:
        """True once the executor exists (from then on an abort is a safe stop, not an exception)."""
        return self._executor is not None

    def _latch_abort(self, reason: str) -> Any:
        """Mark the trial aborted with ``reason`` (the first reason stays); returns the executor, if any. Cheap and
        never blocking beyond the runner's short lock: the e-stop's listener calls it in the triggering thread."""
        with self._lock:
            if not self._abort.is_set():
                self._abort_reason = reason
                self._abort.set()
            return self._executor

    @property
    def abort_requested(self) -> bool:
        return self._abort.is_set()

    def _check_abort(self) -> None:
        if self._abort.is_set():
            raise _Abort(self._abort_reason or "abort requested")

    def _log_failure(self) -> str | None:
        """Why the trial log has stopped recording (its writer hit an I/O error or ended), or None."""
        w = self._writer
        if w is None or w.healthy:
            return None
        err = w.stats().error
        return f"the trial log {w.path} stopped recording ({err or 'its writer thread ended'})"

    def _require_log(self, state: TrialState) -> None:
        """No motion without a record: refuse in ``state`` when the log has stopped recording."""
        why = self._log_failure()
        if why is not None:
            raise _Refuse(state, f"{why}: no motion without a record")

    # ------------------------------------------------------------------------------------------- logging
    def _log(self, topic: Any, msg: Any, stamp_ns: int | None = None) -> None:
        w = self._writer
        if w is not None:
            w.log(topic, msg, stamp_ns)

    def _enter(self, state: TrialState, detail: str = "") -> None:
        from runtime.trial_log.builders import trial_event_msg
        from runtime.trial_log.topics import LogTopic

        now = time.monotonic()
        self._timings[self._state.value] = self._timings.get(self._state.value, 0.0) + now - self._t_state
        self._t_state = now
        self._state = state
        if state not in (TrialState.REFUSED, TrialState.ABORTED, TrialState.FAULT, TrialState.SAFE_STOP):
            self._last_state = state
        self._log(LogTopic.TRIAL_EVENTS, trial_event_msg(time.time(), self.trial_id, state.value, detail))
        self._show(state, detail)

    def _show(self, state: TrialState, detail: str) -> None:
        """Tell the operator (the ``progress`` callback). A display that fails — a closed terminal (EIO), a
        broken pipe (rich turns it into SystemExit) — aborts the trial: the operator can no longer see what the
        arm does, so it stops (cautery off, jerk-limited stop), and the display is not tried again."""
        if self._display_error is not None:
            return
        try:
            self._progress(state, detail)
        except (Exception, SystemExit) as e:  # noqa: BLE001 - whatever the display raised
            self._display_error = f"{type(e).__name__}: {e}"
            self._operator_action("display_failed", self._display_error)
            self.abort(f"the operator display failed ({self._display_error}): aborting")

    def _operator_action(self, action: str, detail: str = "") -> None:
        from runtime.trial_log.builders import operator_action_msg
        from runtime.trial_log.topics import LogTopic

        self._log(LogTopic.OPERATOR_ACTIONS, operator_action_msg(time.time(), action, detail))

    def _on_safety_event(self, ev: Any) -> None:  # loop thread: no blocking
        from runtime.trial_log.builders import safety_event_msg
        from runtime.trial_log.topics import LogTopic

        v = ev.violation
        # an e-stop or abort carries no measured value (1 vs 0 is "triggered"): its message says it all
        numbers = "" if v.kind is ViolationKind.ESTOP else f" (value {v.value:.6g}, bound {v.bound:.6g})"
        line = f"{v.kind.value}: {v.message}{numbers} → {ev.action.value}"
        self._safety_lines.append(line)
        try:
            self._log(
                LogTopic.SAFETY_EVENTS,
                safety_event_msg(time.time(), v.kind.value, v.message, float(v.value), float(v.bound), ev.phase),
            )
        except Exception:  # noqa: BLE001, S110 - never break the loop thread over a log message
            pass

    def _on_cycle(self, record: Any) -> None:  # loop thread: never blocks, only hands changes over
        label = record.label
        if label != self._phase_seen:
            self._phase_seen = label
            self._phases.put(label)
        on = record.cautery_on is True
        if on is not self._energy_seen:
            self._energy_seen = on
            self._phases.put(on)

    def _watch_phases(self) -> None:
        """Turn the executor's phase changes into trial states (progress, log) outside the control thread, and
        show the electrode's state as it changes (a flicker queued faster than the display: its latest state)."""
        names = {"approach": TrialState.APPROACH, "cut": TrialState.CUT, "retract": TrialState.RETRACT}
        shown_energy = False
        while True:
            try:
                batch: list[str | bool | None] = [self._phases.get(timeout=_LOG_CHECK_S)]
            except queue.Empty:
                batch = []
            while True:  # what else is queued now, to collapse runs of energy changes
                try:
                    batch.append(self._phases.get_nowait())
                except queue.Empty:
                    break
            if not self._abort.is_set() and (why := self._log_failure()) is not None:
                self.abort(f"{why}: the motion was stopped (no motion without a record)")
            for k, item in enumerate(batch):
                if item is None:  # the end marker
                    return
                if isinstance(item, bool):
                    later = batch[k + 1] if k + 1 < len(batch) else None
                    if not isinstance(later, bool) and item is not shown_energy:  # the run's last
                        shown_energy = item
                        self._show(self._state, "ENERGY ON: the electrode is live" if item else "energy off")
                    continue
                state = names.get(item)
                if state is not None and state is not self._state:
                    cue = getattr(self.operator, "cut_cue", "") if state is TrialState.CUT else ""
                    self._enter(state, f"executor phase {item}" + (f": {cue}" if cue else ""))

    def _subscribe_wire(self, cell: Any) -> None:
        writer = self._writer

        def logger(topic: str) -> Callable[[Any], None]:
            def cb(sample: Any) -> None:
                writer.log(topic, bytes(sample.payload.to_bytes()), time.time_ns())

            return cb

        for key, topic in _wire_topics(cell.keys):
            cell._subscribers.append(cell.session.declare_subscriber(key, logger(topic)))

        def on_sim_event(sample: Any) -> None:
            try:
                m = decode(MsgType.SIM_EVENT, bytes(sample.payload.to_bytes()))
            except Exception:  # noqa: BLE001
                return
            if m.kind == "cut_registered":
                self._cut_registered.set()
            elif m.kind == "cut_missed":
                self._cut_missed = str(m.detail)

        cell._subscribers.append(
            cell.session.declare_subscriber(cell.keys.project(ProjectTopic.SIM_EVENTS), on_sim_event)
        )

    # ------------------------------------------------------------------------------------------- run
    def run(self) -> TrialResult:
        """Run the trial to its end. Never raises for refusals, aborts or faults: see the result."""
        from runtime.trial_log.writer import TrialLogWriter

        cfg = self.config
        try:
            log_dir = check_log_dir(Path(cfg.log.dir), cfg.log.min_free_mb)
        except PreflightRefused as e:
            self._show(TrialState.REFUSED, e.reason)
            return self._result(TrialOutcome.REFUSED, TrialState.REFUSED, str(e), None)
        log_path = log_dir / f"{self.trial_id}.mcap"
        try:
            self._writer = TrialLogWriter(
                log_path,
                metadata={
                    "trial_id": self.trial_id,
                    "cell": cfg.name,
                    "cell_kind": cfg.kind.value,
                    "seed": str(self.options.seed),
                    "started": datetime.now(timezone.utc).isoformat(),
                },
            )
        except Exception as e:  # noqa: BLE001 - no log, no trial: refuse before anything is opened
            why = f"the trial log {log_path} cannot be written: {type(e).__name__}: {e}"
            self._show(TrialState.REFUSED, why)
            return self._result(TrialOutcome.REFUSED, TrialState.REFUSED, why, None)
        outcome, state, reason = TrialOutcome.FAULT, TrialState.FAULT, "internal error"
        plan_summary: dict[str, Any] = {}
        execution: dict[str, Any] = {}
        try:
            self._writer.attach(
                "cell_config.yaml", yaml.safe_dump(cfg.model_dump(mode="json")).encode(), "application/yaml"
            )
            try:
                plan_summary, execution = self._run_states()
                outcome, state, reason = self._judge(execution)
            except _Refuse as e:
                outcome, state, reason = TrialOutcome.REFUSED, TrialState.REFUSED, e.reason
                plan_summary = self._plan_summary
            except (_Abort, KeyboardInterrupt) as e:
                # the abort's own reason first (an e-stop's, when one ended a prompt), then the exception's
                why = self._abort_reason or str(e) or "operator abort (Ctrl-C)"
                outcome, state, reason = TrialOutcome.ABORTED, TrialState.ABORTED, why
                plan_summary, execution = self._plan_summary, self._execution
            except Exception as e:  # noqa: BLE001 - any fault ends the same safe way
                outcome, state = TrialOutcome.FAULT, TrialState.FAULT
                reason = f"{type(e).__name__}: {e}"
                plan_summary, execution = self._plan_summary, self._execution
            if outcome is not TrialOutcome.SUCCESS:
                self._enter(state, reason)
        finally:
            self._shutdown()
            sim = self._sim_summary(plan_summary)
            try:  # BaseException: a second Ctrl-C here must not leave the log unclosed
                report = self._writer.close(
                    outcome.value,
                    {
                        "reason": reason[:500],
                        "state": state.value,
                        "last_state": self._last_state.value,  # the last state reached before the ending
                        "cut_registered": str(sim.get("cut_registered")),
                    },
                )
                self._log_error = report.problem
            except BaseException as e:  # noqa: BLE001 - the result still reports; the file may be recoverable
                self._log_error = f"{type(e).__name__}: {e}"
        return self._result(outcome, state, reason, log_path, plan_summary, execution, sim)

    def _judge(self, execution: dict[str, Any]) -> tuple[TrialOutcome, TrialState, str]:
        status = execution.get("status")
        if status in _FAULT_STATUSES:  # a safety stop or a fault came first: an abort after it does not hide it
            return TrialOutcome.FAULT, TrialState.FAULT, execution.get("message") or f"execution {status}"
        if self._abort.is_set():  # the operator's abort (or an e-stop): it is the abort's stop
            return TrialOutcome.ABORTED, TrialState.ABORTED, self._abort_reason or f"aborted ({status})"
        if status == "done" and not self._safety_lines:
            on_time = execution.get("cautery_on_time_s")
            if not (isinstance(on_time, (int, float)) and on_time > 0.0):
                return (
                    TrialOutcome.FAULT,
                    TrialState.FAULT,
                    f"motion done but the cautery was never on during the cut (on time {on_time} s): the "
                    "operator's enable was not held, or the interlock denied energy (tip too far from the "
                    "target) — no cut was made",
                )
            if self.config.kind is CellKind.SIM and not self._cut_registered.wait(1.0):
                why = (
                    f"the mock unit: {self._cut_missed}"
                    if self._cut_missed is not None
                    else "no cut_missed event from the mock unit either: its events were lost, it had no "
                    "truth, or no tip sample reached it while energised"
                )
                return (
                    TrialOutcome.FAULT,
                    TrialState.FAULT,
                    f"motion done but the mock unit did not register the cut ({why})",
                )
            return TrialOutcome.SUCCESS, TrialState.DONE, ""
        if status == "done":
            return TrialOutcome.FAULT, TrialState.FAULT, f"done with safety events: {self._safety_lines[0]}"
        if status in ("aborted", "estop"):
            return TrialOutcome.ABORTED, TrialState.ABORTED, execution.get("message", status)
        if status == "refused":
            return TrialOutcome.REFUSED, TrialState.REFUSED, execution.get("message", "motion refused")
        return TrialOutcome.FAULT, TrialState.FAULT, execution.get("message", f"execution {status}")

    def _run_states(self) -> tuple[dict[str, Any], dict[str, Any]]:
        from models.errors import ModelError
        from models.stack import DEFAULT_STACK_DIR, load_stack
        from runtime.cell import CellError, CommandClaimRefused, open_cell, rearm_hint, wait_commandable
        from runtime.decision import DecisionPipeline, DecisionStatus, planner_settings
        from runtime.executor.errors import ExecutorError
        from runtime.executor.executor import Executor, trial_workspace_violations
        from runtime.trial_log.builders import (
            camera_info_msg,
            depth_frame_info_msg,
            depth_image_msg,
            pointcloud_msg,
            transforms_msg,
        )
        from runtime.trial_log.metadata import MetadataName
        from runtime.trial_log.plan_result import plan_messages
        from runtime.trial_log.topics import LogTopic

        cfg, opts, writer = self.config, self.options, self._writer
        # ---- PREFLIGHT
        self._enter(TrialState.PREFLIGHT, f"cell {cfg.name} ({cfg.kind.value}), seed {opts.seed}")
        stack_dir = opts.models or cfg.models.stack or DEFAULT_STACK_DIR
        try:
            stack = load_stack(stack_dir)
        except ModelError as e:
            raise _Refuse(TrialState.PREFLIGHT, str(PreflightRefused(PreflightCheck.MODEL_STACK, str(e)))) from e
        ood = stack.manifest.ood
        if cfg.kind is CellKind.REAL and ood.calibration is None:  # safety over convenience: README
            raise _Refuse(
                TrialState.PREFLIGHT,
                str(
                    PreflightRefused(
                        PreflightCheck.MODEL_STACK,
                        f"the stack at {stack_dir}'s out-of-distribution gate is uncalibrated (threshold "
                        f"{ood.threshold:.3g} m² not derived from in-distribution clouds: random weights or an "
                        "imported checkpoint): a real cell plans only with a gate calibrated on its data "
                        "(manifest ood.calibration; a trained stack has one)",
                    )
                ),
            )
        writer.attach_file(Path(stack_dir) / "manifest.json", "model_manifest.json")
        writer.add_metadata(MetadataName.MODELS, {**dict(stack.hashes), "dir": str(Path(stack_dir).resolve())})
        self._check_abort()
        try:
            cell = open_cell(cfg, spawn_mock=opts.spawn_mock)
        except CellError as e:
            msg = str(e)
            check = (
                PreflightCheck.ARM  # the command claim: its holder's key names a host, which may say "camera"
                if isinstance(e, CommandClaimRefused)
                else PreflightCheck.CALIBRATION
                if "calibration" in msg
                else (PreflightCheck.CAMERA if "camera" in msg else PreflightCheck.ARM)
            )
            raise _Refuse(TrialState.PREFLIGHT, str(PreflightRefused(check, msg))) from e
        self._cell = cell
        # an e-stop from now on (the cell's zenoh key, `cautery estop`) aborts the trial, in every state:
        # before the motion it ends the trial at the next check (a prompt returns and the trial stops), during it
        # the executor stops the arm (it watches the same latch)
        cell.estop.add_listener(self._on_estop)
        self._truth = cell.truth
        self._subscribe_wire(cell)
        if cfg.calibration.file is not None:
            writer.attach_file(cfg.calibration.file, "calibration.json")
        writer.attach(FRAMES_ATTACHMENT, _frames_json(cell.frames), "application/json")
        f = cell.frames
        writer.log(
            LogTopic.TF_STATIC,
            transforms_msg(
                time.time(),
                [
                    ("base", "task", f.T_base_task),
                    ("base", "camera", f.T_base_camera),
                    ("flange", "tcp", f.T_flange_tcp),
                ],
            ),
        )
        try:  # the planner's checks of the stack and the cell's N and T refuse here, before the arm is waited for
            pipeline = DecisionPipeline(stack, f.T_task_camera, planner_settings(cfg.models))
        except CauteryRuntimeError as e:  # InvalidPlannerSettings (N·(T+1) too large), RewriteParityError, ...
            raise _Refuse(TrialState.PREFLIGHT, str(PreflightRefused(PreflightCheck.MODEL_STACK, str(e)))) from e
        try:
            wait_commandable(cell.arm, opts.state_timeout, hint=rearm_hint(cfg))
        except CellError as e:
            raise _Refuse(TrialState.PREFLIGHT, str(PreflightRefused(PreflightCheck.ARM, str(e)))) from e
        if cell.estop.is_triggered:  # latched before the listener was added: the same abort
            raise _Abort(
                f"e-stop latched before the motion ({cell.estop.reason}): clear its cause, then start the trial again"
            )
        self._check_abort()
        # ---- CAPTURE
        self._enter(TrialState.CAPTURE, f"camera {cell.camera.serial}")
        self._require_start_pose(cell, stack.manifest.start)
        try:
            frame = cell.camera.read(timeout_s=5.0)
        except Exception as e:  # noqa: BLE001 - a camera fault refuses before any motion
            raise _Refuse(TrialState.CAPTURE, str(PreflightRefused(PreflightCheck.CAMERA, str(e)))) from e
        captured = time.monotonic()  # the frame is at least this old when the motion starts (a lower bound)
        img = depth_image_msg(frame)
        writer.log(LogTopic.DEPTH_IMAGE, img)
        writer.log(LogTopic.DEPTH_CAMERA_INFO, camera_info_msg(frame.intrinsics, frame.timestamp))
        writer.log(LogTopic.DEPTH_FRAME_INFO, depth_frame_info_msg(frame))
        self._check_abort()
        # ---- PLAN
        self._enter(TrialState.PLAN, f"stack {Path(stack_dir).name}")
        decision = pipeline.decide(frame, seed=opts.seed)
        if decision.cloud is not None:
            writer.log(LogTopic.CLOUD, pointcloud_msg(decision.cloud.points, frame.timestamp))
        state = cell.arm.latest_state()
        if state is None:  # preflight saw one; never None after that, but refuse rather than guess
            raise _Refuse(TrialState.PLAN, "no arm state received: the tool tip is unknown (no motion)")
        q_now = state.q
        tip_task = f.base_to_task(cell.kinematics.tcp_position(q_now))
        end = decision.attachment
        distance = None if end is None else float(np.linalg.norm(end - tip_task))
        if decision.plan is not None:
            for topic, msg in plan_messages(
                decision.plan,
                t=time.time(),
                plan_id=self.trial_id,
                input_stamp=frame.timestamp,
                distance_from_tool=distance,
            ):
                writer.log(topic, msg)
        from runtime.cli.plan import decision_summary

        summary = decision_summary(decision, None, 0.0)
        summary["distance_from_tool_m"] = distance
        self._plan_summary = summary
        if decision.status is not DecisionStatus.PLANNED:
            raise _Refuse(TrialState.PLAN, decision.refusal)
        waypoints = decision.waypoints
        if waypoints is None:  # a PLANNED decision always carries them; refuse rather than guess
            raise _Refuse(TrialState.PLAN, "the decision is PLANNED but carries no waypoints (no motion)")
        try:
            outside = trial_workspace_violations(waypoints, cfg, f.T_base_task)
        except ExecutorError as e:  # not a (N, 3) array of numbers: the executor would refuse it too
            raise _Refuse(TrialState.PLAN, f"the planned waypoints are unusable: {e} (no motion)") from e
        if outside:  # the executor would refuse it after the review: never ask the operator to approve it
            others = [v.message.split(" at task ")[0] for v in outside[1:]]
            more = f"; also outside: {', '.join(others)}" if others else ""
            raise _Refuse(
                TrialState.PLAN, f"the planned motion leaves the workspace: {outside[0].message}{more} (no motion)"
            )
        self._check_abort()
        self._require_log(TrialState.PLAN)
        # ---- REVIEW
        self._enter(TrialState.REVIEW, "waiting for the operator's confirmation")
        if not self.operator.confirm_motion(summary):
            self._operator_action("decline", "plan not confirmed")
            raise _Refuse(TrialState.REVIEW, "the operator did not confirm the plan (no motion)")
        self._operator_action("confirm", f"approach to {summary['end_point_task']}")
        self._check_abort()  # an abort or e-stop while the operator read the plan: not asked to arm the cautery
        if not self.operator.arm_cautery_enable():
            self._operator_action("cautery_enable_refused", "")
            raise _Refuse(TrialState.REVIEW, "the operator did not arm the cautery enable (no motion)")
        self._operator_action("cautery_enable_armed", "")
        self._check_abort()
        self._require_log(TrialState.REVIEW)
        # ---- APPROACH / CUT / RETRACT (the executor runs the chain; its phases become trial states)
        ex = Executor.from_cell(
            cell,
            operator_enable=self.operator.cautery_enable_held,
            on_event=self._on_safety_event,
            on_cycle=self._on_cycle,
        )
        with self._lock:
            self._executor = ex
            aborted = self._abort.is_set()
        if aborted:
            raise _Abort(self._abort_reason)
        self._require_fresh_plan(captured)  # the last check before the first setpoint (the executor is closed)
        self._enter(TrialState.APPROACH, f"{len(waypoints)} waypoints")
        watcher = threading.Thread(target=self._watch_phases, name="trial-phases", daemon=True)
        watcher.start()
        try:
            result = ex.execute(waypoints)  # the executor keeps the cyclic GC out of the motion
        finally:
            self._phases.put(None)
            watcher.join(timeout=2.0)
        # The motion is over, whatever its status: stop streaming before this thread does anything else. While
        # the loop holds, a default-policy thread that takes the interpreter lock and is preempted can stall it
        # (a trial beside a CI run: a 0.1 s stall right after "done", and the holding arm was stopped as stale).
        self._close_executor()
        self.operator.release_cautery_enable()
        self._operator_action("cautery_enable_disarmed", "")
        execution = {
            "status": result.status.value,
            "phase_reached": result.phase_reached.value,
            "message": result.message,
            "final_tip_error_m": float(result.final_tip_error),
            "cautery_on_time_s": float(result.cautery_on_time),
            "setpoints_sent": int(result.setpoints_sent),
            "loop": {
                k: (float(v) if isinstance(v, (int, float, np.floating)) else str(v))
                for k, v in vars(result.timing).items()
            },
        }
        self._execution = execution
        if result.status.value == "done":
            self._enter(TrialState.DONE, "retracted")
        return summary, execution

    def _require_start_pose(self, cell: Any, start: Any) -> None:
        """Refuse in CAPTURE unless the tool tip is within ``control.start_tolerance`` [m] of the stack's start
        position ``start`` [m], shape (3,), task frame: the policy was trained from that fixed initial pose (the
        paper's protocol), and a tool elsewhere — above the tissue after a retract — would be in the frame."""
        state = cell.arm.latest_state()
        if state is None:  # preflight saw one; refuse rather than guess
            raise _Refuse(TrialState.CAPTURE, "no arm state received: the tool tip is unknown (no motion)")
        tip = cell.frames.base_to_task(cell.kinematics.tcp_position(state.q))
        s = np.asarray(start, dtype=np.float64)
        off = float(np.linalg.norm(tip - s))
        bound = self.config.control.start_tolerance
        if not off <= bound:
            from runtime.executor.executor import workspace_violations

            x, y, z = (float(v) for v in s)
            outside = workspace_violations([("the tool tip", tip)], self.config.safety)
            if outside:  # no supervised motion starts outside the box: `cautery move` would be refused too
                fix = (
                    "on a sim cell, its robot.home_joints (or its workspace box) put it there: correct the cell "
                    "file; or a standalone mock's arm was left there: restart the mock"
                    if self.config.kind is CellKind.SIM
                    else "bring it inside by hand (the arm's pendant or hand guiding)"
                )
                raise _Refuse(
                    TrialState.CAPTURE,
                    f"{outside[0].message}: no supervised motion can start outside the box (`cautery move` is "
                    f"refused there too) — {fix}, then move it to the model stack's start {np.round(s, 4).tolist()} "
                    f"m (`cautery move --cell {self._cell_arg()} --to {x:g} {y:g} {z:g}`); no motion",
                )
            raise _Refuse(
                TrialState.CAPTURE,
                f"the tool tip is at task {np.round(tip, 4).tolist()} m, {off * 1e3:.1f} mm from the model stack's "
                f"start {np.round(s, 4).tolist()} m (control.start_tolerance {bound * 1e3:.3g} mm): the plan "
                f"starts there and the camera must not see the tool — move it first (`cautery move --cell "
                f"{self._cell_arg()} --to {x:g} {y:g} {z:g}`); no motion",
            )

    def _cell_arg(self) -> str:
        """How this trial's cell is named on the command line: 'sim' for the built-in one, else its file."""
        src = self.options.cell_file
        return str(src) if src is not None else ("sim" if self.config.kind is CellKind.SIM else "<this cell's file>")

    def _require_fresh_plan(self, captured: float) -> None:
        """No motion on a stale scene: refuse in REVIEW when the depth frame the plan was made from was read
        more than ``safety.max_plan_age`` [s] ago (monotonic ``captured``) — the tissue may have moved since
        (it is deformable, and the operator may have left the prompt open)."""
        age = time.monotonic() - captured
        bound = self.config.safety.max_plan_age
        if not age <= bound:
            self._operator_action("plan_expired", f"{age:.1f} s")
            raise _Refuse(
                TrialState.REVIEW,
                f"the plan is {age:.1f} s old (safety.max_plan_age {bound:g} s from the depth frame's capture to "
                "the motion): the tissue may have moved — run the trial again for a fresh plan (no motion)",
            )

    def _on_estop(self, record: Any) -> None:
        """The cell's e-stop latch fired: the trial is aborted now (the flag, before the trigger returns: the next
        check ends the trial — a prompt waiting for the operator, as soon as it is answered); the executor's stop
        and the enable's release follow in a thread of their own, as the signal handler's abort does (the
        triggering thread, a zenoh callback, must not wait for the operator's hold key to stop). Nothing once the
        trial is shutting down (its own re-trigger of the latch, an echo)."""
        if self._finished.is_set():
            return
        reason = f"e-stop ({record.source.value}: {record.reason})"
        self._latch_abort(reason)
        threading.Thread(target=self._estop_abort, args=(reason,), name="trial-estop-abort", daemon=True).start()

    def _estop_abort(self, reason: str) -> None:
        """The e-stop's abort (its own thread): the executor's stop and the enable's release; before the motion,
        the operator is told at once — a prompt on screen would otherwise give no sign of it."""
        self.abort(reason)
        if self._executor is None and not self._finished.is_set():
            told = f"{reason}: the trial is aborted, nothing moved (a waiting prompt ends it at any answer)"
            self._show(TrialState.ABORTED, told)

    def _close_executor(self) -> None:
        """Close the executor if there is one (its close stops the arm if it moves and ends the loop at the hold
        position; the operator's abort first, when there was one). Never raises (``BaseException`` on purpose:
        a second Ctrl-C must not leave the loop streaming)."""
        with self._lock:
            ex, self._executor = self._executor, None
        if ex is None:
            return
        if self._abort.is_set():
            with suppress(BaseException):
                ex.abort(self._abort_reason or "abort")
        with suppress(BaseException):
            ex.close()

    def _shutdown(self) -> None:
        """Cautery off, executor closed (its close stops and holds), cell closed. Never raises: every step runs
        even if an earlier one failed or a second Ctrl-C arrives (``BaseException`` is caught on purpose: a
        shutdown cut short could leave the arm streaming or the cell open)."""
        self._finished.set()
        with suppress(BaseException):
            self.operator.release_cautery_enable()
        self._close_executor()
        cell, self._cell = self._cell, None
        if cell is not None:
            if self._abort.is_set() and not cell.estop.is_triggered:  # an e-stop that aborted is latched already
                with suppress(BaseException):
                    cell.trigger_estop(EStopSource.CLI, self._abort_reason or "operator abort")
            with suppress(BaseException):
                cell.close()

    def _sim_summary(self, plan_summary: dict[str, Any]) -> dict[str, Any]:
        if self.config.kind is not CellKind.SIM:
            return {}
        missed = self._cut_missed
        if self._truth is None:
            return {"cut_registered": self._cut_registered.is_set(), "cut_missed": missed}
        a = self._truth.attachment_task
        end = plan_summary.get("end_point_task")
        return {
            "true_attachment_task": [float(v) for v in a],
            "distance_to_truth_m": None if end is None else float(np.linalg.norm(np.asarray(end) - a)),
            "cut_registered": self._cut_registered.is_set(),
            "cut_missed": missed,
        }

    def _result(
        self,
        outcome: TrialOutcome,
        state: TrialState,
        reason: str,
        log_path: Path | None,
        plan: dict[str, Any] | None = None,
        execution: dict[str, Any] | None = None,
        sim: dict[str, Any] | None = None,
    ) -> TrialResult:
        return TrialResult(
            trial_id=self.trial_id,
            outcome=outcome,
            state=state,
            last_state=self._last_state,
            reason=reason,
            log_path=log_path,
            plan=plan or {},
            execution=execution or {},
            timings=dict(self._timings),
            sim=sim or {},
            safety_events=tuple(self._safety_lines),
            log_error=self._log_error,
        )
