"""Out-of-distribution variants of a scene, for testing the planner's out-of-distribution gate.

The paper's real-robot failures came from point clouds the autoencoder had never seen. These variants render
like any :class:`~sim_mock.scene.Scene` but differ from the training distribution: an occluder (an instrument
shaft lying across the view), or a missing tissue (only the table). Other tissue sizes and heavy camera noise
need no class: ``SceneParams(tissue_size=...)`` and the virtual D405's ``noise_std``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim_mock.cell_geometry import TABLE_CENTRE, TABLE_SIZE, TABLE_Z
from sim_mock.errors import SimError
from sim_mock.scene import Scene

__all__ = ["box_mesh", "SceneWithOccluder", "TableOnlyScene", "with_occluder", "without_tissue"]

FloatArray = npt.NDArray[np.float64]


def box_mesh(center: npt.ArrayLike, half_extents: npt.ArrayLike) -> tuple[FloatArray, npt.NDArray[np.int32]]:
    """A closed axis-aligned box, task frame: vertices [m] shape (8, 3), triangles shape (12, 3)."""
    c = np.asarray(center, dtype=np.float64)
    h = np.asarray(half_extents, dtype=np.float64)
    if c.shape != (3,) or h.shape != (3,) or not np.all(np.isfinite(c)) or not np.all(h > 0):
        raise SimError(f"box needs a finite centre (3,) and positive half extents (3,), got {c}, {h}")
    s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
    v = c + s * h
    f = np.array(
        [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
         [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]],
        dtype=np.int32,
    )  # fmt: skip
    return v, f


@dataclass(frozen=True, eq=False)
class SceneWithOccluder(Scene):
    """The scene with a box (an instrument shaft) in it: centre and half extents [m], task frame."""

    occluder_center: tuple[float, float, float] = (0.0, -0.42, 0.07)
    occluder_half_extents: tuple[float, float, float] = (0.09, 0.008, 0.008)

    def mesh(self, include_table: bool = True) -> tuple[FloatArray, npt.NDArray[np.int32]]:
        v, f = super().mesh(include_table)
        bv, bf = box_mesh(self.occluder_center, self.occluder_half_extents)
        return np.concatenate([v, bv]), np.concatenate([f, bf + v.shape[0]]).astype(np.int32)


@dataclass(frozen=True, eq=False)
class TableOnlyScene(Scene):
    """The scene's table without the tissue (the tissue is missing); the ground truth is kept for reports."""

    def mesh(self, include_table: bool = True) -> tuple[FloatArray, npt.NDArray[np.int32]]:
        cx, cy = TABLE_CENTRE
        hx, hy = TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2
        v = np.array([[cx - hx, cy - hy, TABLE_Z], [cx + hx, cy - hy, TABLE_Z], [cx + hx, cy + hy, TABLE_Z],
                      [cx - hx, cy + hy, TABLE_Z]])  # fmt: skip
        return v, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int32)


def _fields(scene: Scene) -> dict[str, object]:
    return {name: getattr(scene, name) for name in Scene.__dataclass_fields__}


def with_occluder(
    scene: Scene,
    center: tuple[float, float, float] = (0.0, -0.42, 0.07),
    half_extents: tuple[float, float, float] = (0.09, 0.008, 0.008),
) -> SceneWithOccluder:
    """``scene`` with an instrument-like bar across it (default: 18 cm long, 1.6 cm thick, 4 cm above)."""
    return SceneWithOccluder(**_fields(scene), occluder_center=center, occluder_half_extents=half_extents)  # type: ignore[arg-type]


def without_tissue(scene: Scene) -> TableOnlyScene:
    """``scene`` with its tissue removed (only the table is rendered)."""
    return TableOnlyScene(**_fields(scene))  # type: ignore[arg-type]
