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
   buffers, equal to ``Box3.squash`` to float64 rounding; σ·ε is formed for all steps at once), stored as
   float32 straight into the step-major position buffer (the next call's input) and clipped
   to the box's float32 bounds rounded inward (a saturated sample such as y = −0.35 would otherwise round to
   the float32 −0.34999999, 6 nm outside the box; clipping changes nothing else). At t = 0
   every rollout sits at s, so the policy is evaluated once on s and broadcast (same values, 1/N the work).
4. The T steps of a block run in ONE onnxruntime call of the load-time unrolled rollout graph
   (:mod:`runtime.planner.rollout_graph`; ``fast.unrolled``), which performs exactly the operations above —
   the same float64 squash in the same order, checked at load against this per-step path
   (:func:`sample_block_stepwise`) on probe batches. A policy graph that cannot be unrolled, or a horizon,
   box or noise convention other than the ones the graph was built for, runs the per-step path: T calls with
   numpy between them.
5. With k = ``fast.workers`` > 1 (a stack loaded with k intra-op threads) the N rollouts are split into k
   contiguous blocks (:func:`row_blocks`) whose T-step loops run concurrently, each on its rows of the same
   ``eps`` and position arrays: rollouts never interact, so this is the same computation. A block's unrolled
   call releases the GIL for all its T steps, so the blocks really run in parallel.

Scoring (:func:`score_rollouts`): the start once (it is the same point in every rollout), then the N·T
sampled positions in chunks of :data:`REWARD_CHUNK_ROWS` (a batch the size of a core's L2 cache; with k
workers, k chunks of N·T/k rows, one per worker, which measured faster); each rollout's return is the sum
over its T + 1
positions (start included, 31 in the paper), summed in float64, then normalised as the manifest says
(``(R − offset·(T+1)) / scale``, monotone). :func:`choose_rollout`: the argmax, ties to the lowest index.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypeVar

import numpy as np
import numpy.typing as npt

from models.manifest import Box3, NoiseSpec, ReturnNormalisation

if TYPE_CHECKING:  # ort_fast_path imports this module (its load-time check runs the per-step path)
    from runtime.planner.ort_fast_path import OrtFastPath

__all__ = [
    "RAW_CLIP",
    "REWARD_CHUNK_ROWS",
    "inner_f32_bounds",
    "row_blocks",
    "run_here_and_there",
    "draw_noise",
    "sample_block_stepwise",
    "sample_rollouts",
    "RolloutScores",
    "score_rollouts",
    "choose_rollout",
]

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
T_ = TypeVar("T_")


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


def _squash_into(neg_raw: F64, lo: F64, width: F64, out: F32, lo32: F32, hi32: F32) -> None:
    """``out = lo + width · sigmoid(raw)`` in place from ``neg_raw = −raw``, shape (n, 3) float64 (clobbered),
    then float32 clipped to the inward-rounded box. Same values as ``Box3.squash`` to float64 rounding."""
    np.clip(neg_raw, -RAW_CLIP, RAW_CLIP, out=neg_raw)
    np.exp(neg_raw, out=neg_raw)
    neg_raw += 1.0
    np.divide(width, neg_raw, out=neg_raw)
    neg_raw += lo
    np.copyto(out, neg_raw, casting="same_kind")
    np.clip(out, lo32, hi32, out=out)


def sample_block_stepwise(
    fast: OrtFastPath,
    latent: F32,
    s: F32,
    box: Box3,
    noise: NoiseSpec,
    eps: F64,
    steps: F32,
) -> None:
    """The per-step T-step loop for one block of rollouts: T policy calls, the squash in numpy between them.

    Args:
        fast: the stack's policy session.
        latent: the scene's latent, shape (1, latent) float32.
        s: the start [m], shape (1, 3) float32.
        box: the action box [m].
        noise: the manifest's noise convention.
        eps: this block's standard normals, shape (T, n, 3) float64 (may be a view).
        steps: this block's positions [m], shape (T + 1, n, 3) float32 (may be a view), written in place;
            ``steps[0]`` must already hold the start.
    Raises:
        PlannerModelError: the policy failed or returned a non-finite value or a wrong shape.
    """
    t_steps, n, _ = eps.shape
    lo = np.asarray(box.min, dtype=np.float64)
    width = np.asarray(box.max, dtype=np.float64) - lo
    lo32, hi32 = inner_f32_bounds(box)
    neg_raw = np.empty((n, 3), dtype=np.float64)
    neg_noise = np.empty((t_steps, n, 3), dtype=np.float64)  # −σ·ε of steps t.. (redone if log_std changes)
    seen = b""  # the bytes of the log_std σ was last computed from
    for t in range(t_steps):
        # at t = 0 every rollout sits at s: one row, broadcast by the subtraction below
        mean, log_std = fast.policy(latent, s if t == 0 else steps[t])
        if log_std.tobytes() != seen:
            np.multiply(eps[t:], -noise.effective_std(log_std), out=neg_noise[t:])
            seen = log_std.tobytes()
        np.subtract(neg_noise[t], mean, out=neg_raw)  # −(mean + σ·ε), bit for bit
        _squash_into(neg_raw, lo, width, steps[t + 1], lo32, hi32)


