"""``cautery calibrate …``: intrinsics, hand–eye, pivot, task frame, check — and ``all`` in the sim cell.

Each step opens the cell, runs its routine (``runtime.calibration_routines``) and keeps its part beside the
calibration file (``<out stem>.data/``); the file itself is (re)written as soon as every part exists. On a real
cell the operator is guided step by step (prompts; ``q`` aborts); in the sim cell everything is automatic: the
sim's TRUE frames are drawn perturbed from nominal for ``--seed`` (``--nominal`` keeps them nominal) and the
recovered values are compared with the truth.

Calibration captures use unsmoothed depth (the spatial filter is switched off for the session: it biases the
fiducial sphere by ~0.6 mm). To use a sim calibration afterwards, give a sim cell file with the same
``sim.seed``, ``sim.perturb_frames: true`` and ``calibration.file``.

Exit codes (``runtime.cli.exit_codes.ExitCode``, as for ``cautery trial``): 0 done; 2 bad command line or
configuration; 3 refused (the cell could not be opened, a fit or file was refused, a motion was refused before
it was sent, the check missed its tolerance — the message says which step and why); 4 aborted (the operator
answered ``q``, Ctrl-C, SIGTERM, end of input: the arm stopped, nothing more saved); 5 fault (a calibration
motion was stopped by the supervisor or the e-stop: the arm holds). Before the arm moves by itself (hand-eye
pose set, check) the operator types ``move``.

A real cell opens only with a calibration file that loads (its camera serial, robot, resolution and age), so
its FIRST calibration — and one after the file expired or the camera was changed — cannot run from this command
yet: the cell's supervisor fences every calibration motion with the workspace box in the task frame, and a real
cell has no nominal frames to place that box with before it is calibrated (the sim's reference geometry is not
a real cell's, and guessing one would put the fence where the table may not be). A real cell's first calibration
needs such nominal frames in its config first; until then it is refused, naming the calibration file's problem.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import typer

from calibration import CalibratedTransform, Calibration, CalibrationError
from calibration.transform import to_xyz_quat
from hardware.errors import HardwareError
from runtime.calibration_routines.accuracy import calibration_accuracy
from runtime.calibration_routines.check_routine import CheckReport
from runtime.calibration_routines.errors import MotionFault, OperatorAborted
from runtime.calibration_routines.runner import CellCalibration
from runtime.calibration_routines.session import OperatorSession
from runtime.cell import open_cell
from runtime.cell_config import CellConfig, CellKind, load_cell_config
from runtime.cli.exit_codes import ExitCode
from runtime.cli.interrupts import InterruptGuard
from runtime.cli.motion_gate import stdin_is_terminal
from runtime.cli.seed_options import SIM_SEED_MAX
from runtime.errors import CauteryRuntimeError, ConfigError

__all__ = ["app", "calibration_config", "intrinsics", "handeye", "pivot", "task", "check", "all_steps"]

app = typer.Typer(help="Calibration routines of a cell (automatic in the sim cell).", no_args_is_help=True)

_CELL = typer.Option("sim", "--cell", help="'sim' or a cell YAML file")
_SEED = typer.Option(
    None, "--seed", min=0, max=SIM_SEED_MAX, help="sim only: seed of the scene and of the true frames (< 2**31)"
)
_OUT = typer.Option(
    None,
    "--out",
    help="calibration file (.json); default: the cell's calibration.file, or, for a cell without one (the built-in "
    "sim cell), <cell name>-calibration.json in the current folder (its fit data beside it, in <stem>.data/)",
)
_JSON = typer.Option(False, "--json", help="print one JSON document (guidance goes to stderr)")
_NOMINAL = typer.Option(False, "--nominal", help="sim only: true frames exactly nominal (no perturbation)")


def calibration_config(cell: str, seed: int | None, nominal: bool) -> CellConfig:
    """The cell's config for a calibration session.

    Sim: ``sim.seed`` from ``--seed``, ``sim.perturb_frames`` on unless ``--nominal``, no calibration file
    (the session produces it). Both: the depth filters' spatial smoothing off (see the module docstring).
    """
    cfg = load_cell_config(cell)
    filters = cfg.camera.filters.model_dump()
    filters["spatial"] = False
    patch: dict[str, dict[str, Any]] = {"camera": {"filters": filters}}
    if cfg.kind is CellKind.SIM:
        sim: dict[str, Any] = {"perturb_frames": not nominal}
        if seed is not None:
            sim["seed"] = seed
        patch["sim"] = sim
        patch["calibration"] = {"file": None}
    elif seed is not None or nominal:
        raise ConfigError(f"--seed and --nominal apply to sim cells only; {cfg.name!r} is a real cell")
    return cfg.with_overrides(**patch)


def _out_path(cfg: CellConfig, out: Path | None) -> Path:
    if out is not None:
        return out
    if cfg.calibration.file is not None:
        return cfg.calibration.file
    return Path(f"{cfg.name}-calibration.json")


def _fail(message: str, code: int = ExitCode.REFUSED) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code=code)


def _exit_code(e: BaseException) -> ExitCode:
    """The exit status a calibration ends with for ``e`` (see the module docstring)."""
    if isinstance(e, (OperatorAborted, KeyboardInterrupt)):
        return ExitCode.ABORTED
    if isinstance(e, MotionFault):
        return ExitCode.FAULT
    return ExitCode.REFUSED


def _prompt(question: str) -> str:
    """One operator prompt; Ctrl-C or end of input there is the abort answer (``q``): nothing more moves."""
    try:
        return str(typer.prompt(question, default="", show_default=False))
    except typer.Abort:  # typer.prompt turns Ctrl-C and EOF at a prompt into Abort
        return "q"


@contextmanager
def _session(
    cell: str, seed: int | None, nominal: bool, out: Path | None, as_json: bool, *, guided: bool = False
) -> Iterator[CellCalibration]:
    """The opened cell's calibration session (closed on exit), every error an exit status (module docstring).

    ``guided``: a step that sends a real arm no command (intrinsics; pivot and task, where the operator guides
    the arm by hand): it may open a calibration file being redone (``open_cell(calibrating=True)``: the pivot
    redone, the task frame not yet), to finish it. The steps that move the arm by themselves (hand-eye, check,
    all) open only with a file that holds what was measured last: they move it with the file's tool and fence.
    A sim session writes a file of its own and opens with none.
    """
    try:
        base = load_cell_config(cell)
        cfg = calibration_config(cell, seed, nominal)
    except ConfigError as e:
        raise _fail(str(e), ExitCode.USAGE) from e
    if cfg.kind is CellKind.REAL and not stdin_is_terminal():
        # every motion of a real cell's calibration is confirmed by a word typed by the operator: a pipe or a
        # script (``printf 'move\n' | cautery calibrate handeye``) must not move the arm with no one watching
        raise _fail(
            f"cell {cfg.name!r} is a real cell: its calibration needs the operator at a terminal to confirm "
            "each motion (stdin is not a terminal; nothing was opened, no motion)",
            ExitCode.USAGE,
        )
    path = _out_path(base, out)
    if path.suffix != ".json" or path.is_dir():
        what = "--out" if out is not None else f"cell {base.name!r}: calibration.file"
        raise _fail(f"{what} must be a calibration file ending in .json, got {str(path)!r}", ExitCode.USAGE)
    say: Callable[[str], None] = (lambda t: typer.echo(t, err=True)) if as_json else typer.echo
    # The first Ctrl-C (SIGTERM, SIGHUP) interrupts wherever the session is — a prompt, a capture, a motion —
    # and the clean-up below stops the arm the safe way; further ones are ignored until that has finished.
    with InterruptGuard(lambda t: typer.echo(t, err=True)) as guard:
        try:
            opened = open_cell(cfg, calibrating=guided)  # see the docstring
        except KeyboardInterrupt:
            raise _fail(f"{guard.reason or 'interrupted'} while opening cell {cfg.name!r}", ExitCode.ABORTED) from None
        except (CauteryRuntimeError, HardwareError) as e:
            hint = ""
            if cfg.kind is CellKind.REAL and "calibration" in str(e):
                hint = (
                    " (a real cell opens only with a calibration file that loads, so its first calibration cannot "
                    "run yet: it has no nominal frames to fence the motions with; see runtime/cli/calibrate.py)"
                )
            raise _fail(f"cannot open cell {cfg.name!r}: {e}{hint}") from e
        with opened as c:
            try:
                if c.is_sim:
                    run = CellCalibration.for_sim(c, path, OperatorSession.auto(say))
                else:
                    run = CellCalibration(c, path, OperatorSession(_prompt, say))
            except (CalibrationError, CauteryRuntimeError) as e:
                raise _fail(f"{type(e).__name__}: {e}", _exit_code(e)) from e
            except KeyboardInterrupt:
                raise _fail(guard.reason or "interrupted", ExitCode.ABORTED) from None
            try:
                yield run
            except (CalibrationError, CauteryRuntimeError) as e:
                raise _fail(f"{type(e).__name__}: {e}", _exit_code(e)) from e
            except KeyboardInterrupt:
                raise _fail(
                    f"{guard.reason or 'interrupted'}: calibration aborted — the arm was stopped and holds; "
                    "nothing more was saved",
                    ExitCode.ABORTED,
                ) from None
            finally:
                run.close()


def _transform_doc(t: CalibratedTransform) -> dict[str, Any]:
    xyz, q = to_xyz_quat(t.matrix)
    return {
        "xyz": [float(v) for v in xyz],
        "quat_xyzw": [float(v) for v in q],
        "method": t.method.value,
        "residual_rms_mm": t.residuals.rms * 1e3,
        "residual_max_mm": t.residuals.max * 1e3,
        "bound_rms_mm": t.bounds.rms * 1e3,
        "points": int(t.residuals.per_point.size),
    }


def _check_doc(r: CheckReport) -> dict[str, Any]:
    return {
        "source": r.source,
        "tolerance_mm": r.tolerance * 1e3,
        "max_mm": None if math.isnan(r.max_error) else r.max_error * 1e3,
        "rms_mm": None if math.isnan(r.rms_error) else r.rms_error * 1e3,
        "passed": r.passed,
        "points": [
            {"target_task": list(p.target_task), "error_mm": None if p.error is None else p.error * 1e3}
            for p in r.points
        ],
    }


def _accuracy_doc(run: CellCalibration, cal: Calibration) -> dict[str, Any] | None:
    truth = run.cell.truth
    if truth is None:
        return None
    f = truth.frames
    return calibration_accuracy(cal, f.T_base_camera, f.T_flange_tcp, f.T_base_task).as_dict()


def _finish(run: CellCalibration, step: str, as_json: bool, doc: dict[str, Any]) -> None:
    missing = run.workbook.missing()
    doc = {"step": step, "cell": run.cell.config.name, **doc, "file": str(run.workbook.out), "missing": missing}
    if not missing:
        doc["accuracy_vs_truth"] = _accuracy_doc(run, run.load())
        sim = run.cell.config.sim
        if sim is not None:  # the file fits only the scene it was measured in (runtime.cell refuses another)
            doc["use_with"] = (
                f"a sim cell file with sim.seed: {sim.seed}, sim.perturb_frames: {str(sim.perturb_frames).lower()}, "
                f"calibration.file: {run.workbook.out.resolve()}"
            )
    if as_json:
        typer.echo(json.dumps(doc, indent=2, default=float))
        return
    for k, v in doc.items():
        if k not in ("step", "cell"):
            typer.echo(f"{k}: {v}")


@app.command("intrinsics")
def intrinsics(
    cell: str = _CELL,
    seed: int | None = _SEED,
    out: Path | None = _OUT,
    as_json: bool = _JSON,
    nominal: bool = _NOMINAL,
) -> None:
    """Read the depth stream's intrinsics and depth scale (the cell's resolution) into the calibration."""
    with _session(cell, seed, nominal, out, as_json, guided=True) as run:
        cam = run.intrinsics()
        i = cam.intrinsics
        doc = {
            "serial": cam.serial,
            "depth_scale": cam.depth_scale,
            "intrinsics": [
                {
                    "width": x.width,
                    "height": x.height,
                    "fx": x.fx,
                    "fy": x.fy,
                    "ppx": x.ppx,
                    "ppy": x.ppy,
                    "model": x.model.value,
                }
                for x in i
            ],
        }
        _finish(run, "intrinsics", as_json, doc)


@app.command("handeye")
def handeye(
    cell: str = _CELL,
    seed: int | None = _SEED,
    out: Path | None = _OUT,
    as_json: bool = _JSON,
    nominal: bool = _NOMINAL,
) -> None:
    """Camera → base from the fiducial sphere on the flange (the arm moves through >= 12 poses)."""
    with _session(cell, seed, nominal, out, as_json) as run:
        o = run.handeye()
        doc = {
            "T_base_camera": _transform_doc(o.transform),
            "fiducial_flange_mm": (o.result.fiducial_flange * 1e3).tolist(),
            "poses": len(o.captured),
        }
        _finish(run, "handeye", as_json, doc)


@app.command("pivot")
def pivot(
    cell: str = _CELL,
    seed: int | None = _SEED,
    out: Path | None = _OUT,
    as_json: bool = _JSON,
    nominal: bool = _NOMINAL,
) -> None:
    """Tool tip offset from a pivot about the divot."""
    with _session(cell, seed, nominal, out, as_json, guided=True) as run:
        o = run.pivot()
        doc = {"T_flange_tcp": _transform_doc(o.transform), "tip_mm": (o.result.tip_flange * 1e3).tolist()}
        _finish(run, "pivot", as_json, doc)


@app.command("task")
def task(
    cell: str = _CELL,
    seed: int | None = _SEED,
    out: Path | None = _OUT,
    as_json: bool = _JSON,
    nominal: bool = _NOMINAL,
) -> None:
    """Task frame from the fixture's marks, touched with the calibrated tip (run 'pivot' first)."""
    with _session(cell, seed, nominal, out, as_json, guided=True) as run:
        o = run.task()
        _finish(run, "task", as_json, {"T_base_task": _transform_doc(o.transform)})


