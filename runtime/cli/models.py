"""``cautery models …``: verify, import, evaluate ONNX model stacks.

``verify`` needs onnxruntime only. ``import`` needs torch (the ``train`` extra); it is imported lazily inside
the command, with a clear message if it is missing.
"""

from __future__ import annotations

import json
from enum import Enum
from pathlib import Path
from typing import Annotated, Any, cast

import typer

from models.errors import ModelError, StackNotFoundError
from models.manifest import NoiseConvention, ObservationPart
from models.stack import DEFAULT_STACK_DIR
from models.verify import VerificationReport, verify_stack

__all__ = ["app", "verify", "import_stack", "train", "evaluate", "ObservationOrder"]

app = typer.Typer(help="ONNX model stacks: verify, import, train, eval.", no_args_is_help=True)

_TRAIN_HINT = "pip install '.[train]'"


class ObservationOrder(str, Enum):
    """Order of the policy observation vector the checkpoint was trained with."""

    EEF_LATENT = "eef-latent"
    LATENT_EEF = "latent-eef"

    def layout(self) -> tuple[ObservationPart, ObservationPart]:
        if self is ObservationOrder.EEF_LATENT:
            return (ObservationPart.EEF, ObservationPart.LATENT)
        return (ObservationPart.LATENT, ObservationPart.EEF)


def _fail(message: str) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code=1)


def _print_report(report: VerificationReport) -> None:
    typer.echo(f"stack {report.directory}")
    for issue in report.manifest_issues:
        typer.echo(f"  FAIL {issue}")
    for f in report.files:
        digest = (f.sha256 or "-")[:16]
        typer.echo(f"  {'ok  ' if f.ok else 'FAIL'} {f.role.value:8s} {f.file:20s} sha256 {digest}")
        for issue in f.issues:
            typer.echo(f"       {issue}")
    m = report.manifest
    if m is not None:  # not a problem of the files: what the gate is (a real cell plans only with a calibrated one)
        c = m.ood.calibration
        typer.echo(
            f"  ood gate: threshold {m.ood.threshold:.3g} m², "
            + (
                f"calibrated on {c.n_clouds} in-distribution clouds (p99 {c.p99:.3g} m², max {c.max:.3g} m²)"
                if c is not None
                else "UNCALIBRATED (no ood.calibration: random weights or an imported checkpoint) — the sim cell "
                "plans with it, a real cell refuses it"
            )
        )
    typer.echo("verified: OK" if report.ok else f"verification FAILED: {len(report.issues)} problem(s)")


