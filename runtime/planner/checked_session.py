"""An onnxruntime session over rewritten model bytes, handed out only if it computes what the verified does.

:func:`checked_session` builds the candidate with the verified session's own options and providers
(threads, optimisation level, config entries such as ``session.intra_op.allow_spinning``) unless told
otherwise, runs both sessions on every probe batch and refuses
(:class:`~runtime.planner.errors.RewriteParityError`) unless, for every output, the shapes and dtypes agree,
the non-finite entries are the same (a NaN the verified graph propagates must not vanish), and every finite
entry satisfies ``|candidate − verified| ≤ tolerance · max(1, |verified|)`` (absolute below 1, relative
above; default :data:`PARITY_TOLERANCE` = 1e-5).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import onnxruntime as ort

from runtime.planner.errors import PlannerModelError, RewriteParityError

__all__ = ["PARITY_TOLERANCE", "parity_deviation", "checked_session"]

PARITY_TOLERANCE = 1e-5
"""Largest accepted ``|candidate − verified| / max(1, |verified|)`` of any output entry."""

Probe = Mapping[str, npt.NDArray[Any]]


def parity_deviation(ref: npt.NDArray[Any], cand: npt.NDArray[Any]) -> float:
    """``max |cand − ref| / max(1, |ref|)`` over the finite entries of same-shape arrays; ``inf`` when the
    shapes or dtypes differ or the non-finite entries are not the same (NaN where NaN, the same ±inf where
    ±inf)."""
    if ref.shape != cand.shape or ref.dtype != cand.dtype:
        return float("inf")
    r = np.asarray(ref, dtype=np.float64)
    c = np.asarray(cand, dtype=np.float64)
    fin_r, fin_c = np.isfinite(r), np.isfinite(c)
    if not np.array_equal(fin_r, fin_c):
        return float("inf")
    nan_r = np.isnan(r)
    if not np.array_equal(nan_r, np.isnan(c)):
        return float("inf")
    inf_r = ~fin_r & ~nan_r
    if not np.array_equal(r[inf_r], c[inf_r]):
        return float("inf")
    if not fin_r.any():
        return 0.0
    rf, cf = r[fin_r], c[fin_r]
    return float((np.abs(cf - rf) / np.maximum(1.0, np.abs(rf))).max())


def checked_session(
    verified: ort.InferenceSession,
    model: bytes,
    file: str,
    probes: Sequence[Probe],
    options: ort.SessionOptions | None = None,
    tolerance: float = PARITY_TOLERANCE,
) -> ort.InferenceSession:
    """A session over ``model`` (rewritten bytes of ``file``) that matches ``verified`` on every probe.

    Args:
        verified: the session ``models.load_stack`` verified (hashes, graph I/O).
        model: the candidate model bytes.
        file: the stack file's name, for messages.
        probes: input batches ``{input name: array}`` for both sessions (at least one).
        options: the candidate's session options (default: the verified session's own).
        tolerance: see the module docstring.
    Raises:
        PlannerModelError: onnxruntime refused the candidate, or no probe was given.
        RewriteParityError: an output differs beyond the tolerance (names the probe, output and deviation).
    """
    if not probes:
        raise PlannerModelError("load", f"{file}: no probe batch to check the rewritten graph against")
    if not (np.isfinite(tolerance) and tolerance > 0.0):
        raise PlannerModelError("load", f"parity tolerance must be finite and > 0, got {tolerance!r}")
    try:
        candidate = ort.InferenceSession(
            model,
            sess_options=options if options is not None else verified.get_session_options(),
            providers=verified.get_providers(),
        )
    except Exception as e:  # onnxruntime raises its own pybind exception types
        raise PlannerModelError(
            "load", f"{file}: onnxruntime refused the rewritten graph: {type(e).__name__}: {e}"
        ) from e
    names = [o.name for o in verified.get_outputs()]
    if [o.name for o in candidate.get_outputs()] != names or [i.name for i in candidate.get_inputs()] != [
        i.name for i in verified.get_inputs()
    ]:
        raise PlannerModelError(
            "load", f"{file}: the rewritten graph's inputs/outputs differ from the verified"
        )
    for k, probe in enumerate(probes):
        try:
            ref = verified.run(names, dict(probe))
            got = candidate.run(names, dict(probe))
        except Exception as e:  # onnxruntime raises its own pybind exception types
            raise PlannerModelError(
                "load", f"{file}: probe {k} failed to run: {type(e).__name__}: {e}"
            ) from e
        for name, r, c in zip(names, ref, got, strict=True):
            d = parity_deviation(np.asarray(r), np.asarray(c))
            if not d <= tolerance:
                raise RewriteParityError(file, k, name, d, tolerance)
    return candidate
