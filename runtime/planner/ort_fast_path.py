"""Low-overhead calls of the stack's policy and reward sessions for the planner's inner loop.

:class:`models.stack.ModelStack` checks shapes, dtypes and finiteness of every input and output, which costs
≈ 15 µs per call on this machine (measured: ``ModelStack.policy`` 318 µs vs the bare ``session.run`` 303 µs
for 200 rows); the planner makes T + 1 such calls per plan on arrays it built itself. This path calls the
same verified onnxruntime sessions with ``InferenceSession.run`` directly and keeps only the checks that
guard safety: output shapes and finiteness (an ``inf`` action mean would otherwise be squashed silently onto
the box's edge). IOBinding and ``run_with_ort_values`` were measured and are SLOWER here for these small
CPU tensors (≈ 41 µs vs 13 µs per call for one row), so plain ``run`` is used.

The sessions are the very ones ``load_stack`` verified against the manifest (same bytes, same hashes).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from models.manifest import StackRole
from models.stack import ModelStack
from runtime.planner.errors import PlannerModelError

__all__ = ["OrtFastPath"]

F32 = npt.NDArray[np.float32]


def _sessions(stack: ModelStack) -> dict[StackRole, Any]:
    # ModelStack has no public accessor for its sessions yet (requested in the H9 report); read the
    # attribute it sets in __init__ and fail loudly if that ever changes.
    sessions = getattr(stack, "_sessions", None)
    if not isinstance(sessions, dict) or not all(r in sessions for r in StackRole):
        raise PlannerModelError("load", "the ModelStack does not expose its onnxruntime sessions")
    return sessions


class OrtFastPath:
    """Policy and reward calls on a loaded stack with per-call overhead cut to the bare session run.

    Inputs must already be C-contiguous float32 of the contract's shapes (the planner builds them so).
    """

    def __init__(self, stack: ModelStack) -> None:
        sessions = _sessions(stack)
        self._policy = sessions[StackRole.POLICY]
        self._reward = sessions[StackRole.REWARD]
        self._policy_file = stack.manifest.files.policy.file
        self._reward_file = stack.manifest.files.reward.file
        self._latent = stack.manifest.latent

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
                f"{self._policy_file} returned mean {mean.shape}, log_std {log_std.shape}; "
                f"expected ({n}, 3), (3,)",
            )
        if not (np.isfinite(mean).all() and np.isfinite(log_std).all()):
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