def run_here_and_there(executor: Executor, f: Callable[[T_], None], items: Sequence[T_]) -> None:
    """``f`` on every item: the first on the calling thread, the others on ``executor`` meanwhile (one thread
    hand-off fewer than mapping them all); waits for all and re-raises the first exception."""
    futures = [executor.submit(f, x) for x in items[1:]]
    try:
        if items:
            f(items[0])
    finally:
        for fut in futures:
            fut.exception()  # wait for every block before the arrays they write are used or freed
    for fut in futures:
        fut.result()


def row_blocks(n: int, k: int) -> list[tuple[int, int]]:
    """``min(k, n)`` contiguous, near-equal blocks ``[a, b)`` covering rows 0..n−1 in order."""
    k = max(1, min(k, n))
    edges = [i * n // k for i in range(k + 1)]
    return list(zip(edges[:-1], edges[1:], strict=True))


def sample_rollouts(
    fast: OrtFastPath,
    latent: F32,
    start: npt.ArrayLike,
    box: Box3,
    noise: NoiseSpec,
    eps: F64,
    executor: Executor | None = None,
) -> F32:
    """Sample N open-loop rollouts of T steps from the policy.

    Args:
        fast: the stack's policy session (its unrolled rollout graph when it has one for T steps).
        latent: the scene's latent, shape (1, latent) float32.
        start: start position s [m], shape (3,), task frame (the manifest's ``start``).
        box: the action box (task frame) the actions are squashed into.
        noise: the manifest's noise convention.
        eps: standard normals from :func:`draw_noise`, shape (T, N, 3).
        executor: with ``fast.workers`` > 1, runs the ``fast.workers`` blocks of rollouts
            (:func:`row_blocks`) concurrently; None runs everything on the calling thread.
    Returns:
        positions, shape (T + 1, N, 3) float32 [m], task frame, STEP-major: step t's positions of a block are
        one contiguous array, written in place and handed as such to the next policy call; row 0 is the start.
    Raises:
        PlannerModelError: the policy failed or returned a non-finite value (from any block).
    """
    t_steps, n, _ = eps.shape
    steps = np.empty((t_steps + 1, n, 3), dtype=np.float32)
    s = np.asarray(start, dtype=np.float32).reshape(1, 3)
    steps[0] = s
    blocks = row_blocks(n, fast.workers if executor is not None else 1)
    unrolled = fast.unrolls(box, noise, t_steps)  # else (another box, noise or T than the graph's): step

    def run(block: tuple[int, int]) -> None:
        a, b = block
        if unrolled:
            steps[1:, a:b] = fast.rollouts(latent, s, np.ascontiguousarray(eps[:, a:b]))
        else:
            sample_block_stepwise(fast, latent, s, box, noise, eps[:, a:b], steps[:, a:b])

    if len(blocks) == 1 or executor is None:
        for block in blocks:
            run(block)
    else:
        run_here_and_there(executor, run, blocks)
    return steps


REWARD_CHUNK_ROWS = 1024
"""Positions per reward call: chunks this size keep a call's (rows × 128) float32 intermediates in a core's
L2 cache (measured ≈ 10 % faster than one 6001-row call; rows are independent, so the values are the same)."""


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
    fast: OrtFastPath,
    latent: F32,
    steps: F32,
    normalisation: ReturnNormalisation,
    executor: Executor | None = None,
) -> RolloutScores:
    """Score the positions ``steps`` (T + 1, N, 3) [m] (step-major, from :func:`sample_rollouts`): the start
    once, then the N·T sampled positions in chunks of :data:`REWARD_CHUNK_ROWS` rows (spread over
    ``executor`` when given)."""
    t1, n, _ = steps.shape
    flat = steps[1:].reshape(-1, 3)  # a contiguous view, step-major
    r = np.empty(1 + flat.shape[0], dtype=np.float32)
    r[:1] = fast.reward(latent, np.ascontiguousarray(steps[0, :1]))

    def run(i: int, rows: int) -> None:
        chunk = flat[i : i + rows]
        r[1 + i : 1 + i + chunk.shape[0]] = fast.reward(latent, chunk)

    if executor is None or fast.workers == 1:
        for i in range(0, flat.shape[0], REWARD_CHUNK_ROWS):
            run(i, REWARD_CHUNK_ROWS)
    else:  # one chunk per worker (measured: 2.8 vs 3.0 ms for 2 × 3000 rows vs 6 × 1024 on this machine)
        rows = max(REWARD_CHUNK_ROWS, -(-flat.shape[0] // fast.workers))
        run_here_and_there(executor, lambda i: run(i, rows), list(range(0, flat.shape[0], rows)))
    step = np.empty((n, t1), dtype=np.float32)
    step[:, 0] = r[0]
    step[:, 1:] = r[1:].reshape(t1 - 1, n).T
    raw = step.sum(axis=1, dtype=np.float64)
    return RolloutScores(step_rewards=step, raw_returns=raw, returns=normalisation.apply(raw, t1))


def choose_rollout(returns: F64) -> int:
    """Index of the highest return, shape (N,) → int; ties go to the lowest index."""
    return int(np.argmax(returns))
