"""The paper's sample-efficiency table (Table II): held-out pair accuracy of T-REX reward nets trained on
13050, 6525, 3262, 1631, 815 and 407 of the training pairs, for a trained stack.

The latents come from the stack's own ONNX encoder (the one its reward was trained with), standardised
and the positions box-scaled as the stack's reward was trained (``latent_norm`` / ``eef_norm`` of its
``training.json``, when recorded), the demos and pairs are rebuilt from its ``training.json``; each net
gets the same number of optimiser steps (``RewardConfig.sample_efficiency_steps``) whatever its pair
count, so the smaller sets get more epochs. The
figures are recorded in the manifest's provenance metrics (``reward.sample_efficiency.<n>``; the ONNX files
and their hashes are untouched) and in ``training.json``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from models.manifest import Manifest, load_manifest, write_manifest
from models.stack import load_stack
from models.training.box_norm import BoxNorm
from models.training.cloud_dataset import scene_clouds
from models.training.config import (
    DEMO_TEST_SEED_BASE,
    DEMO_TRAIN_SEED_BASE,
    SAMPLE_EFFICIENCY_PAIRS,
    TRAINING_RECORD,
    DataParams,
    RewardConfig,
)
from models.training.demo_data import build_demos
from models.training.latent_norm import LatentNorm
from models.training.progress import log
from models.training.reward_training import train_reward
from runtime.perception.manifest_bridge import perception_settings_from_manifest

__all__ = ["sample_efficiency", "record_metrics"]


def record_metrics(stack_dir: str | Path, metrics: dict[str, float]) -> Manifest:
    """Merge ``metrics`` into the manifest's provenance metrics (files untouched) and ``training.json``."""
    d = Path(stack_dir)
    m = load_manifest(d)
    prov = m.provenance.model_copy(update={"metrics": {**m.provenance.metrics, **metrics}})
    new = Manifest.build(m.spec().model_copy(update={"provenance": prov}), m.files)
    write_manifest(new, d)
    rec_path = d / TRAINING_RECORD
    if rec_path.exists():
        rec = json.loads(rec_path.read_text(encoding="utf-8"))
        rec.setdefault("metrics", {}).update(metrics)
        rec_path.write_text(json.dumps(rec, indent=2, default=float) + "\n", encoding="utf-8")
    return new


def sample_efficiency(
    stack_dir: str | Path,
    cache_root: str | Path,
    workers: int = 2,
    pair_counts: tuple[int, ...] = SAMPLE_EFFICIENCY_PAIRS,
    seed: int = 0,
    show_progress: bool = True,
    record: bool = True,
) -> dict[str, float]:
    """``{str(n): held-out accuracy}`` for each pair count (those above the training pair count skipped)."""
    d = Path(stack_dir)
    manifest = load_manifest(d)
    rec_path = d / TRAINING_RECORD
    rec = json.loads(rec_path.read_text(encoding="utf-8")) if rec_path.exists() else {}
    params = DataParams.from_dict(rec["data"]) if "data" in rec else DataParams()
    rc = RewardConfig(**rec["config"]["reward"]) if "config" in rec else RewardConfig()
    perception = perception_settings_from_manifest(manifest.perception)  # the clouds the stack was trained on
    train_c = scene_clouds(
        range(DEMO_TRAIN_SEED_BASE, DEMO_TRAIN_SEED_BASE + params.demo_scenes),
        cache_root,
        "demo-train",
        params.noise_std,
        workers,
        show_progress,
        params.source,
        perception,
    )
    test_c = scene_clouds(
        range(DEMO_TEST_SEED_BASE, DEMO_TEST_SEED_BASE + params.demo_test_scenes),
        cache_root,
        "demo-test",
        params.noise_std,
        workers,
        show_progress,
        params.source,
        perception,
    )
    box = manifest.action_box
    demos = build_demos(params, train_c.attachments, test_c.attachments, box.min, box.max, manifest.start)
    stack = load_stack(d)
    lat_train, lat_test = stack.encode(train_c.points), stack.encode(test_c.points)
    # [m] or, box-normalised below, dimensionless float32
    traj_train: npt.NDArray[np.floating[Any]] = demos.train.trajectories
    traj_test: npt.NDArray[np.floating[Any]] = demos.test.trajectories
    ln = rec.get("latent_norm")
    if isinstance(ln, dict):
        norm = LatentNorm(np.asarray(ln["mean"], np.float32), np.asarray(ln["std"], np.float32))
        lat_train, lat_test = norm.apply(lat_train), norm.apply(lat_test)
    if isinstance(rec.get("eef_norm"), dict):
        en = BoxNorm.from_box(box.min, box.max)
        traj_train, traj_test = en.apply(traj_train), en.apply(traj_test)
    test = (traj_test, lat_test, demos.test_pairs)
    out: dict[str, float] = {}
    for n in pair_counts:
        if n > len(demos.train_pairs):
            continue
        res = train_reward(
            traj_train,
            lat_train,
            demos.train_pairs[:n],
            test,
            1,
            rc.batch,
            rc.lr,
            rc.weight_decay,
            seed,
            None,
            f"reward {n} pairs",
            min_steps=rc.sample_efficiency_steps,
            show_progress=show_progress,
            latent_noise=rc.latent_noise,
            branch_dropout=rc.branch_dropout,
            average_from=rc.average_from,
        )
        out[str(n)] = res.test_accuracy
        log(f"sample efficiency: {n} pairs -> held-out accuracy {res.test_accuracy:.4f}")
    if record:
        record_metrics(d, {f"reward.sample_efficiency.{n}": float(a) for n, a in out.items()})
    return out
