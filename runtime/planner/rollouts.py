"""Open-loop rollouts from the stochastic policy, their learned returns, the argmax (paper §V, FACTS §1–2).

Sampling (:func:`sample_rollouts`), for N rollouts of T steps from the manifest's start point s:

1. Noise: ``eps = numpy.random.Generator(PCG64(seed)).standard_normal((T, N, 3))`` (float64), drawn ONCE,
   up front, in C order — step-major, then rollout, then axis — so a seed reproduces a plan bit for bit
   (given the same stack, thread count and machine: onnxruntime is deterministic for a fixed thread count).
2. Position 0 of every rollout is s (float32).
3. Step t = 0..T−1: ONE batched policy call for all N rollouts at their positions p_t (the latent (1, latent)
   is broadcast inside the graph, which also computes the latent's share of the first layer once per call);
   ``raw = mean + σ · eps[t]`` with σ = ``manifest.noise.effective_std(log_std)`` — exp(log_std), or
   exp(log_std)² for the authors' ``std_squared`` quirk; ``p_{t+1} = min + (max − min)·sigmoid(raw)``
   (``manifest.action_box.squash``, the paper's absolute-position action, computed in place on preallocated
   buffers, equal to ``Box3.squash`` to float64 rounding), stored as float32 and clipped
   to the box's float32 bounds rounded inward (a saturated sample such as y = −0.35 would otherwise round to
   the float32 −0.34999999, 6 nm outside the box; clipping changes nothing else). At t = 0
   every rollout sits at s, so the policy is evaluated once on s and broadcast (same values, 1/N the work).

Scoring (:func:`score_rollouts`): ONE reward call over every scored position — the start once (it is the
same point in every rollout) and the N·T sampled positions; each rollout's return is the sum over its T + 1
positions (start included, 31 in the paper), summed in float64, then normalised as the manifest says
(``(R − offset·(T+1)) / scale``, monotone). :func:`choose_rollout`: the argmax, ties to the lowest index.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from models.manifest import Box3, NoiseSpec, ReturnNormalisation
from runtime.planner.ort_fast_path import OrtFastPath

__all__ = [
    "RAW_CLIP",
    "inner_f32_bounds",
    "draw_noise",
    "sample_rollouts",
    "RolloutScores",
    "score_rollouts",
    "choose_rollout",
]

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]


def inner_f32_bounds(box: Box3) -> tuple[F32, F32]:
    """The box's bounds as float32 rounded inward, shapes (3,), (3,): float32 values within them lie in the
    float64 box."""
    lo64, hi64 = np.asarray(box.min, dtype=np.float64), np.asarray(box.max, dtype=np.float64)
    lo, hi = lo64.astype(np.float32), hi64.astype(np.float32)
    lo = np.where(lo.astype(np.float64) < lo64, np.nextafter(lo, np.float32(np.inf)), lo)
    hi = np.where(hi.astype(np.float64) > hi64, np.nextafter(hi, np.float32(-np.inf)), hi)
    return lo.astype(np.float32), hi.astype(np.float32)


def draw_noise(seed: int, n: int, t: int) -> F64:
    """The plan's standard normals, shape (T, N, 3) float64, from ``Generator(PCG64(seed))`` in C order."""
    rng = np.random.Generator(np.random.PCG64(seed))
    return rng.standard_normal((t, n, 3))


RAW_CLIP = 80.0
"""|raw| beyond which the sigmoid is saturated in float64 (sigmoid(80) == 1.0; lo + w·sigmoid(−80) == lo for
the paper box): raw actions are clipped there before ``exp`` so a huge (finite) mean cannot overflow."""


def _squash_into(raw: F64, lo: F64, width: F64, out: F32, lo32: F32, hi32: F32) -> None:
    """``out = lo + width · sigmoid(raw)`` in place (raw (n, 3) float64 is clobbered), then float32 clipped
    to the inward-rounded box. Same values as ``Box3.squash`` to float64 rounding, in 8 buffer operations."""
    np.clip(raw, -RAW_CLIP, RAW_CLIP, out=raw)
    np.negative(raw, out=raw)
    np.exp(raw, out=raw)
    raw += 1.0
    np.divide(width, raw, out=raw)
    raw += lo
    np.copyto(out, raw, casting="same_kind")
    np.clip(out, lo32, hi32, out=out)


def sample_rollouts(
    fast: OrtFastPath,
    latent: F32,
    start: npt.ArrayLike,
    box: Box3,
    noise: NoiseSpec,
    eps: F64,
) -> F32:
    """Sample N open-loop rollouts of T steps from the policy.

    Args:
        fast: the stack's policy session.
        latent: the scene's latent, shape (1, latent) float32.
        start: start position s [m], shape (3,), task frame (the manifest's ``start``).
        box: the action box (task frame) the actions are squashed into.
        noise: the manifest's noise convention.
        eps: standard normals from :func:`draw_noise`, shape (T, N, 3).
    Returns:
        positions, shape (N, T + 1, 3) float32 [m], task frame; position 0 is the start.
    """
    t_steps, n, _ = eps.shape
    positions = np.empty((n, t_steps + 1, 3), dtype=np.float32)
    s = np.asarray(start, dtype=np.float32).reshape(1, 3)
    positions[:, 0, :] = s
    lo = np.asarray(box.min, dtype=np.float64)
    width = np.asarray(box.max, dtype=np.float64) - lo
    lo32, hi32 = inner_f32_bounds(box)
    cur = np.empty((n, 3), dtype=np.float32)  # the next call's input, rewritten in place each step
    raw = np.empty((n, 3), dtype=np.float64)
    std = np.ones(3)
    seen: F32 | None = None
    for t in range(t_steps):
        # at t = 0 every rollout sits at s: one row, broadcast by the addition below
        mean, log_std = fast.policy(latent, s if t == 0 else cur)
        if seen is None or not np.array_equal(log_std, seen):
            std, seen = noise.effective_std(log_std), log_std.copy()
        np.multiply(eps[t], std, out=raw)
        raw += mean
        _squash_into(raw, lo, width, cur, lo32, hi32)
        positions[:, t + 1, :] = cur
    return positions


@dataclass(frozen=True, eq=False)
class RolloutScores:
    """Learned rewards and returns of N rollouts.

    Attributes:
        step_rewards: per-position learned reward, shape (N, T + 1) float32 (column 0: the start).
        raw_returns: Σ over the T + 1 positions, shape (N,) float64.
        returns: ``raw_returns`` normalised as the manifest says, shape (N,) float64.
    """

    step_rewards: F32
    raw_returns: F64
    returns: F64


def score_rollouts(
    fast: OrtFastPath, latent: F32, positions: F32, normalisation: ReturnNormalisation
) -> RolloutScores:
    """Score every position of ``positions`` (N, T + 1, 3) [m] with ONE reward call (start scored once)."""
    n, t1, _ = positions.shape
    eef = np.empty((1 + n * (t1 - 1), 3), dtype=np.float32)
    eef[0] = positions[0, 0]
    eef[1:] = positions[:, 1:, :].reshape(-1, 3)
    r = fast.reward(latent, eef)
    step = np.empty((n, t1), dtype=np.float32)
    step[:, 0] = r[0]
    step[:, 1:] = r[1:].reshape(n, t1 - 1)
    raw = step.sum(axis=1, dtype=np.float64)
    return RolloutScores(step_rewards=step, raw_returns=raw, returns=normalisation.apply(raw, t1))


def choose_rollout(returns: F64) -> int:
    """Index of the highest return, shape (N,) → int; ties go to the lowest index."""
    return int(np.argmax(returns))
