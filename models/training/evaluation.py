"""Evaluation of a stack on held-out data of the mock cell (``cautery models eval``).

Figures (all through onnxruntime — the stack as the runtime loads it):

- ``autoencoder``: Chamfer [m²] of the held-out evaluation clouds to their reconstruction (the OOD metric)
  and how many the stack's gate would refuse;
- ``reward``: held-out pair accuracy — the demo pairs of the held-out demo scenes (rebuilt from the stack's
  ``training.json``), the preferred one must get the higher learned return; and where the learned reward
  peaks on the attachment's plane (81 × 81 grid over the box) vs the true attachment, per eval scene;
- ``sample_efficiency``: the accuracy of reward nets trained on 13050 … 407 pairs (recorded at train time
  in the manifest's metrics);
- ``planning``: open-loop planning success over ``scenes`` held-out scenes (scene seeds
  ``EVAL_SEED_BASE + i``, never trained on; clouds through the full virtual D405 → runtime perception),
  each planned by
  :class:`runtime.planner.Planner` (N rollouts × T steps, argmax of the learned return, the convergence
  rule, the OOD gate enforced) with seed ``EVAL_SEED_BASE + i``; success = status ``planned`` and the
  truncated end point within ``tolerance`` (5 mm) of the true attachment. For the learned-reward policy
  and every baseline shipped beside the stack (oracle = PPO on the ground-truth reward; BC pair / total /
  perfect).
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from models.manifest import load_manifest
from models.stack import ModelStack, load_stack
from models.training.baseline_stacks import baseline_stack, read_baselines
from models.training.cloud_dataset import CloudSet, CloudSource, scene_clouds
from models.training.config import (
    DEMO_TEST_SEED_BASE,
    DEMO_TRAIN_SEED_BASE,
    EVAL_SEED_BASE,
    SAMPLE_EFFICIENCY_PAIRS,
    TRAINING_RECORD,
    DataParams,
)
from models.training.demo_data import build_demos
from models.training.progress import log, progress
from runtime.perception import PerceptionSettings
from runtime.perception.manifest_bridge import perception_settings_from_manifest

__all__ = [
    "SUCCESS_TOLERANCE",
    "PlanningOutcome",
    "planning_success",
    "stack_pair_accuracy",
    "eval_clouds",
    "evaluate_stack",
]

SUCCESS_TOLERANCE = 0.005
"""[m] the truncated end point must lie this close to the true attachment."""


@dataclass(frozen=True)
class PlanningOutcome:
    """Planning over held-out scenes: rates in [0, 1], errors of the planned end points [mm]."""

    policy: str
    scenes: int
    success_rate: float
    planned: int
    no_convergence: int
    ood_refused: int
    median_error_mm: float
    mean_error_mm: float
    mean_truncation_index: float


def planning_success(
    stack: ModelStack,
    clouds: CloudSet,
    name: str,
    tolerance: float = SUCCESS_TOLERANCE,
    show_progress: bool = True,
) -> tuple[PlanningOutcome, npt.NDArray[np.float64]]:
    """Plan every cloud with :class:`runtime.planner.Planner`: the outcome, and the per-scene end-point
    errors [m], shape (S,) (NaN: no plan)."""
    from runtime.planner import Planner, PlannerSettings, PlanStatus

    planner = Planner(stack, PlannerSettings())
    errors = np.full(len(clouds), np.nan)
    status = []
    ks = []
    with progress(f"plan {name}", len(clouds), show_progress) as advance:
        for i in range(len(clouds)):
            res = planner.plan(clouds.points[i], seed=EVAL_SEED_BASE + i)
            status.append(res.status)
            if res.status is PlanStatus.PLANNED and res.attachment is not None:
                errors[i] = float(np.linalg.norm(res.attachment - clouds.attachments[i]))
                ks.append(res.truncation_index or 0)
            advance(1)
    ok = ~np.isnan(errors)
    out = PlanningOutcome(
        policy=name,
        scenes=len(clouds),
        success_rate=float(np.mean(np.where(ok, errors, np.inf) <= tolerance)),
        planned=int(sum(s is PlanStatus.PLANNED for s in status)),
        no_convergence=int(sum(s is PlanStatus.NO_CONVERGENCE for s in status)),
        ood_refused=int(sum(s is PlanStatus.OOD_REFUSED for s in status)),
        median_error_mm=float(np.median(errors[ok]) * 1e3) if ok.any() else float("nan"),
        mean_error_mm=float(np.mean(errors[ok]) * 1e3) if ok.any() else float("nan"),
        mean_truncation_index=float(np.mean(ks)) if ks else float("nan"),
    )
    return out, errors


def stack_pair_accuracy(
    stack: ModelStack, clouds: npt.ArrayLike, trajectories: npt.ArrayLike, pairs: npt.ArrayLike
) -> float:
    """Pair accuracy of the stack's ONNX reward.

    clouds (K, P, 3) [m], trajectories (K, C, T+1, 3) [m], pairs (M, 4) rows (scene, i, j, label).
    """
    c = np.asarray(clouds, np.float32)
    tr = np.asarray(trajectories, np.float32)
    pr = np.asarray(pairs, np.int64)
    k, n_traj, t1, _ = tr.shape
    returns = np.empty((k, n_traj))
    for s in range(k):
        latent = stack.encode(c[s : s + 1])
        returns[s] = stack.reward(latent, tr[s].reshape(-1, 3)).reshape(n_traj, t1).sum(1, dtype=np.float64)
    pred = (returns[pr[:, 0], pr[:, 2]] > returns[pr[:, 0], pr[:, 1]]).astype(np.int64)
    return float(np.mean(pred == pr[:, 3]))


def _record(stack_dir: Path) -> dict[str, object]:
    p = stack_dir / TRAINING_RECORD
    return json.loads(p.read_text(encoding="utf-8")) if p.exists() else {}


def eval_clouds(
    scenes: int,
    cache_root: str | Path,
    noise_std: float,
    workers: int = 2,
    show_progress: bool = True,
    perception: PerceptionSettings | None = None,
) -> CloudSet:
    """The held-out evaluation clouds (full virtual D405 path), scene seeds ``EVAL_SEED_BASE + i``, processed
    with ``perception`` (default ``PerceptionSettings()``)."""
    seeds = range(EVAL_SEED_BASE, EVAL_SEED_BASE + scenes)
    return scene_clouds(
        seeds, cache_root, "eval", noise_std, workers, show_progress, CloudSource.VIRTUAL_D405, perception
    )


def evaluate_stack(
    stack_dir: str | Path,
    cache_root: str | Path,
    scenes: int = 100,
    png: str | Path | None = None,
    workers: int = 2,
    baselines: bool = True,
    show_progress: bool = True,
    params: DataParams | None = None,
) -> dict[str, object]:
    """All figures of a stack as a JSON-able dict (see the module docstring).

    ``params``: the data parameters the stack was trained with (default: from its ``training.json``).
    """
    d = Path(stack_dir)
    manifest = load_manifest(d)
    stack = load_stack(d)
    record = _record(d)
    if params is None:
        data = record.get("data")
        params = DataParams.from_dict(dict(data)) if isinstance(data, dict) else DataParams()
    out: dict[str, object] = {"stack": str(d), "hashes": manifest.hashes(), "scenes": scenes}
    # the stack's own perception (its manifest), as the runtime would process the clouds
    perception = perception_settings_from_manifest(manifest.perception)
    ev = eval_clouds(scenes, cache_root, params.noise_std, workers, show_progress, perception)
    rec = np.array([stack.reconstruction_error(p) for p in ev.points])
    out["autoencoder"] = {
        "heldout_chamfer_mean_m2": float(rec.mean()),
        "heldout_chamfer_p99_m2": float(np.percentile(rec, 99)),
        "heldout_chamfer_rms_mm": float(np.sqrt(rec.mean() / 2) * 1e3),
        "ood_threshold_m2": manifest.ood.threshold,
        "ood_refused": int(sum(manifest.ood.is_out_of_distribution(float(r)) for r in rec)),
        "train_val_chamfer_mean_m2": manifest.provenance.metrics.get("autoencoder.val_chamfer_mean"),
    }
    # reward: held-out pairs rebuilt from the data params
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
    box = manifest.action_box
    demos = build_demos(params, train_c.attachments, test_c.attachments, box.min, box.max, manifest.start)
    out["reward"] = {
        "heldout_pair_accuracy": stack_pair_accuracy(
            stack, test_c.points, demos.test.trajectories, demos.test_pairs
        ),
        "train_pair_accuracy": stack_pair_accuracy(
            stack, train_c.points, demos.train.trajectories, demos.train_pairs
        ),
        "heldout_pairs": int(demos.test_pairs.shape[0]),
        "heldout_scenes": params.demo_test_scenes,
    }
    # where the learned reward peaks on the plane of the attachment, per held-out eval scene
    from models.training.heatmap import reward_grid

    peak = np.empty(len(ev))
    for i in range(len(ev)):
        b = ev.attachments[i]
        xs, ys, r = reward_grid(stack, ev.points[i], float(max(b[2], box.min[2])), n=81)
        iy, ix = np.unravel_index(int(np.argmax(r)), r.shape)
        peak[i] = float(np.hypot(xs[ix] - b[0], ys[iy] - b[1]))
    out["reward"]["heldout_peak_error_mm"] = {  # type: ignore[index]
        "median": float(np.median(peak) * 1e3),
        "p90": float(np.percentile(peak, 90) * 1e3),
        "within_5mm": float(np.mean(peak <= SUCCESS_TOLERANCE)),
        "grid_step_mm": float((box.max[0] - box.min[0]) / 80 * 1e3),
    }
    m = manifest.provenance.metrics
    out["sample_efficiency"] = {
        str(n): m[f"reward.sample_efficiency.{n}"]
        for n in SAMPLE_EFFICIENCY_PAIRS
        if f"reward.sample_efficiency.{n}" in m
    }
    planning: dict[str, object] = {}
    learned, _ = planning_success(stack, ev, "learned", show_progress=show_progress)
    planning["learned"] = asdict(learned)
    if baselines:
        with tempfile.TemporaryDirectory(prefix="cautery-eval-") as tmp:
            for name in read_baselines(d):
                st = load_stack(baseline_stack(d, name, tmp))
                res, _ = planning_success(st, ev, name, show_progress=show_progress)
                planning[name] = asdict(res)
    out["planning"] = planning
    rates = {k: v["success_rate"] for k, v in planning.items()}  # type: ignore[index]
    summary: dict[str, object] = {"success_rates": rates}
    if "oracle" in rates:
        summary["learned_minus_oracle"] = rates["learned"] - rates["oracle"]
    bc = {k: r for k, r in rates.items() if k.startswith("bc_")}
    if bc:
        summary["learned_above_every_bc"] = all(rates["learned"] > r for r in bc.values())
    out["summary"] = summary
    if png is not None:
        from models.training.heatmap import plot_reward_heatmap

        out["heatmap_png"] = str(plot_reward_heatmap(stack, ev.points, ev.attachments, png))
    log(f"eval: {json.dumps(summary)}")
    return out
