"""Autoencoder training: Chamfer + λ·EMD, λ by the paper's one-fifth rule, seeded, resumable per epoch.

Loss per batch: ``CD(x, x̂) + λ · EMD(x, x̂)`` (both m², :mod:`models.training.losses`). The EMD is EXACT (the
optimal one-to-one matching by the Hungarian algorithm) on the first ``emd_subset`` clouds of each shuffled
batch — an unbiased estimate of the batch mean EMD. λ by the one-fifth rule (FACTS §1): measured once on
the freshly initialised network over the first batch, λ = ``one_fifth`` · CD₀ / EMD₀, so that λ·EMD₀ = CD₀/5.
Adam (lr, halved every ``halve_every`` epochs). The decoder's output bias starts at the clouds' mean point
(:func:`_centre_decoder`), before λ is measured. The state (networks, optimiser, epoch, λ, RNG) is saved after
every epoch to ``checkpoint``; a re-run continues from there. With ``input_norm`` (the crop box) the encoder
trains on scaled clouds (:mod:`models.training.cloud_norm`; fold it with ``folded_encoder`` before export).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt
import torch

from models.networks import PointCloudAutoEncoder
from models.training.box_norm import BoxNorm
from models.training.checkpoint import load_checkpoint, save_checkpoint
from models.training.cloud_norm import NormalisedInputAutoEncoder
from models.training.config import AutoencoderConfig
from models.training.losses import assignment_emd, chamfer_loss
from models.training.progress import log, progress

__all__ = ["AutoencoderResult", "train_autoencoder", "encode_clouds", "reconstruction_errors"]


@dataclass(frozen=True, eq=False)
class AutoencoderResult:
    """The trained autoencoder, λ, and held-out figures (Chamfer [m²] per validation cloud)."""

    model: PointCloudAutoEncoder
    lam: float
    val_chamfer: npt.NDArray[np.float64]
    history: list[dict[str, float]]


def encode_clouds(
    model: PointCloudAutoEncoder, points: npt.ArrayLike, batch: int = 500
) -> npt.NDArray[np.float32]:
    """Latents (N, latent) float32 of clouds (N, P, 3) [m] (eval mode, no grad)."""
    model.eval()
    x = torch.as_tensor(np.asarray(points, np.float32))
    out = []
    with torch.no_grad():
        for i in range(0, x.shape[0], batch):
            out.append(model.encoder(x[i : i + batch]))
    return torch.cat(out).numpy().astype(np.float32)


def reconstruction_errors(
    model: PointCloudAutoEncoder, points: npt.ArrayLike, batch: int = 500
) -> npt.NDArray[np.float64]:
    """Chamfer distance [m²] of each cloud (N, P, 3) to its reconstruction → (N,) (eval mode)."""
    model.eval()
    x = torch.as_tensor(np.asarray(points, np.float32))
    out = []
    with torch.no_grad():
        for i in range(0, x.shape[0], batch):
            xb = x[i : i + batch]
            out.append(chamfer_loss(xb, model(xb), reduce=False))
    return torch.cat(out).numpy().astype(np.float64)


def _centre_decoder(model: PointCloudAutoEncoder, x: torch.Tensor) -> None:
    """Data-dependent init: the decoder's output bias = the training clouds' mean point (per axis).

    The task-frame clouds sit ≈ 0.45 m from the origin while a fresh decoder outputs ≈ 0: without this the
    first epochs only learn that offset (initial Chamfer ≈ 0.5 m² instead of ≈ 1e-2 m²).
    """
    mean = x.reshape(-1, 3).mean(0)  # (3,)
    n = model.decoder.n_points
    with torch.no_grad():
        model.decoder.fc3.bias.copy_(mean.repeat_interleave(n))  # channel-major (3, N) layout


def train_autoencoder(
    train_points: npt.ArrayLike,
    val_points: npt.ArrayLike,
    cfg: AutoencoderConfig,
    seed: int,
    checkpoint: str | Path | None,
    show_progress: bool = True,
    input_norm: BoxNorm | None = None,
) -> AutoencoderResult:
    """Train (or resume) the autoencoder on clouds (N, P, 3) [m]; validation clouds (V, P, 3).

    ``input_norm``: the encoder sees ``(x − centre) / half`` (:class:`NormalisedInputAutoEncoder`); None is the
    paper's encoder on metres."""
    x = torch.as_tensor(np.asarray(train_points, np.float32))
    xv = np.asarray(val_points, np.float32)
    n, p = x.shape[0], x.shape[1]
    ckpt_path = None if checkpoint is None else Path(checkpoint)
    torch.manual_seed(seed)
    model = (
        PointCloudAutoEncoder(n_points=p, latent=256)
        if input_norm is None
        else NormalisedInputAutoEncoder(p, 256, input_norm)
    )
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    sched = torch.optim.lr_scheduler.StepLR(opt, step_size=cfg.halve_every, gamma=0.5)
    gen = torch.Generator().manual_seed(seed)
    start, lam, history = 0, None, []
    state = load_checkpoint(ckpt_path) if ckpt_path is not None else None
    if state is not None:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        gen.set_state(state["generator"])
        start, lam, history = int(state["epoch"]), float(state["lam"]), list(state["history"])
        log(f"autoencoder: resuming at epoch {start}/{cfg.epochs} from {ckpt_path}")
    batch = min(cfg.batch, n)
    if state is None:
        _centre_decoder(model, x)
    if lam is None:
        model.train()
        with torch.no_grad():
            xb = x[torch.randperm(n, generator=gen)[:batch]]
            rec = model(xb)
            cd0 = float(chamfer_loss(xb, rec))
            emd0 = float(assignment_emd(xb, rec, cfg.emd_subset))
        lam = cfg.one_fifth * cd0 / max(emd0, 1e-30)
        log(f"autoencoder: one-fifth rule at init: CD0 {cd0:.4g} m², EMD0 {emd0:.4g} m² -> lambda {lam:.4g}")
    steps = (n + batch - 1) // batch
    with progress("autoencoder", (cfg.epochs - start) * steps, show_progress) as advance:
        for epoch in range(start, cfg.epochs):
            model.train()
            perm = torch.randperm(n, generator=gen)
            sums = np.zeros(3)
            for s in range(steps):
                xb = x[perm[s * batch : (s + 1) * batch]]
                rec = model(xb)
                cd = chamfer_loss(xb, rec)
                emd = assignment_emd(xb, rec, cfg.emd_subset)
                loss = cd + lam * emd
                opt.zero_grad()
                loss.backward()  # type: ignore[no-untyped-call]
                opt.step()
                sums += [loss.item(), cd.item(), emd.item()]
                advance(1, epoch=epoch + 1, cd=cd.item(), emd=emd.item())
            sched.step()
            val = reconstruction_errors(model, xv)
            rec_ = {
                "epoch": float(epoch + 1),
                "loss": sums[0] / steps,
                "chamfer": sums[1] / steps,
                "emd": sums[2] / steps,
                "val_chamfer": float(val.mean()),
            }
            history.append(rec_)
            log(
                f"autoencoder epoch {epoch + 1}/{cfg.epochs}: loss {rec_['loss']:.4g} "
                f"CD {rec_['chamfer']:.4g} EMD {rec_['emd']:.4g} val CD {rec_['val_chamfer']:.4g} m²"
            )
            if ckpt_path is None:
                continue
            save_checkpoint(
                ckpt_path,
                {
                    "model": model.state_dict(),
                    "optimizer": opt.state_dict(),
                    "scheduler": sched.state_dict(),
                    "generator": gen.get_state(),
                    "epoch": epoch + 1,
                    "lam": lam,
                    "history": history,
                },
            )
    model.eval()
    return AutoencoderResult(model, float(lam), reconstruction_errors(model, xv), history)
