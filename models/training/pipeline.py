"""The whole run: mock-cell data → autoencoder → T-REX reward → PPO policy (+ oracle, BC baselines) →
ONNX export with a calibrated OOD gate → the stack folder with its manifest and data-free provenance.

Work dir layout (default ``data/training``, git-ignored): ``clouds/<label>-<hash>/chunk_*.npz`` (shared
cache of rendered clouds, keyed by their parameters) and ``run-<hash>/`` (per data params + seed: the
checkpoints ``autoencoder-<h>.pt``, ``reward-<h>.pt``, ``reward_se_<n>-<h>.pt``, ``policy_learned-<h>.pt``,
``policy_oracle-<h>.pt``, each ``<h>`` a hash of the configs that stage depends on), so an interrupted run
resumes where it stopped and a change of one stage's budget retrains only that stage and those after it.

Stack folder: the four ONNX files + ``manifest.json`` (provenance: data description, seed, ``git describe``,
creation time, metrics), ``training.json`` (config, data params, perception settings, per-stage figures and
wall times: the data-free provenance; the data are re-created from it), and, unless smoke, the baseline
policies for evaluation (``baselines.json``, ``baseline-<name>-policy.onnx``).

Inputs: the encoder trains on clouds scaled from the perception crop box onto [−1, 1]³
(:mod:`models.training.cloud_norm`); the reward, policy and BC nets on standardised latents
(:mod:`models.training.latent_norm`) and box-scaled positions (:mod:`models.training.eef_norm`). The cloud
and position maps are folded into the first layers at export; the latent standardisation is exported as two
ops in front of the reward and policy graphs (folding it loses float32 precision:
:class:`models.networks.LatentStandardisation`). So the ONNX graphs keep the contract (clouds and positions in
metres, the raw latent) and the paper's layers. The export's parity check feeds the stack's own
latents (held-out AE clouds).

OOD threshold: ``ood_margin`` (1.5) × the 99th percentile of the decoder's Chamfer error over the held-out 5 %
of the autoencoder clouds (in-distribution, never trained on). The manifest's ``ood.calibration`` records
those statistics.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path

import numpy as np
import torch

from models.defaults import PAPER_ACTION_BOX, PAPER_START, paper_stack_spec
from models.export import StackNetworks, export_stack
from models.manifest import (
    Manifest,
    OodCalibration,
    OodSpec,
    PerceptionSpec,
    ReturnNormalisation,
)
from models.networks import ActorCritic, LatentStandardisation
from models.training.autoencoder_training import encode_clouds, train_autoencoder
from models.training.baseline_stacks import write_baseline_policies
from models.training.bc_baselines import bc_pair_trajectories, bc_total_trajectories, train_bc
from models.training.box_norm import BoxNorm
from models.training.cloud_dataset import scene_clouds
from models.training.cloud_norm import folded_encoder
from models.training.config import (
    AE_SEED_BASE,
    DEMO_TEST_SEED_BASE,
    DEMO_TRAIN_SEED_BASE,
    SAMPLE_EFFICIENCY_PAIRS,
    TRAINING_RECORD,
    TrainingConfig,
)
from models.training.demo_data import build_demos
from models.training.eef_norm import fold_policy_eef, fold_reward_eef
from models.training.latent_norm import LatentNorm
from models.training.policy_training import gt_step_reward, learned_step_reward, train_policy
from models.training.progress import log
from models.training.reward_training import train_reward, trajectory_returns

__all__ = ["DEFAULT_WORKDIR", "TrainResult", "perception_spec", "train_stack"]

_LATENT = "standardised-latent-v1+box-scaled-eef-v1"
"""Part of the reward/policy checkpoint keys: they train on standardised latents and box-scaled positions."""

DEFAULT_WORKDIR = Path(__file__).resolve().parents[2] / "data" / "training"
"""Default work dir (``<repo>/data/training``; ``data/`` is git-ignored)."""


@dataclass(frozen=True)
class TrainResult:
    """Where the stack went, its manifest, the run's figures and wall times [s]."""

    out_dir: Path
    manifest: Manifest
    metrics: dict[str, float]
    timings: dict[str, float]


def crop_norm() -> BoxNorm:
    """The map of the runtime's default perception crop box onto [−1, 1]³ (the encoder's input scaling)."""
    from runtime.perception import PerceptionSettings

    crop = PerceptionSettings().crop
    return BoxNorm.from_box(crop.min, crop.max)


