"""The learned reward over the workspace plane (the paper's Fig. 4), through the stack's ONNX reward graph."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt

from models.stack import ModelStack

__all__ = ["reward_grid", "plot_reward_heatmap"]


def reward_grid(
    stack: ModelStack, cloud: npt.ArrayLike, z: float, n: int = 81
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float32]]:
    """Learned reward on an n × n grid of the action box's (x, y) at height z [m] for one cloud (P, 3).

    Returns xs (n,), ys (n,) [m] and the rewards (n, n) indexed [y, x].
    """
    box = stack.manifest.action_box
    xs = np.linspace(box.min[0], box.max[0], n)
    ys = np.linspace(box.min[1], box.max[1], n)
    gx, gy = np.meshgrid(xs, ys)
    eef = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z)], axis=1).astype(np.float32)
    latent = stack.encode(np.asarray(cloud, np.float32)[None])
    return xs, ys, stack.reward(latent, eef).reshape(n, n)


def plot_reward_heatmap(
    stack: ModelStack,
    clouds: npt.ArrayLike,
    attachments: npt.ArrayLike,
    path: str | Path,
    title: str = "learned reward over the workspace plane",
) -> Path:
    """PNG of the learned reward for up to 4 scenes (clouds (S, P, 3), attachments (S, 3) [m])."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = np.asarray(clouds)[:4]
    b = np.asarray(attachments)[:4]
    fig, axes = plt.subplots(1, len(c), figsize=(4.2 * len(c), 3.4), squeeze=False)
    for ax, cloud, att in zip(axes[0], c, b, strict=True):
        z = float(max(att[2], stack.manifest.action_box.min[2]))
        xs, ys, r = reward_grid(stack, cloud, z)
        im = ax.imshow(
            r, origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]), cmap="viridis", aspect="equal"
        )
        iy, ix = np.unravel_index(int(np.argmax(r)), r.shape)
        ax.plot(att[0], att[1], marker="*", color="red", markersize=12, label="true attachment")
        ax.plot(xs[ix], ys[iy], marker="x", color="white", markersize=9, label="reward argmax")
        ax.set_xlabel("x [m] (task)")
        ax.set_ylabel("y [m] (task)")
        ax.set_title(f"z = {z:.3f} m; error {1e3 * np.hypot(xs[ix] - att[0], ys[iy] - att[1]):.1f} mm")
        fig.colorbar(im, ax=ax, shrink=0.8)
    axes[0][0].legend(loc="upper left", fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
