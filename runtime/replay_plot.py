"""Picture of a replay: all rollouts, the chosen one, the executed tip path and the convergence curves."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["plot_replay"]


def plot_replay(report: Any, executed_task: npt.NDArray[np.float64] | None, path: str | Path) -> Path:
    """Draw ``report`` (a :class:`runtime.replay.ReplayReport` with a plan) into a PNG at ``path``.

    Args:
        report: the replay.
        executed_task: the measured tip path in the task frame [m], shape (M, 3), or None.
        path: output PNG.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plan = report.decision.plan
    R = plan.rollouts
    k = plan.truncation_index
    fig, (ax_xy, ax_xz, ax_c) = plt.subplots(1, 3, figsize=(15, 4.8))
    for r in R:
        ax_xy.plot(r[:, 0], r[:, 1], color="0.8", lw=0.5)
        ax_xz.plot(r[:, 0], r[:, 2], color="0.8", lw=0.5)
    c = plan.chosen_trajectory
    for ax, j in ((ax_xy, 1), (ax_xz, 2)):
        ax.plot(c[:, 0], c[:, j], "b-", lw=1.5, label="chosen rollout")
        if k is not None:
            ax.plot(c[: k + 1, 0], c[: k + 1, j], "b-", lw=3, label=f"executed waypoints 0..{k}")
            ax.plot(c[k, 0], c[k, j], "r*", ms=14, label="estimated attachment")
        if executed_task is not None and len(executed_task):
            ax.plot(executed_task[:, 0], executed_task[:, j], "g-", lw=1.2, label="measured tip path")
        ax.set_xlabel("x task [m]")
        ax.set_ylabel(("y" if j == 1 else "z") + " task [m]")
        ax.grid(alpha=0.3)
    ax_xy.set_title("top view")
    ax_xz.set_title("side view")
    ax_xy.legend(fontsize=7, loc="best")
    t = np.arange(1, len(plan.convergence.mean_deltas) + 1)
    ax_c.semilogy(t, plan.convergence.mean_deltas, label="‖Δ mean‖")
    ax_c.semilogy(t, plan.convergence.std_deltas, label="‖Δ std‖")
    ax_c.axhline(plan.settings.convergence.mean_threshold, color="C0", ls="--", lw=0.8)
    ax_c.axhline(plan.settings.convergence.std_threshold, color="C1", ls="--", lw=0.8)
    if k is not None:
        ax_c.axvline(k, color="r", ls=":", label=f"truncation k={k}")
    ax_c.set_xlabel("step t")
    ax_c.set_ylabel("[m]")
    ax_c.set_title("convergence of the chosen rollout")
    ax_c.legend(fontsize=7)
    verdict = "reproduced bit for bit" if report.reproduced else f"{len(report.differences)} difference(s)"
    fig.suptitle(f"replay of {Path(report.log_path).name}: {verdict}", fontsize=10)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
