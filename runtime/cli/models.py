"""``cautery models …``: verify, import, evaluate ONNX model stacks.

``verify`` needs onnxruntime only. ``import`` needs torch (the ``train`` extra); it is imported lazily inside
the command, with a clear message if it is missing.
"""

from __future__ import annotations

import json
from enum import Enum
from pathlib import Path
from typing import Annotated

import typer

from models.errors import ModelError, StackNotFoundError
from models.manifest import NoiseConvention, ObservationPart
from models.stack import DEFAULT_STACK_DIR
from models.verify import VerificationReport, verify_stack

__all__ = ["app", "verify", "import_stack", "ObservationOrder"]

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
        float | None, typer.Option(help="OOD Chamfer threshold [m²] (default: an uncalibrated placeholder)")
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