@app.command("check")
def check(
    cell: str = _CELL,
    seed: int | None = _SEED,
    out: Path | None = _OUT,
    as_json: bool = _JSON,
    nominal: bool = _NOMINAL,
) -> None:
    """Move the calibrated tip to known points and report the errors in mm (the file is loaded with every
    refusal of a real cell first)."""
    with _session(cell, seed, nominal, out, as_json) as run:
        cal = run.load()
        report = run.check(cal)
        _finish(run, "check", as_json, {"check": _check_doc(report)})
        if not report.passed:
            raise _fail(
                f"check failed: max error {report.max_error * 1e3:.3f} mm (tolerance {report.tolerance * 1e3:.3f} mm)"
            )


@app.command("all")
def all_steps(
    cell: str = _CELL,
    seed: int | None = _SEED,
    out: Path | None = _OUT,
    as_json: bool = _JSON,
    nominal: bool = _NOMINAL,
) -> None:
    """Every step in order (intrinsics, handeye, pivot, task), the file, then the check."""
    with _session(cell, seed, nominal, out, as_json) as run:
        cal = run.run_all()
        report = run.check(cal)
        doc = {
            "T_base_camera": _transform_doc(cal.T_base_camera),
            "T_flange_tcp": _transform_doc(cal.T_flange_tcp),
            "T_base_task": _transform_doc(cal.T_base_task),
            "check": _check_doc(report),
        }
        _finish(run, "all", as_json, doc)
        if not report.passed:
            raise _fail(
                f"check failed: max error {report.max_error * 1e3:.3f} mm (tolerance {report.tolerance * 1e3:.3f} mm)"
            )