def perception_spec() -> tuple[PerceptionSpec, dict[str, object]]:
    """The manifest's :class:`PerceptionSpec` for the runtime's default perception settings, and their exact
    ``PerceptionSettings.to_dict()`` (recorded in ``training.json``).

    The spec is the runtime bridge's exact image of the settings, so the runtime, which builds its perception
    from the manifest, processes clouds as training did. (Before session 6 this mapped the grid outlier
    filter to the nearest ``radius`` filter, so a deployed stack filtered with another filter than it was
    trained with.)
    """
    from runtime.perception import PerceptionSettings
    from runtime.perception.manifest_bridge import manifest_perception_from_settings

    s = PerceptionSettings()
    return manifest_perception_from_settings(s), s.to_dict()


def _key(*parts: object) -> str:
    """8 hex digits of a hash of ``parts`` (dataclasses as dicts)."""
    plain = [asdict(p) if is_dataclass(p) and not isinstance(p, type) else p for p in parts]
    blob = json.dumps(plain, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:8]


def train_stack(
    cfg: TrainingConfig,
    out_dir: str | Path,
    workdir: str | Path = DEFAULT_WORKDIR,
    show_progress: bool = True,
    evaluate: bool = True,
    eval_scenes: int = 100,
) -> TrainResult:
    """Run everything, write the stack to ``out_dir`` (replaced); resumes from ``workdir``'s checkpoints."""
    t_start = time.perf_counter()
    torch.set_num_threads(max(1, cfg.workers))
    work = Path(workdir)
    clouds_root = work / "clouds"
    # checkpoints are keyed by what determines each stage, so changing a later stage's budget keeps the
    # earlier stages' checkpoints (e.g. a longer PPO reuses the autoencoder and the reward)
    # the perception settings render the clouds every stage trains on: part of the run's key
    pspec, pdict = perception_spec()
    run = work / f"run-{_key(cfg.data, cfg.seed, pdict)}{'-smoke' if cfg.is_smoke else ''}"
    k_ae = _key(cfg.autoencoder)
    k_rw = _key(cfg.autoencoder, cfg.reward, _LATENT)
    run.mkdir(parents=True, exist_ok=True)
    log(f"training {'SMOKE ' if cfg.is_smoke else ''}stack: run dir {run}, out {out_dir}, seed {cfg.seed}")
    timings: dict[str, float] = {}
    metrics: dict[str, float] = {}
    dp = cfg.data
    box_min, box_max, start = PAPER_ACTION_BOX.min, PAPER_ACTION_BOX.max, PAPER_START

    def lap(name: str, t0: float) -> float:
        timings[name] = time.perf_counter() - t0
        log(f"{name}: {timings[name]:.1f} s")
        return time.perf_counter()

    # --- data -------------------------------------------------------------------------------------------
    t = time.perf_counter()
    ae = scene_clouds(
        range(AE_SEED_BASE, AE_SEED_BASE + dp.ae_clouds),
        clouds_root,
        "ae",
        dp.noise_std,
        cfg.workers,
        show_progress,
        dp.source,
    )
    demo_train = scene_clouds(
        range(DEMO_TRAIN_SEED_BASE, DEMO_TRAIN_SEED_BASE + dp.demo_scenes),
        clouds_root,
        "demo-train",
        dp.noise_std,
        cfg.workers,
        show_progress,
        dp.source,
    )
    demo_test = scene_clouds(
        range(DEMO_TEST_SEED_BASE, DEMO_TEST_SEED_BASE + dp.demo_test_scenes),
        clouds_root,
        "demo-test",
        dp.noise_std,
        cfg.workers,
        show_progress,
        dp.source,
    )
    demos = build_demos(dp, demo_train.attachments, demo_test.attachments, box_min, box_max, start)
    frac_pref = float(demos.train_pairs[:, 3].mean())
    log(
        f"demos: {demos.train.trajectories.shape} train, {demos.test.trajectories.shape} held out; "
        f"{len(demos.train_pairs)} train pairs ({frac_pref:.2f} prefer j), {len(demos.test_pairs)} test pairs"
    )
    t = lap("data", t)

    # --- autoencoder ------------------------------------------------------------------------------------
    n_val = max(2, len(ae) // 20)
    ae_train, ae_val = ae.subset(np.arange(len(ae) - n_val)), ae.subset(np.arange(len(ae) - n_val, len(ae)))
    aer = train_autoencoder(
        ae_train.points,
        ae_val.points,
        cfg.autoencoder,
        cfg.seed,
        run / f"autoencoder-{k_ae}.pt",
        show_progress,
        input_norm=crop_norm() if cfg.autoencoder.scale_input else None,
    )
    # the exported encoder takes metres: the input scaling folded into conv1 (models.training.cloud_norm)
    encoder = folded_encoder(aer.model.encoder)
    metrics["autoencoder.lambda"] = aer.lam
    metrics["autoencoder.val_chamfer_mean"] = float(aer.val_chamfer.mean())
    metrics["autoencoder.val_chamfer_p99"] = float(np.percentile(aer.val_chamfer, 99))
    metrics["autoencoder.epochs"] = float(cfg.autoencoder.epochs)
    lat_train = encode_clouds(aer.model, demo_train.points)
    lat_test = encode_clouds(aer.model, demo_test.points)
    lat_ae = encode_clouds(aer.model, ae_train.points)
    # the reward, policies and BC nets train on standardised latents; folded into their first layers at
    # export (models.training.latent_norm)
    lnorm = LatentNorm.fit(lat_ae)
    lat_train, lat_test, lat_ae = lnorm.apply(lat_train), lnorm.apply(lat_test), lnorm.apply(lat_ae)
    # and on box-scaled positions (models.training.eef_norm), folded in at export too
    enorm = BoxNorm.from_box(box_min, box_max)
    traj_train, traj_test = enorm.apply(demos.train.trajectories), enorm.apply(demos.test.trajectories)
    t = lap("autoencoder", t)

    # --- reward (T-REX) -----------------------------------------------------------------------------------
    rc = cfg.reward
    test = (traj_test, lat_test, demos.test_pairs)
    rr = train_reward(
        traj_train,
        lat_train,
        demos.train_pairs,
        test,
        rc.epochs,
        rc.batch,
        rc.lr,
        rc.weight_decay,
        cfg.seed,
        run / f"reward-{k_rw}.pt",
        "reward",
        show_progress=show_progress,
        latent_noise=rc.latent_noise,
        branch_dropout=rc.branch_dropout,
        average_from=rc.average_from,
    )
    metrics["reward.train_accuracy"] = rr.train_accuracy
    metrics["reward.heldout_accuracy"] = rr.test_accuracy
    metrics["reward.epochs"] = float(rc.epochs)
    log(f"reward: train acc {rr.train_accuracy:.4f}, held-out acc {rr.test_accuracy:.4f}")
    t = lap("reward", t)
    if cfg.sample_efficiency:
        steps = rc.sample_efficiency_steps
        for n in SAMPLE_EFFICIENCY_PAIRS:
            if n > len(demos.train_pairs):
                continue
            se = train_reward(
                traj_train,
                lat_train,
                demos.train_pairs[:n],
                test,
                1,
                rc.batch,
                rc.lr,
                rc.weight_decay,
                cfg.seed,
                run / f"reward_se_{n}-{k_rw}.pt",
                f"reward {n} pairs",
                min_steps=steps,
                show_progress=show_progress,
                latent_noise=rc.latent_noise,
                branch_dropout=rc.branch_dropout,
                average_from=rc.average_from,
            )
            metrics[f"reward.sample_efficiency.{n}"] = se.test_accuracy
            log(f"sample efficiency: {n} pairs -> held-out accuracy {se.test_accuracy:.4f}")
        t = lap("sample_efficiency", t)

    # return normalisation: per-step mean and return std of the learned reward over the training demos
    with torch.no_grad():
        tr = torch.as_tensor(traj_train.reshape(-1, dp.horizon + 1, 3), dtype=torch.float32)
        lat_rep = torch.as_tensor(np.repeat(lat_train, dp.trajectories, axis=0))
        rets = trajectory_returns(rr.net, tr, lat_rep).numpy().astype(np.float64)
    norm = ReturnNormalisation(
        offset_per_step=float(rets.mean() / (dp.horizon + 1)), scale=float(max(rets.std(), 1e-6))
    )

    # --- policies -----------------------------------------------------------------------------------------
    pc = cfg.policy
    learned = train_policy(
        learned_step_reward(rr.net, lat_ae, enorm),
        lat_ae,
        box_min,
        box_max,
        start,
        dp.horizon,
        pc,
        cfg.seed,
        run / f"policy_learned-{_key(cfg.autoencoder, cfg.reward, cfg.policy, _LATENT)}.pt",
        "PPO learned reward",
        attachments=ae_train.attachments,
        show_progress=show_progress,
        eef_norm=enorm,
    )
    metrics["policy.learned.final_gt_distance"] = learned.history[-1]["final_gt_distance"]
    metrics["policy.learned.iterations"] = float(pc.iterations)
    t = lap("policy", t)
    baselines: dict[str, ActorCritic] = {}
    if cfg.baselines:
        oracle = train_policy(
            gt_step_reward(ae_train.attachments),
            lat_ae,
            box_min,
            box_max,
            start,
            dp.horizon,
            pc,
            cfg.seed,
            run / f"policy_oracle-{_key(cfg.autoencoder, cfg.policy, _LATENT)}.pt",
            "PPO GT reward (oracle)",
            attachments=ae_train.attachments,
            show_progress=show_progress,
            eef_norm=enorm,
        )
        metrics["policy.oracle.final_gt_distance"] = oracle.history[-1]["final_gt_distance"]
        baselines["oracle"] = oracle.policy
        s_idx, j_idx = bc_pair_trajectories(demos.train_pairs)
        baselines["bc_pair"] = train_bc(
            demos.train.trajectories[s_idx, j_idx],
            lat_train[s_idx],
            box_min,
            box_max,
            cfg.bc,
            cfg.seed,
            "BC pair",
            show_progress,
            enorm,
        )
        s_idx, j_idx = bc_total_trajectories(demos.train.returns)
        baselines["bc_total"] = train_bc(
            demos.train.trajectories[s_idx, j_idx],
            lat_train[s_idx],
            box_min,
            box_max,
            cfg.bc,
            cfg.seed,
            "BC total",
            show_progress,
            enorm,
        )
        k, c = demos.expert.returns.shape
        baselines["bc_perfect"] = train_bc(
            demos.expert.trajectories.reshape(k * c, dp.horizon + 1, 3),
            np.repeat(lat_train, c, axis=0),
            box_min,
            box_max,
            cfg.bc,
            cfg.seed,
            "BC perfect",
            show_progress,
            enorm,
        )
        t = lap("baselines", t)

    # --- OOD calibration, export --------------------------------------------------------------------------
    v = aer.val_chamfer
    p95, p99 = float(np.percentile(v, 95)), float(np.percentile(v, 99))
    threshold = cfg.ood_margin * p99
    calib = OodCalibration(
        n_clouds=int(v.size), mean=float(v.mean()), std=float(v.std()), p95=p95, p99=p99, max=float(v.max())
    )
    spec = paper_stack_spec(
        data=dp.describe(),
        tool="models.training.pipeline" + (" (smoke)" if cfg.is_smoke else ""),
        ood_threshold=threshold,
        return_normalisation=norm,
        perception=pspec,
        seed=cfg.seed,
        metrics=metrics,
    )
    spec = spec.model_copy(update={"ood": OodSpec(threshold=threshold, calibration=calib)})
    # eef scaling folded into the first layers; the latent standardisation stays two graph ops in front of
    # them (models.networks.LatentStandardisation: folding it costs float32 precision)
    reward_m = fold_reward_eef(rr.net, enorm)
    latent_norm = LatentStandardisation(torch.as_tensor(lnorm.mean), torch.as_tensor(lnorm.std))
    # the parity check feeds the stack's own latents (held-out AE clouds), as the runtime will
    parity_latents = encode_clouds(aer.model, ae_val.points[:64])
    nets = StackNetworks(
        encoder=encoder,
        decoder=aer.model.decoder,
        reward=reward_m,
        policy=fold_policy_eef(learned.policy, enorm),
        parity_latents=parity_latents,
        latent_norm=latent_norm,
    )
    out = Path(out_dir)
    manifest = export_stack(nets, spec, out, overwrite=True)
    if baselines:
        write_baseline_policies(
            out,
            {
                name: StackNetworks(
                    encoder=encoder,
                    decoder=aer.model.decoder,
                    reward=reward_m,
                    policy=fold_policy_eef(pol, enorm),
                    parity_latents=parity_latents,
                    latent_norm=latent_norm,
                )
                for name, pol in baselines.items()
            },
            spec,
        )
    t = lap("export", t)
    timings["total_train"] = time.perf_counter() - t_start
    record = {
        "config": cfg.to_dict(),
        "data": dp.to_dict(),
        "perception_settings": pdict,
        "return_normalisation": norm.model_dump(),
        "latent_norm": lnorm.to_dict(),
        "eef_norm": enorm.to_dict(),
        "ood": {"margin": cfg.ood_margin, "threshold": threshold, "calibration": calib.model_dump()},
        "metrics": metrics,
        "timings_s": timings,
        "autoencoder_history": aer.history,
        "reward_history": rr.history,
        "policy_history": learned.history[:: max(1, len(learned.history) // 30)],
        "code_version": manifest.provenance.code_version,
        "created": manifest.provenance.created,
    }
    if evaluate:
        from models.training.evaluation import evaluate_stack

        ev = evaluate_stack(
            out,
            clouds_root,
            eval_scenes,
            workers=cfg.workers,
            show_progress=show_progress,
            baselines=bool(baselines),
            params=dp,
        )
        record["evaluation"] = ev
        t = lap("evaluation", t)
    timings["total"] = time.perf_counter() - t_start
    (out / TRAINING_RECORD).write_text(json.dumps(record, indent=2, default=float) + "\n", encoding="utf-8")
    log(f"stack written to {out} in {timings['total']:.0f} s")
    return TrainResult(out, manifest, metrics, timings)
