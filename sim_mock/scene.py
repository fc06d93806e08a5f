"""One tissue scene of the mock cell: the retracted tissue on the table, with its ground truth.

``generate_scene(params)`` is deterministic: the same :class:`~sim_mock.scene_params.SceneParams` always give
bit-identical geometry. The ground truth (the attachment point) lives on the :class:`Scene` for evaluation; a
planner only ever sees the rendered depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim_mock.cell_geometry import (
    ATTACHMENT_X_RANGE,
    ATTACHMENT_Y_RANGE,
    RETRACTION_PULL,
    TABLE_CENTRE,
    TABLE_SIZE,
    TABLE_Z,
)
from sim_mock.errors import SimError
from sim_mock.scene_params import SceneParams
from sim_mock.tissue import TissueMaterial, simulate_tissue

__all__ = ["Scene", "generate_scene", "sample_attachment"]


def sample_attachment(rng: np.random.Generator) -> tuple[float, float]:
    """Draw an attachment point (x, y) [m], uniform in the 5 cm × 2.5 cm rectangle (task frame)."""
    x = float(rng.uniform(*ATTACHMENT_X_RANGE))
    y = float(rng.uniform(*ATTACHMENT_Y_RANGE))
    return (x, y)


def _readonly(a: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    a = np.array(a, dtype=np.float64, copy=True)
    a.setflags(write=False)
    return a


def _normals(grid: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Unit normals (upward) of a grid surface, shape (R, C, 3), from central differences."""
    d_row = np.gradient(grid, axis=0)  # along +y (rows)
    d_col = np.gradient(grid, axis=1)  # along +x (columns)
    n = np.cross(d_col, d_row)  # x × y = +z for the flat sheet
    norm = np.linalg.norm(n, axis=-1, keepdims=True)
    if not np.all(norm > 0):
        raise SimError("tissue grid is degenerate (zero-area cell): cannot compute its normals")
    return np.asarray(n / norm, dtype=np.float64)


def _grid_triangles(rows: int, cols: int, offset: int, flip: bool) -> npt.NDArray[np.int64]:
    idx = np.arange(rows * cols).reshape(rows, cols) + offset
    a, b, c, d = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    t1 = np.stack([a, b, d], axis=-1).reshape(-1, 3)
    t2 = np.stack([a, d, c], axis=-1).reshape(-1, 3)
    tri = np.concatenate([t1, t2])
    return tri[:, ::-1] if flip else tri


def _boundary_loop(rows: int, cols: int) -> npt.NDArray[np.int64]:
    """Indices of the grid's boundary nodes, once around (counter-clockwise seen from +z)."""
    idx = np.arange(rows * cols).reshape(rows, cols)
    return np.concatenate([idx[0, :-1], idx[:-1, -1], idx[-1, :0:-1], idx[:0:-1, 0]])


@dataclass(frozen=True, eq=False)
class Scene:
    """A generated scene.

    Attributes:
        params: what generated it.
        attachment_task: ground-truth attachment point b = (x_a, y_a, 0.030) [m] on the tissue's top surface,
            task frame, shape (3,). For evaluation only.
        grid: tissue mid-surface nodes [m], task frame, shape (R, C, 3); row 0 is the grasped far edge
            (smallest y), rows increase towards the robot, columns with x.
        thickness: tissue thickness [m].
        solver_iterations, solver_residual: how the equilibrium was reached (Newton iterations, force [N]).
    """

    params: SceneParams
    attachment_task: npt.NDArray[np.float64]
    grid: npt.NDArray[np.float64]
    thickness: float
    solver_iterations: int
    solver_residual: float

    def __post_init__(self) -> None:
        if self.attachment_task.shape != (3,):
            raise SimError(f"scene attachment_task must have shape (3,), got {self.attachment_task.shape}")
        if self.grid.ndim != 3 or self.grid.shape[2] != 3 or min(self.grid.shape[:2]) < 2:
            raise SimError(f"scene grid must have shape (R >= 2, C >= 2, 3), got {self.grid.shape}")

    def top_surface(self) -> npt.NDArray[np.float64]:
        """The tissue's top surface [m], shape (R, C, 3): mid-surface + thickness/2 along the normal."""
        return self.grid + 0.5 * self.thickness * _normals(self.grid)

    def bottom_surface(self) -> npt.NDArray[np.float64]:
        """The tissue's bottom surface [m], shape (R, C, 3)."""
        return self.grid - 0.5 * self.thickness * _normals(self.grid)

    def mesh(self, include_table: bool = True) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int32]]:
        """Triangle mesh of the scene, task frame.

        The tissue is a closed thin slab (top and bottom surfaces joined by side walls); with
        ``include_table`` the table rectangle (z = ``TABLE_Z``) is added as two triangles.

        Returns:
            vertices [m], shape (V, 3) float64, and triangles (vertex indices), shape (F, 3) int32.
        """
        rows, cols = self.grid.shape[:2]
        n = rows * cols
        top = self.top_surface().reshape(-1, 3)
        bottom = self.bottom_surface().reshape(-1, 3)
        loop = _boundary_loop(rows, cols)
        nxt = np.roll(loop, -1)
        walls = np.concatenate(
            [np.stack([loop, nxt, nxt + n], axis=1), np.stack([loop, nxt + n, loop + n], axis=1)]
        )
        parts_v = [top, bottom]
        parts_f = [_grid_triangles(rows, cols, 0, False), _grid_triangles(rows, cols, n, True), walls]
        if include_table:
            cx, cy = TABLE_CENTRE
            hx, hy = TABLE_SIZE[0] / 2, TABLE_SIZE[1] / 2
            table = np.array(
                [
                    [cx - hx, cy - hy, TABLE_Z],
                    [cx + hx, cy - hy, TABLE_Z],
                    [cx + hx, cy + hy, TABLE_Z],
                    [cx - hx, cy + hy, TABLE_Z],
                ]
            )
            parts_v.append(table)
            parts_f.append(np.array([[0, 1, 2], [0, 2, 3]]) + 2 * n)
        return np.concatenate(parts_v), np.concatenate(parts_f).astype(np.int32)


def generate_scene(params: SceneParams, material: TissueMaterial | None = None) -> Scene:
    """Build the scene ``params`` describe: draw the attachment (unless overridden), retract, settle.

    Args:
        params: the scene parameters (seed, tissue size, stiffness, attachment override, lift height).
        material: tissue constants (nominal when None).
    Returns:
        the scene; deterministic in (params, material).
    """
    mat = material if material is not None else TissueMaterial()
    rng = np.random.default_rng(params.seed)
    attachment = params.attachment if params.attachment is not None else sample_attachment(rng)
    sol = simulate_tissue(
        params.tissue_size, attachment, params.lift_height, params.stiffness, RETRACTION_PULL, mat
    )
    top_z = TABLE_Z + mat.thickness  # = TISSUE_TOP_Z (0.030 m) for the nominal tissue
    return Scene(
        params=params,
        attachment_task=_readonly(np.array([attachment[0], attachment[1], top_z])),
        grid=_readonly(sol.grid),
        thickness=mat.thickness,
        solver_iterations=sol.iterations,
        solver_residual=sol.residual,
    )
