"""Low-overhead calls of the stack's policy and reward sessions for the planner's inner loop.

:class:`models.stack.ModelStack` checks shapes, dtypes and finiteness of every input and output, which costs
≈ 15 µs per call on this machine (measured: ``ModelStack.policy`` 318 µs vs the bare ``session.run`` 303 µs
for 200 rows); the planner makes T + 1 such calls per plan on arrays it built itself. This path calls the
same verified onnxruntime sessions with ``InferenceSession.run`` directly and keeps only the checks that
guard safety: output shapes and finiteness (an ``inf`` action mean would otherwise be squashed silently onto
the box's edge). IOBinding and ``run_with_ort_values`` were measured and are SLOWER here for these small
CPU tensors (≈ 41 µs vs 13 µs per call for one row), so plain ``run`` is used.

Load-time graph rewrite: the policy's ``Selu`` (or ``Elu``) nodes are slow in onnxruntime's CPU kernels, so
the file's bytes are read again, their sha256 checked against the manifest (a file replaced on disk since
``load_stack`` is refused), rewritten by :func:`~runtime.planner.activation_rewrite.rewrite_exp_activations`
into vectorised elementwise nodes and opened in a new in-memory session with the verified session's own
options; :func:`~runtime.planner.checked_session.checked_session` compares it with the verified session on
seeded probe batches (in and far outside the action box, and a NaN latent) and refuses the stack on any
deviation above 1e-5. A graph with nothing to rewrite (e.g. the reward's ``LeakyRelu``, which onnxruntime
fuses into its GEMMs) keeps the verified session itself. The probes are fixed, so the session a stack gets
is the same on every load: plans stay bit-for-bit reproducible for a given seed, stack, thread count and
machine.

Threads: for a stack loaded with k > 1 intra-op threads the planner's sessions get ONE intra-op thread each
and :attr:`OrtFastPath.workers` = k: the planner splits the rollouts into k contiguous blocks run
concurrently (a session run releases the GIL), and the reward chunks likewise. onnxruntime's own pool would
synchronise its threads on each of the ≈ 15 small kernels of each of the T steps, which measured slower
than one thread on this machine (26 vs 19 ms per plan). Rows are independent in these graphs, so the split
does not change the values (checked on this machine; the guarantee stays "for a fixed thread count").

Unrolled rollouts: the (rewritten) policy is also unrolled over the plan's T steps into one graph
(:mod:`runtime.planner.rollout_graph`), so a block of rollouts is ONE ``run`` (:meth:`OrtFastPath.rollouts`)
and two blocks run in parallel without the GIL between steps (measured: the rollout stage 8.9 → 7.1 ms p50 on
2 threads, unchanged on 1). It is handed out only after it reproduced the per-step path on probe batches (any
deviation above the parity tolerance refuses the stack); a policy graph it cannot unroll keeps the per-step
path (:attr:`OrtFastPath.unroll_skipped` says why).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt
import onnxruntime as ort

from models.errors import ModelError
from models.manifest import Box3, Manifest, NoiseSpec, StackRole
from models.stack import ModelStack
from runtime.planner.activation_rewrite import rewrite_exp_activations
from runtime.planner.checked_session import PARITY_TOLERANCE, checked_session, parity_deviation
from runtime.planner.errors import PlannerModelError, RewriteParityError
from runtime.planner.rollout_graph import ROLLOUT_OUTPUTS, build_rollout_graph
from runtime.planner.rollouts import RAW_CLIP, inner_f32_bounds, sample_block_stepwise

__all__ = ["PROBE_ROWS", "probe_batches", "check_rollout_outputs", "OrtFastPath"]

PROBE_ROWS = 257
"""Rows of each probe batch of the parity check (odd, so no kernel sees only its aligned fast path)."""

F32 = npt.NDArray[np.float32]


def _sessions(stack: ModelStack) -> Mapping[StackRole, Any]:
    sessions = stack.sessions
    if not all(r in sessions for r in StackRole):
        raise PlannerModelError("load", "the ModelStack does not hold a session for every role")
    return sessions


def probe_batches(manifest: Manifest) -> list[dict[str, npt.NDArray[np.float32]]]:
    """The fixed probe batches ``{"latent": (1, latent), "eef": (PROBE_ROWS, 3)}`` float32 of the parity
    check:
    (0) latent N(0, 1), positions uniform over the action box widened by half its size on each side, the
    start first; (1) latent |N(0, 3)| (encoder latents are ≥ 0), positions N(0, 1) [m], far outside the box;
    (2) batch 0 with one NaN in the latent (a NaN must propagate as in the verified graph)."""
    rng = np.random.Generator(np.random.PCG64(20240611))
    lo, hi = np.asarray(manifest.action_box.min), np.asarray(manifest.action_box.max)
    w = hi - lo
    eef0 = rng.uniform(lo - w / 2, hi + w / 2, (PROBE_ROWS, 3))
    eef0[0] = manifest.start
    lat0 = rng.standard_normal((1, manifest.latent))
    lat1 = np.abs(3.0 * rng.standard_normal((1, manifest.latent)))
    eef1 = rng.standard_normal((PROBE_ROWS, 3))
    lat2 = lat0.copy()
    lat2[0, manifest.latent // 2] = np.nan
    f = np.float32
    return [
        {"latent": lat0.astype(f), "eef": eef0.astype(f)},
        {"latent": lat1.astype(f), "eef": eef1.astype(f)},
        {"latent": lat2.astype(f), "eef": eef0.astype(f)},
    ]


def _workers(verified: Any) -> int:
    """Worker threads for a stack whose verified session has this intra-op setting (0 = all cores)."""
    n = int(verified.get_session_options().intra_op_num_threads)
    return n if n >= 1 else max(1, os.cpu_count() or 1)


def _fast_session(
    stack: ModelStack, role: StackRole, verified: Any, workers: int
) -> tuple[Any, Mapping[str, int], bytes]:
    """The verified session of ``role`` with its exp-activations rewritten and, for ``workers`` > 1, one
    intra-op thread (checked against the verified session); the verified session itself if neither applies.
    Also the replaced op counts and the model bytes the session runs."""
    spec = stack.manifest.files.get(role)
    try:
        data = stack.model_bytes(role)  # the very bytes load_stack hashed and loaded: no second read
    except ModelError as e:
        raise PlannerModelError("load", f"{spec.file}: {e}") from e
    rewrite = rewrite_exp_activations(data)
    if not rewrite.changed and workers == 1:
        return verified, rewrite.replaced, data
    options = verified.get_session_options()
    options.intra_op_num_threads = 1
    session = checked_session(verified, rewrite.model, spec.file, probe_batches(stack.manifest), options)
    return session, rewrite.replaced, rewrite.model


def _expected_shapes(t: int, n: int) -> npt.NDArray[np.int64]:
    """The unrolled graph's ``shapes`` output of a correct policy, (5T,): per step [rank 2, rows, 3, rank 1,
    3] — mean (1, 3) at step 0 and (n, 3) after, log_std (3,)."""
    out = np.tile(np.asarray([2, n, 3, 1, 3], dtype=np.int64), t)
    out[1] = 1
    return out


def _parse_shapes(shapes: npt.NDArray[np.int64]) -> list[tuple[tuple[int, ...], tuple[int, ...]]]:
    """The ``shapes`` output as ``[(mean shape, log_std shape)]`` per step (each rank precedes its dims)."""
    vals, out, i = [int(v) for v in shapes.reshape(-1)], [], 0
    while i < len(vals):
        pair = []
        for _ in range(2):
            r = vals[i] if i < len(vals) else 0
            pair.append(tuple(vals[i + 1 : i + 1 + r]))
            i += 1 + r
        out.append((pair[0], pair[1]))
    return out


def check_rollout_outputs(
    file: str,
    t: int,
    n: int,
    positions: npt.NDArray[Any],
    finite: npt.NDArray[Any],
    shapes: npt.NDArray[Any],
) -> None:
    """The per-step path's checks on the unrolled graph's outputs for T = ``t`` steps of ``n`` rows: every
    step's mean is (1, 3) at step 0 and (n, 3) after and its log_std (3,); every value finite; positions
    (t, n, 3).

    Raises:
        PlannerModelError: names the first bad step and what it returned (``file``: the policy file).
    """
    expected = _expected_shapes(t, n)
    if not np.array_equal(shapes, expected):
        got = _parse_shapes(shapes)
        want = [((1 if k == 0 else n, 3), (3,)) for k in range(t)]
        bad = next((k for k, (g, w) in enumerate(zip(got, want, strict=False)) if g != w), min(len(got), t - 1))
        g = got[bad] if bad < len(got) else ("missing", "missing")
        raise PlannerModelError(
            "rollouts",
            f"{file} returned mean {g[0]}, log_std {g[1]} at step {bad}; expected {want[bad][0]}, (3,)",
        )
    if not np.isfinite(finite).all():
        bad = int(np.flatnonzero(~np.isfinite(finite))[0])
        raise PlannerModelError("rollouts", f"{file} returned a non-finite mean or log_std at step {bad}")
    if positions.shape != (t, n, 3):
        raise PlannerModelError(
            "rollouts", f"the unrolled graph returned positions {positions.shape}; expected ({t}, {n}, 3)"
        )


class OrtFastPath:
    """Policy and reward calls on a loaded stack with per-call overhead cut to the bare session run.

    Inputs must already be C-contiguous float32 of the contract's shapes (the planner builds them so).

    Raises:
        PlannerModelError: a file changed on disk since the stack was loaded, or onnxruntime refused a
            rewritten graph.
        RewriteParityError: a rewritten graph does not reproduce the verified one (fail closed: no planner).
    """

    def __init__(self, stack: ModelStack, horizon: int | None = None, unroll: bool = True) -> None:
        sessions = _sessions(stack)
        m = stack.manifest
        self._horizon = m.horizon if horizon is None else horizon
        if isinstance(self._horizon, bool) or not isinstance(self._horizon, int) or self._horizon < 1:
            raise PlannerModelError("load", f"horizon {self._horizon!r}; expected an int ≥ 1")
        self._workers = _workers(sessions[StackRole.POLICY])
        w = self._workers
        self._policy, policy_rw, policy_bytes = _fast_session(stack, StackRole.POLICY, sessions[StackRole.POLICY], w)
        self._reward, reward_rw, _ = _fast_session(stack, StackRole.REWARD, sessions[StackRole.REWARD], w)
        self._rewrites: Mapping[str, Mapping[str, int]] = MappingProxyType(
            {StackRole.POLICY.value: policy_rw, StackRole.REWARD.value: reward_rw}
        )
        self._policy_file = m.files.policy.file
        self._reward_file = m.files.reward.file
        self._latent = m.latent
        self._rollouts: Any = None
        self._box, self._noise = m.action_box, m.noise
        if not unroll:
            self._unroll_skipped = "unrolling not asked for"
            return
        graph = build_rollout_graph(
            policy_bytes, self._horizon, m.action_box, m.noise, RAW_CLIP, inner_f32_bounds(m.action_box)
        )
        self._unroll_skipped = graph.skipped
        if graph.model is not None:
            self._rollouts = self._checked_rollouts(stack, graph.model)  # None: not checkable, steps instead

    def _checked_rollouts(self, stack: ModelStack, model: bytes) -> Any:
        """The unrolled rollout session, handed out only if it reproduces the per-step path on probe batches:
        the probe latents of :func:`probe_batches` with standard normals (and, for the first, normals × 30,
        which saturate the squash), starting from the manifest's start; the NaN-latent probe must be refused
        by both paths. None (and :attr:`unroll_skipped` set) when the per-step path itself refuses an in-range
        probe: the graph cannot be checked, so the planner steps (and refuses the same way).

        Raises:
            PlannerModelError: onnxruntime refused the graph or a probe failed to run.
            RewriteParityError: the positions deviate beyond the parity tolerance, or one path refuses a probe
                the other accepts.
        """
        m = stack.manifest
        file = f"{self._policy_file} (unrolled over {self._horizon} steps)"
        try:
            session = ort.InferenceSession(
                model, sess_options=self._policy.get_session_options(), providers=self._policy.get_providers()
            )
        except Exception as e:  # onnxruntime raises its own pybind exception types
            raise PlannerModelError(
                "load", f"{file}: onnxruntime refused the unrolled graph: {type(e).__name__}: {e}"
            ) from e
        rng = np.random.Generator(np.random.PCG64(20240612))
        s = np.asarray(m.start, dtype=np.float32).reshape(1, 3)
        probes = probe_batches(m)
        cases = [(0, 1.0), (0, 30.0), (1, 1.0), (2, 1.0)]
        for k, (i, scale) in enumerate(cases):
            latent = probes[i]["latent"]
            eps = scale * rng.standard_normal((self._horizon, PROBE_ROWS, 3))
            steps = np.empty((self._horizon + 1, PROBE_ROWS, 3), dtype=np.float32)
            steps[0] = s
            ref: F32 | None = steps
            try:
                sample_block_stepwise(self, latent, s, m.action_box, m.noise, eps, steps)
            except PlannerModelError:
                ref = None  # the per-step path refuses this probe: the unrolled one must refuse it too
            got: F32 | None
            try:
                got = self._run_rollouts(session, latent, s, eps)
            except PlannerModelError as e:
                if ref is not None:  # the per-step path accepts what the graph refuses
                    raise RewriteParityError(file, k, "positions", float("inf"), PARITY_TOLERANCE) from e
                got = None
            if ref is None or got is None:
                if got is not None:  # the graph accepts what the per-step path refuses
                    raise RewriteParityError(file, k, "positions", float("inf"), PARITY_TOLERANCE)
                if i != 2:  # an in-range probe the per-step path refuses: nothing to compare the graph with
                    self._unroll_skipped = f"the per-step path refuses probe batch {k}: no parity check possible"
                    return None
                continue
            d = parity_deviation(ref[1:], got)
            if not d <= PARITY_TOLERANCE:
                raise RewriteParityError(file, k, "positions", d, PARITY_TOLERANCE)
        return session

    def _run_rollouts(self, session: Any, latent: F32, start: F32, eps: npt.NDArray[np.float64]) -> F32:
        t, n, _ = eps.shape
        try:
            positions, finite, shapes = session.run(
                list(ROLLOUT_OUTPUTS), {"latent": latent, "start": start, "eps": eps}
            )
        except Exception as e:  # onnxruntime raises its own pybind exception types
            raise PlannerModelError(
                "rollouts", f"{self._policy_file} (unrolled) failed: {type(e).__name__}: {e}"
            ) from e
        check_rollout_outputs(self._policy_file, t, n, positions, finite, shapes)
        out: F32 = positions
        return out

    @property
    def horizon(self) -> int:
        """T, the steps the unrolled rollout graph was built for."""
        return self._horizon

    @property
    def unrolled(self) -> bool:
        """True when :meth:`rollouts` runs the checked unrolled graph (else the planner steps one call at a
        time; :attr:`unroll_skipped` says why)."""
        return self._rollouts is not None

    def unrolls(self, box: Box3, noise: NoiseSpec, horizon: int) -> bool:
        """True when :meth:`rollouts` computes rollouts of ``horizon`` steps squashed into ``box`` with
        ``noise``: the graph has these baked in (the manifest's box and noise convention, the planner's T)."""
        return self.unrolled and horizon == self._horizon and box == self._box and noise == self._noise

    @property
    def unroll_skipped(self) -> str:
        """Why the policy was not unrolled ("" when it was)."""
        return self._unroll_skipped

    def rollouts(self, latent: F32, start: F32, eps: npt.NDArray[np.float64]) -> F32:
        """Positions p_1..p_T (T, n, 3) float32 [m] of n rollouts from ``start`` (1, 3) float32 [m], with the
        standard normals ``eps`` (T, n, 3) C-contiguous float64; latent (1, latent). One onnxruntime call.

        Raises:
            PlannerModelError: there is no unrolled graph, T differs from :attr:`horizon`, onnxruntime
                failed, or the policy returned a non-finite value or a wrong shape at some step.
        """
        if self._rollouts is None:
            raise PlannerModelError("rollouts", f"no unrolled rollout graph ({self._unroll_skipped})")
        if eps.ndim != 3 or eps.shape[0] != self._horizon or eps.shape[2] != 3:
            raise PlannerModelError(
                "rollouts", f"noise of shape {eps.shape}; expected ({self._horizon}, n, 3) (the unrolled T)"
            )
        return self._run_rollouts(self._rollouts, latent, start, eps)

    @property
    def workers(self) -> int:
        """Concurrent callers the sessions are built for (the stack's intra-op threads; 1 by default)."""
        return self._workers

    @property
    def rewrites(self) -> Mapping[str, Mapping[str, int]]:
        """``{role: {op type: nodes rewritten}}`` for the policy and the reward (empty: verified session)."""
        return self._rewrites

    def policy(self, latent: F32, eef: F32) -> tuple[F32, F32]:
        """Raw action means (n, 3) and log-std (3,) at positions ``eef`` (n, 3) [m]; latent (1, latent).

        Raises:
            PlannerModelError: onnxruntime failed, or an output has the wrong shape or a non-finite value.
        """
        try:
            mean, log_std = self._policy.run(["mean", "log_std"], {"latent": latent, "eef": eef})
        except Exception as e:  # onnxruntime raises its own pybind exception types
            raise PlannerModelError("rollouts", f"{self._policy_file} failed: {type(e).__name__}: {e}") from e
        n = eef.shape[0]
        if mean.shape != (n, 3) or log_std.shape != (3,):
            raise PlannerModelError(
                "rollouts",
                f"{self._policy_file} returned mean {mean.shape}, log_std {log_std.shape}; expected ({n}, 3), (3,)",
            )
        # log_std: the sum of 3 float32 as Python floats is finite iff all are (cheaper than a ufunc here)
        if not (np.isfinite(mean).all() and math.isfinite(sum(log_std.tolist()))):
            raise PlannerModelError("rollouts", f"{self._policy_file} returned a non-finite mean or log_std")
        m: F32 = mean
        ls: F32 = log_std
        return m, ls

    def reward(self, latent: F32, eef: F32) -> F32:
        """Per-position learned reward (n,) of positions ``eef`` (n, 3) [m]; latent (1, latent).

        Raises:
            PlannerModelError: onnxruntime failed, or the output has the wrong shape or a non-finite value.
        """
        try:
            (r,) = self._reward.run(["reward"], {"latent": latent, "eef": eef})
        except Exception as e:  # onnxruntime raises its own pybind exception types
            raise PlannerModelError("reward", f"{self._reward_file} failed: {type(e).__name__}: {e}") from e
        if r.shape != (eef.shape[0],):
            raise PlannerModelError(
                "reward", f"{self._reward_file} returned shape {r.shape}; expected ({eef.shape[0]},)"
            )
        if not np.isfinite(r).all():
            bad = int(np.count_nonzero(~np.isfinite(r)))
            raise PlannerModelError("reward", f"{self._reward_file} returned {bad} non-finite reward(s)")
        out: F32 = r
        return out
