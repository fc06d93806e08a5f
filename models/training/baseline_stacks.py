"""Baseline policies shipped beside a stack for evaluation (oracle, BC pair, BC total, BC perfect).

A stack folder may hold, besides its four contract files, ``baselines.json`` and one
``baseline-<name>-policy.onnx`` per baseline: a policy graph with the same contract as ``policy.onnx``. The
runtime never reads them. :func:`baseline_stack` assembles a complete, verified stack in a temporary folder
(the stack's encoder, decoder and reward + the baseline policy, the manifest with that file's sha256), so
the evaluation plans with every baseline through the very same loader and planner as the real stack.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from models.errors import ExportParityError, ModelError, StackNotFoundError
from models.export import StackNetworks, check_parity, export_graph
from models.manifest import FileSpec, Manifest, StackRole, StackSpec, load_manifest, write_manifest
from models.training.progress import log
from models.verify import sha256_hex

__all__ = ["BASELINES_FILE", "write_baseline_policies", "read_baselines", "baseline_stack"]

BASELINES_FILE = "baselines.json"


def write_baseline_policies(
    out_dir: str | Path, policies: dict[str, StackNetworks], spec: StackSpec
) -> dict[str, dict[str, str]]:
    """Export each baseline's policy graph into ``out_dir`` (parity-checked) and write ``baselines.json``."""
    out = Path(out_dir)
    index: dict[str, dict[str, str]] = {}
    for name, nets in policies.items():
        data = export_graph(StackRole.POLICY, nets, spec)
        try:
            check_parity(StackRole.POLICY, data, nets, spec)
        except ExportParityError as e:  # a baseline is evaluation-only: skip it, say so, keep the stack
            log(f"baseline {name} NOT shipped: {e}")
            continue
        file = f"baseline-{name}-policy.onnx"
        (out / file).write_bytes(data)
        index[name] = {"file": file, "sha256": sha256_hex(data)}
    (out / BASELINES_FILE).write_text(json.dumps(index, indent=2) + "\n", encoding="utf-8")
    return index


def read_baselines(stack_dir: str | Path) -> dict[str, dict[str, str]]:
    """``{name: {file, sha256}}`` of the baselines beside a stack ({} when it has none)."""
    p = Path(stack_dir) / BASELINES_FILE
    if not p.exists():
        return {}
    data = json.loads(p.read_text(encoding="utf-8"))
    if not isinstance(data, dict):
        raise ModelError(f"{p}: expected a JSON object of baselines")
    return data


def baseline_stack(stack_dir: str | Path, name: str, work: str | Path) -> Path:
    """A complete stack folder ``work/<name>`` = the stack with ``name``'s policy; verified on load."""
    src = Path(stack_dir)
    base = read_baselines(src)
    if name not in base:
        raise StackNotFoundError(f"{src} has no baseline {name!r}; it has {sorted(base)}")
    manifest = load_manifest(src)
    dst = Path(work) / name
    if dst.exists():
        shutil.rmtree(dst)
    dst.mkdir(parents=True)
    for role in (StackRole.ENCODER, StackRole.DECODER, StackRole.REWARD):
        f = manifest.files.get(role).file
        shutil.copyfile(src / f, dst / f)
    entry = base[name]
    shutil.copyfile(src / entry["file"], dst / "policy.onnx")
    old = manifest.files.policy
    files = manifest.files.model_copy(
        update={
            "policy": FileSpec(
                file="policy.onnx", sha256=entry["sha256"], inputs=old.inputs, outputs=old.outputs
            )
        }
    )
    write_manifest(Manifest.build(manifest.spec(), files), dst)
    return dst