@app.command("verify")
def verify(
    directory: Annotated[
        Path | None, typer.Argument(help="stack folder (default: the shipped stack models/stacks/default)")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the report as JSON")] = False,
    run: Annotated[bool, typer.Option(help="also run each graph once on seeded inputs")] = True,
) -> None:
    """Check every file of a stack against its manifest: sha256, graph input/output names, shapes, dtypes."""
    d = directory if directory is not None else DEFAULT_STACK_DIR
    try:
        report = verify_stack(d, run=run)
    except StackNotFoundError as e:
        hint = "; the shipped default stack does not exist yet: pass a folder" if directory is None else ""
        raise _fail(f"{e}{hint}") from e
    except ModelError as e:
        raise _fail(str(e)) from e
    if as_json:
        typer.echo(json.dumps(report.to_dict(), indent=2))
    else:
        _print_report(report)
    if not report.ok:
        first = report.issues[0]
        typer.echo(f"error: {first}", err=True)
        raise typer.Exit(code=1)


@app.command("import")
def import_stack(
    encoder: Annotated[Path, typer.Option(help="authors' AutoEncoder state_dict (torch.save)")],
    reward: Annotated[Path, typer.Option(help="authors' RewardNetPointCloudEEF state_dict")],
    policy: Annotated[Path, typer.Option(help="authors' ActorCritic state_dict (PPO model_*.pt)")],
    out: Annotated[Path, typer.Option(help="stack folder to write")],
    noise: Annotated[
        NoiseConvention, typer.Option(help="sampling std convention; the authors' code samples with std²")
    ] = NoiseConvention.STD_SQUARED,
    observation: Annotated[
        ObservationOrder, typer.Option(help="observation order the policy was trained with (authors' order)")
    ] = ObservationOrder.EEF_LATENT,
    ood_threshold: Annotated[
        float | None, typer.Option(help="OOD Chamfer threshold in m² (default: an uncalibrated placeholder)")
    ] = None,
    force: Annotated[bool, typer.Option(help="replace a non-empty OUT folder")] = False,
) -> None:
    """Import checkpoints laid out like the authors' into a verified ONNX stack."""
    try:
        from models import authors_import
        from models.defaults import UNCALIBRATED_OOD_THRESHOLD
    except ModuleNotFoundError as e:
        if e.name and e.name.split(".")[0] == "torch":
            raise _fail(f"torch is needed for `cautery models import`: {_TRAIN_HINT}") from e
        raise
    from models.manifest import ObservationSpec

    try:
        manifest = authors_import.import_authors_stack(
            encoder,
            reward,
            policy,
            out,
            noise=noise,
            observation=ObservationSpec(layout=observation.layout(), size=259),
            ood_threshold=UNCALIBRATED_OOD_THRESHOLD if ood_threshold is None else ood_threshold,
            overwrite=force,
        )
    except (ModelError, ValueError) as e:
        raise _fail(str(e)) from e
    typer.echo(
        f"wrote stack {out} (noise {manifest.noise.convention.value}, observation "
        f"{[p.value for p in manifest.observation.layout]})"
    )
    for role, digest in manifest.hashes().items():
        typer.echo(f"  {role:8s} sha256 {digest}")


def _training_import_error(e: ModuleNotFoundError, command: str) -> typer.Exit:
    if e.name and e.name.split(".")[0] == "torch":
        return _fail(f"torch is needed for `cautery models {command}`: {_TRAIN_HINT}")
    raise e


@app.command("train")
def train(
    smoke: Annotated[
        bool, typer.Option("--smoke", help="tiny stack for CI (< 2 min); not a usable model")
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option(
            help="stack folder to write (replaced); default: the shipped stack, or WORKDIR/smoke-stack"
        ),
    ] = None,
    workdir: Annotated[
        Path | None, typer.Option(help="cache + checkpoints (resumable); default: data/training")
    ] = None,
    seed: Annotated[int, typer.Option(min=0, help="training seed")] = 0,
    eval_scenes: Annotated[int, typer.Option(min=1, help="held-out scenes evaluated after training")] = 100,
    evaluate: Annotated[
        bool, typer.Option(help="evaluate the stack after training (into training.json)")
    ] = True,
) -> None:
    """Train the whole stack in the mock cell (data → AE → T-REX → PPO → export), resumable from WORKDIR."""
    try:
        from models.training.config import TrainingConfig
        from models.training.pipeline import DEFAULT_WORKDIR, train_stack
    except ModuleNotFoundError as e:
        raise _training_import_error(e, "train") from e
    work = workdir if workdir is not None else DEFAULT_WORKDIR
    cfg = TrainingConfig.smoke(seed) if smoke else TrainingConfig.full(seed)
    target = out if out is not None else (work / "smoke-stack" if smoke else DEFAULT_STACK_DIR)
    try:
        result = train_stack(
            cfg, target, work, evaluate=evaluate, eval_scenes=min(eval_scenes, 5) if smoke else eval_scenes
        )
    except ModelError as e:
        raise _fail(str(e)) from e
    typer.echo(f"wrote stack {result.out_dir} in {result.timings.get('total', 0.0):.0f} s")
    for k in ("reward.heldout_accuracy", "autoencoder.val_chamfer_mean"):
        if k in result.metrics:
            typer.echo(f"  {k} = {result.metrics[k]:.6g}")


@app.command("eval")
def evaluate(
    directory: Annotated[
        Path | None, typer.Argument(help="stack folder (default: the shipped stack models/stacks/default)")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the figures as JSON")] = False,
    png: Annotated[Path | None, typer.Option(help="write the learned-reward heat map PNG here")] = None,
    scenes: Annotated[int, typer.Option(min=1, max=10_000, help="held-out planning scenes")] = 100,
    baselines: Annotated[
        bool, typer.Option(help="also plan with the baselines shipped beside the stack")
    ] = True,
    workdir: Annotated[Path | None, typer.Option(help="cloud cache; default: data/training")] = None,
    sample_efficiency: Annotated[
        bool,
        typer.Option(
            "--sample-efficiency", help="(re)train the reward nets on 13050 … 407 pairs (torch, minutes)"
        ),
    ] = False,
    record: Annotated[
        bool, typer.Option("--record", help="with --sample-efficiency: store the table in the manifest")
    ] = False,
) -> None:
    """Held-out figures of a stack: AE Chamfer, reward pair accuracy, sample efficiency, planning success."""
    if png is not None:  # before minutes of evaluation, not after
        from runtime.cli.output_paths import check_output_file

        check_output_file(png, "--png", (".png",))
    try:
        from models.training.evaluation import evaluate_stack
        from models.training.pipeline import DEFAULT_WORKDIR
    except ModuleNotFoundError as e:
        raise _training_import_error(e, "eval") from e
    d = directory if directory is not None else DEFAULT_STACK_DIR
    work = workdir if workdir is not None else DEFAULT_WORKDIR
    se: dict[str, float] | None = None
    if sample_efficiency:
        try:
            from models.training.sample_efficiency import sample_efficiency as run_sample_efficiency

            se = run_sample_efficiency(d, work / "clouds", record=record, show_progress=not as_json)
        except ModuleNotFoundError as e:
            raise _training_import_error(e, "eval --sample-efficiency") from e
        except ModelError as e:
            raise _fail(str(e)) from e
    try:
        figures = evaluate_stack(
            d, work / "clouds", scenes, png=png, baselines=baselines, show_progress=not as_json
        )
    except ModelError as e:
        raise _fail(str(e)) from e
    if se is not None:
        figures["sample_efficiency"] = se
    if as_json:
        typer.echo(json.dumps(figures, indent=2))
        return
    ae = cast(dict[str, Any], figures["autoencoder"])
    rw = cast(dict[str, Any], figures["reward"])
    typer.echo(f"stack {d}")
    typer.echo(
        f"  autoencoder held-out Chamfer {ae['heldout_chamfer_mean_m2']:.3g} m², "
        f"{ae['ood_refused']} refused by the OOD gate"
    )
    typer.echo(f"  reward held-out pair accuracy {rw['heldout_pair_accuracy']:.4f}")
    for n, acc in cast(dict[str, float], figures["sample_efficiency"]).items():
        typer.echo(f"  sample efficiency {n:>6} pairs: {acc:.4f}")
    for name, p in cast(dict[str, dict[str, Any]], figures["planning"]).items():
        typer.echo(
            f"  planning {name:10s} success {p['success_rate']:.2f}  planned {p['planned']}/{p['scenes']}  "
            f"median error {p['median_error_mm']:.1f} mm"
        )
