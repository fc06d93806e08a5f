"""onnxruntime session settings and creation from verified bytes (runtime path: no torch, no onnx)."""

from __future__ import annotations

from dataclasses import dataclass

import onnxruntime as ort

from models.errors import ModelError

__all__ = ["SessionSettings", "create_session"]

_MAX_THREADS = 64


@dataclass(frozen=True)
class SessionSettings:
    """How the stack's onnxruntime sessions are created.

    ``intra_op_threads``/``inter_op_threads``: threads per session (0 = onnxruntime's default, all cores).
    One intra-op thread is the default: the planner's calls are small and this machine has two cores shared
    with the control loop; results are deterministic for a fixed thread count.
    """

    providers: tuple[str, ...] = ("CPUExecutionProvider",)
    intra_op_threads: int = 1
    inter_op_threads: int = 1

    def __post_init__(self) -> None:
        if not self.providers:
            raise ModelError(f"providers must not be empty; available: {ort.get_available_providers()}")
        available = ort.get_available_providers()
        unknown = [p for p in self.providers if p not in available]
        if unknown:
            raise ModelError(f"execution provider(s) {unknown} not available; valid options: {available}")
        for name in ("intra_op_threads", "inter_op_threads"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= _MAX_THREADS:
                raise ModelError(f"{name} must be an int within [0, {_MAX_THREADS}] (0 = default), got {v!r}")

    def options(self) -> ort.SessionOptions:
        """The :class:`onnxruntime.SessionOptions` for these settings (sequential, warnings muted)."""
        so = ort.SessionOptions()
        so.intra_op_num_threads = self.intra_op_threads
        so.inter_op_num_threads = self.inter_op_threads
        so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        so.log_severity_level = 3
        return so


def create_session(model: bytes, settings: SessionSettings) -> ort.InferenceSession:
    """An onnxruntime session over ``model`` (the already hashed bytes; never re-read from disk).

    Raises :class:`ModelError` (vendor error chained) if onnxruntime refuses the bytes.
    """
    try:
        return ort.InferenceSession(
            model, sess_options=settings.options(), providers=list(settings.providers)
        )
    except Exception as e:  # onnxruntime raises its own pybind exception types
        raise ModelError(f"onnxruntime refused the model: {type(e).__name__}: {e}") from e
