"""A picture of one plan: the rollouts (top and side views), the chosen one, its truncation, the convergence
curves with their thresholds, and the gate's verdict (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)
import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from runtime.planner.errors import InvalidPlannerInput  # noqa: E402
from runtime.planner.planner import PlanResult, PlanStatus  # noqa: E402

__all__ = ["plot_plan"]

_STATUS_COLOUR = {
    PlanStatus.PLANNED: "tab:green",
    PlanStatus.NO_CONVERGENCE: "tab:orange",
    PlanStatus.OOD_REFUSED: "tab:red",
}


def _view(
    ax: Axes,
    result: PlanResult,
    axes: tuple[int, int],
    box: tuple[tuple[float, float, float], tuple[float, float, float]] | None,
    truth: npt.NDArray[np.float64] | None,
) -> None:
    i, j = axes
    names = "xyz"
    r = result.rollouts
    ax.add_collection(LineCollection(list(r[:, :, [i, j]] * 1e3), colors="0.6", linewidths=0.4, alpha=0.35))
    c = result.chosen_trajectory * 1e3
    ax.plot(c[:, i], c[:, j], "-o", color="tab:blue", ms=2.5, lw=1.4, label=f"chosen #{result.chosen_index}")
    ax.plot(c[0, i], c[0, j], "s", color="k", ms=6, label="start")
    k = result.convergence.index
    if k is not None:
        style = "*" if result.status is PlanStatus.PLANNED else "x"
        label = f"truncation k={k}" + ("" if result.status is PlanStatus.PLANNED else " (not offered)")
        ax.plot(c[k, i], c[k, j], style, color=_STATUS_COLOUR[result.status], ms=13, label=label)
    if truth is not None:
        ax.plot(truth[i] * 1e3, truth[j] * 1e3, "P", color="tab:purple", ms=10, label="true attachment")
    if box is not None:
        lo, hi = np.asarray(box[0]) * 1e3, np.asarray(box[1]) * 1e3
        ax.add_patch(Rectangle((lo[i], lo[j]), hi[i] - lo[i], hi[j] - lo[j], fill=False, ls="--", ec="0.3"))
    ax.set_xlabel(f"{names[i]} [mm] (task)")
    ax.set_ylabel(f"{names[j]} [mm] (task)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    ax.grid(alpha=0.3)


def plot_plan(
    result: PlanResult,
    path: str | Path,
    truth: npt.ArrayLike | None = None,
    box: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None,
) -> Path:
    """Draw ``result`` into a PNG at ``path`` and return the path.

    Args:
        result: a plan.
        path: output file (``.png``); parent folders are created.
        truth: the true attachment point [m], shape (3,), task frame (sim cell), or None.
        box: the action box ``(min, max)`` [m] to outline, e.g. ``(manifest.action_box.min,
            manifest.action_box.max)``, or None.
    """
    p = Path(path)
    if p.suffix.lower() != ".png":
        raise InvalidPlannerInput("path", f"suffix {p.suffix!r}", "a .png file")
    t = None
    if truth is not None:
        t = np.asarray(truth, dtype=np.float64)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise InvalidPlannerInput("truth", f"shape {t.shape}", "a finite point of shape (3,) [m]")
    p.parent.mkdir(parents=True, exist_ok=True)
    fig, axs = plt.subplots(1, 3, figsize=(17, 5.2), gridspec_kw={"width_ratios": [1.2, 1.2, 1.0]})
    try:
        _view(axs[0], result, (0, 1), box, t)
        axs[0].set_title("top view (x–y)")
        _view(axs[1], result, (1, 2), box, t)
        axs[1].set_title("side view (y–z)")
        axs[0].legend(loc="best", fontsize=7)
        cv = result.convergence
        s = result.settings.convergence
        steps = np.arange(1, cv.mean_deltas.size + 1)
        ax = axs[2]
        ax.semilogy(steps, np.maximum(cv.mean_deltas, 1e-9), "-o", ms=3, label="‖Δ mean‖")
        ax.semilogy(steps, np.maximum(cv.std_deltas, 1e-9), "-o", ms=3, label="‖Δ std‖")
        ax.axhline(
            s.mean_threshold, color="tab:blue", ls="--", lw=0.8, label=f"mean thr {s.mean_threshold} m"
        )
        ax.axhline(s.std_threshold, color="tab:orange", ls="--", lw=0.8, label=f"std thr {s.std_threshold} m")
        if cv.index is not None:
            ax.axvline(cv.index, color=_STATUS_COLOUR[result.status], lw=1.2, label=f"k = {cv.index}")
        ax.set_xlabel("step t")
        ax.set_ylabel("[m]")
        ax.set_title("convergence of the chosen rollout")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, which="both")
        g = result.gate
        verdict = "ok" if g.accepted else "OOD"
        gate = f"gate {g.mode.value}: score {g.score:.3g} m² vs {g.threshold:.3g} ({verdict})"
        title = (
            f"{result.status.value.upper()} — N={result.n_rollouts}, T={result.horizon}, seed {result.seed}, "
            f"return {result.predicted_return:.4g}; {gate}"
        )
        if t is not None and result.attachment is not None:
            title += f"; end point {np.linalg.norm(result.attachment - t) * 1e3:.1f} mm from truth"
        fig.suptitle(title, color=_STATUS_COLOUR[result.status], fontsize=10)
        fig.tight_layout()
        fig.savefig(p, dpi=110)
    finally:
        plt.close(fig)
    return p
