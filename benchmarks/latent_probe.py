"""How well a stack's encoder latent locates the attachment: the ceiling any reward on that latent can reach.

The learned reward R(latent, eef) can only peak where the latent says the attachment is. This script fits
probes from the stack's latent (its verified ``encoder.onnx``, through onnxruntime, as the runtime runs it) to the true
attachment (x, y) [m] on the autoencoder's training clouds, and scores them on the held-out evaluation scenes
that ``cautery models eval`` plans on (scene seeds ``EVAL_SEED_BASE + i``, the full virtual D405 path):

  * a ridge probe (linear) on the standardised latent, for several ridge strengths;
  * a random-Fourier-feature ridge probe (an RBF kernel approximation: a nonlinear probe in numpy alone).

It prints, per probe, the median error and the fraction of scenes within 5 mm — the planner's success
tolerance (``models.training.evaluation.SUCCESS_TOLERANCE``) — and, with ``--noise``, the same for clouds
rendered at other depth-noise levels (is the sensor noise the limit?). A planning success rate above the best
probe's "within 5 mm" would need a reward that reads more from the latent than these probes do.

Run: .venv/bin/python benchmarks/latent_probe.py [--stack DIR] [--fit-clouds 10000] [--scenes 100]
     [--noise 0 0.00025]
Clouds come from (and are cached in) ``--workdir`` (default data/training); a fresh machine renders them.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import numpy.typing as npt

from models.errors import ModelError
from models.stack import DEFAULT_STACK_DIR, ModelStack, load_stack
from models.training.cloud_dataset import CloudSource, scene_clouds
from models.training.config import AE_SEED_BASE, DataParams
from models.training.evaluation import SUCCESS_TOLERANCE, eval_clouds

F64 = npt.NDArray[np.float64]


def encode(stack: ModelStack, points: npt.NDArray[np.float32], batch: int = 200) -> F64:
    """Latents, shape (N, latent), of clouds (N, 256, 3) [m] through the verified stack's encoder."""
    out = [stack.encode(points[i : i + batch]) for i in range(0, len(points), batch)]
    return np.concatenate(out).astype(np.float64)


def ridge_fit(x: F64, y: F64, alpha: float) -> tuple[F64, F64, F64]:
    """Ridge regression y ≈ (x − x̄) W + ȳ: returns (W (d, k), x̄ (d,), ȳ (k,)); x (N, d), y (N, k)."""
    xm, ym = x.mean(0), y.mean(0)
    a = x - xm
    w = np.linalg.solve(a.T @ a + alpha * np.eye(a.shape[1]), a.T @ (y - ym))
    return w, xm, ym


def fourier_features(x: F64, n: int, gamma: float, seed: int = 0) -> tuple[F64, F64]:
    """Random Fourier features of an RBF kernel exp(−γ‖·‖²) on x (N, d): the map (Ω (d, n), b (n,))."""
    rng = np.random.default_rng(seed)
    return rng.normal(0.0, np.sqrt(2.0 * gamma), (x.shape[1], n)), rng.uniform(0.0, 2 * np.pi, n)


def errors_mm(pred: F64, truth: F64) -> F64:
    """Per-scene (x, y) error [mm] of predictions (N, 2) [m] against the truth (N, 2) [m]."""
    out: F64 = np.linalg.norm(pred - truth, axis=1) * 1e3
    return out


def line(name: str, e: F64) -> str:
    tol = SUCCESS_TOLERANCE * 1e3
    return (
        f"  {name:34s} median {np.median(e):5.2f} mm   p90 {np.percentile(e, 90):5.2f} mm   "
        f"within {tol:.0f} mm {np.mean(e < tol):.2f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stack", type=Path, default=DEFAULT_STACK_DIR, help="stack folder (default: shipped)")
    ap.add_argument("--workdir", type=Path, default=Path("data/training"), help="cloud cache")
    ap.add_argument("--fit-clouds", type=int, default=DataParams().ae_clouds, help="AE clouds to fit on")
    ap.add_argument("--scenes", type=int, default=100, help="held-out evaluation scenes")
    ap.add_argument("--noise", type=float, nargs="*", default=[], help="extra depth-noise levels σ [m]")
    ap.add_argument("--features", type=int, default=2000, help="random Fourier features of the RBF probe")
    args = ap.parse_args()
    if args.fit_clouds < 20 or args.scenes < 1:
        sys.exit("--fit-clouds must be >= 20 and --scenes >= 1")
    dp = DataParams()
    root = args.workdir / "clouds"
    t0 = time.perf_counter()
    try:
        fit = scene_clouds(
            range(AE_SEED_BASE, AE_SEED_BASE + args.fit_clouds), root, "ae", dp.noise_std, 2, False,
            CloudSource.RENDERER,
        )
        held = {dp.noise_std: eval_clouds(args.scenes, root, dp.noise_std, 2, False)}
        for s in args.noise:
            held[s] = eval_clouds(args.scenes, root, s, 2, False)
        stack = load_stack(args.stack)
        z_fit = encode(stack, fit.points)
        z_held = {s: encode(stack, c.points) for s, c in held.items()}
    except ModelError as e:
        sys.exit(f"latent probe: {e}")
    mu, sd = z_fit.mean(0), z_fit.std(0) + 1e-6
    x_fit = (z_fit - mu) / sd
    y_fit = fit.attachments[:, :2]
    print(f"latent probe of {args.stack} ({time.perf_counter() - t0:.0f} s to load and encode)")
    print(
        f"fit: {len(fit.points)} autoencoder clouds (noise {dp.noise_std} m); held out: {args.scenes} evaluation "
        f"scenes; error = |predicted − true attachment| in (x, y)"
    )
    # the RBF probe's scale: γ = 1 / d on the standardised latent (unit variance per dimension)
    omega, phase = fourier_features(x_fit, args.features, gamma=1.0 / x_fit.shape[1])
    phi_fit = np.cos(x_fit @ omega + phase)
    probes = {}
    for alpha in (3.0, 30.0, 300.0):
        probes[f"ridge (linear), α = {alpha:g}"] = ("lin", ridge_fit(x_fit, y_fit, alpha))
    for alpha in (0.1, 1.0):
        probes[f"RBF features ({args.features}), α = {alpha:g}"] = ("rbf", ridge_fit(phi_fit, y_fit, alpha))
    for s, c in held.items():
        x = (z_held[s] - mu) / sd
        print(f"held-out scenes at depth noise σ = {s} m:")
        for name, (kind, (w, xm, ym)) in probes.items():
            feats = x if kind == "lin" else np.cos(x @ omega + phase)
            print(line(name, errors_mm((feats - xm) @ w + ym, c.attachments[:, :2])))
    print("(a planning success above the best 'within 5 mm' needs a reward that reads more from the latent)")


if __name__ == "__main__":
    main()
