"""The deformable tissue of the mock cell: a mass–spring sheet solved to quasi-static equilibrium.

Model (a regular grid of nodes on the tissue's mid-surface, spacing ≈ ``TissueMaterial.spacing``):

- stretch: structural springs (grid edges) and shear springs (cell diagonals, ``shear_ratio`` × as stiff),
  energy ½ k (l − L)²;
- bending: the quadratic "isometric" bending energy ½ k_b |x_a − 2 x_b + x_c|² over every three consecutive
  nodes of a row or a column, k_b = D / h² for a bending rigidity D [N·m];
- gravity on lumped nodal masses (areal density × the node's share of the area);
- table contact: every node's z ≥ ``TABLE_Z + thickness / 2`` (exact bound constraint); the part in front of
  the attachment (nearer the robot), which rests on the table, is weakly tethered in the plane to where it
  lay (``friction_ratio``: a stand-in for friction; without it that part slides and buckles up when the
  flap pulls on it);
- attachment: a small glued patch (radius ``attachment_radius_cells`` grid spacings) centred on the attachment
  point holds the nodes there at their rest positions, with stiff springs (in total ``attachment_ratio`` × the
  stretch stiffness) that fade smoothly with the distance from the point;
- retraction: the far-edge row (row 0, y = far edge) is grasped and moved rigidly by (0, −pull, +lift).

The equilibrium (the minimum of the total energy under the bound constraint) is found by a projected Newton
method: the exact Hessian (shifted by a multiple of the identity where compressed springs make it indefinite),
a banded Cholesky solve (``scipy.linalg.solveh_banded``, bandwidth 6·C + 2), an active set for the nodes
pushed onto the table, and a projected backtracking line search; the nominal scene takes 6–8 iterations.
Everything is deterministic: the same inputs give bit-identical outputs.

Since the far edge is pulled away from the attachment, the part of the sheet beyond the attachment is lifted
under tension and peels off the table just behind the glued patch (≈ 1–2 cm behind the point, since the flap
leaves the table tangentially), so the retracted shape encodes where the attachment is; the part nearer the
robot rests on the table.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.sparse

from sim_mock.cell_geometry import RETRACTION_PULL, TABLE_Z, TISSUE_THICKNESS, tissue_centre
from sim_mock.errors import SimError

__all__ = ["TissueMaterial", "TissueSolution", "simulate_tissue", "grid_shape", "GRAVITY"]

GRAVITY = 9.81
"""Gravitational acceleration [m/s²]."""
_FIXED_DIAGONAL = 1e8
"""Diagonal added to fixed degrees of freedom, relative to the stretch stiffness."""


@functools.lru_cache(maxsize=16)
def _unit_diagonal(u: int, n: int) -> npt.NDArray[np.float64]:
    d = np.zeros((u + 1, n))
    d[u] = 1.0
    d.setflags(write=False)
    return d


@dataclass(frozen=True)
class TissueMaterial:
    """Physical constants of the simulated tissue (nominal values: 5 mm of soft tissue, E ≈ 20 kPa).

    Attributes:
        spacing: target grid spacing [m]; the grid has round(size / spacing) + 1 nodes per axis.
        thickness: tissue thickness [m].
        areal_density: mass per area [kg/m²] (1060 kg/m³ × 5 mm).
        stretch_stiffness: membrane stiffness E·t [N/m] at relative stiffness 1.
        shear_ratio: shear-spring stiffness relative to the structural springs [-].
        bending_rigidity: D = E·t³ / 12 [N·m] at relative stiffness 1.
        attachment_ratio: total stiffness of the glued attachment patch relative to the stretch stiffness [-].
        attachment_radius_cells: radius of the glued patch in grid spacings [-].
        friction_ratio: in-plane tether stiffness of each node in front of the attachment, relative to the
            stretch stiffness [-] (weak friction of the part that rests on the table).
        max_iterations: Newton iteration budget.
        force_tolerance: convergence when every free, unconstrained force component is below this [N].
    """

    spacing: float = 0.0125
    thickness: float = TISSUE_THICKNESS
    areal_density: float = 5.3
    stretch_stiffness: float = 100.0
    shear_ratio: float = 0.5
    bending_rigidity: float = 1.0e-3
    attachment_ratio: float = 1000.0
    attachment_radius_cells: float = 1.5
    friction_ratio: float = 0.005
    max_iterations: int = 80
    force_tolerance: float = 1e-6

    def __post_init__(self) -> None:
        checks = {
            "spacing": (self.spacing, 0.002, 0.05),
            "thickness": (self.thickness, 1e-4, 0.05),
            "areal_density": (self.areal_density, 0.01, 100.0),
            "stretch_stiffness": (self.stretch_stiffness, 1e-3, 1e6),
            "shear_ratio": (self.shear_ratio, 0.0, 10.0),
            "bending_rigidity": (self.bending_rigidity, 0.0, 10.0),
            "attachment_ratio": (self.attachment_ratio, 1.0, 1e6),
            "attachment_radius_cells": (self.attachment_radius_cells, 1.0, 5.0),
            "friction_ratio": (self.friction_ratio, 0.0, 10.0),
            "force_tolerance": (self.force_tolerance, 1e-12, 1.0),
        }
        for name, (v, lo, hi) in checks.items():
            if not (math.isfinite(v) and lo <= v <= hi):
                raise SimError(f"tissue material {name} must lie in [{lo}, {hi}], got {v}")
        if not 1 <= self.max_iterations <= 10_000:
            raise SimError(
                f"tissue material max_iterations must lie in [1, 10000], got {self.max_iterations}"
            )


@dataclass(frozen=True)
class TissueSolution:
    """The equilibrium of one retraction.

    Attributes:
        grid: mid-surface node positions [m], task frame, shape (R, C, 3); row 0 is the grasped far edge
            (smallest y), rows increase towards the robot (+y), columns increase with x.
        rest_grid: the flat rest positions [m], shape (R, C, 3).
        iterations: Newton iterations used.
        residual: largest free force component at the end [N].
        energy: total potential energy at the end [J].
    """

    grid: npt.NDArray[np.float64]
    rest_grid: npt.NDArray[np.float64]
    iterations: int
    residual: float
    energy: float


def grid_shape(size: tuple[float, float], spacing: float) -> tuple[int, int]:
    """(rows along y, columns along x) of the node grid of a tissue of extent ``size`` [m]."""
    return (max(4, round(size[1] / spacing) + 1), max(4, round(size[0] / spacing) + 1))


@dataclass(frozen=True)
class _Topology:
    """Index structures of an R×C grid, independent of the geometry's values (cached per shape)."""

    rows: int
    cols: int
    n_dof: int
    bandwidth: int
    edges: npt.NDArray[np.int64]  # (E, 2) node indices, i < j
    is_shear: npt.NDArray[np.bool_]  # (E,)
    incidence_t: scipy.sparse.csr_matrix  # (N, E): +1 at i, -1 at j
    spring_flat: npt.NDArray[np.int64]  # (E, 21) flat indices into the banded storage
    spring_sel: npt.NDArray[np.int64]  # (21,) which of the 9 block entries goes there
    spring_sign: npt.NDArray[np.float64]  # (21,)
    laplacian: scipy.sparse.csr_matrix  # (N, N): DᵀD of the second differences (unit stiffness)


def _band_index(i: npt.NDArray[np.int64], j: npt.NDArray[np.int64], u: int, n: int) -> npt.NDArray[np.int64]:
    """Flat index into upper banded storage ab (u+1, n) of entries A[i, j], i ≤ j."""
    return (u + i - j) * n + j


@functools.lru_cache(maxsize=16)
def _topology(rows: int, cols: int) -> _Topology:
    n_nodes = rows * cols
    idx = np.arange(n_nodes).reshape(rows, cols)
    pairs = [
        (idx[:, :-1], idx[:, 1:], False),
        (idx[:-1, :], idx[1:, :], False),
        (idx[:-1, :-1], idx[1:, 1:], True),
        (idx[:-1, 1:], idx[1:, :-1], True),
    ]
    ei, ej, sh = [], [], []
    for a, b, shear in pairs:
        a, b = a.ravel(), b.ravel()
        ei.append(np.minimum(a, b))
        ej.append(np.maximum(a, b))
        sh.append(np.full(a.size, shear))
    edges = np.column_stack([np.concatenate(ei), np.concatenate(ej)]).astype(np.int64)
    is_shear = np.concatenate(sh)
    n_e = edges.shape[0]
    incidence_t = scipy.sparse.csr_matrix(
        (
            np.concatenate([np.ones(n_e), -np.ones(n_e)]),
            (np.concatenate([edges[:, 0], edges[:, 1]]), np.concatenate([np.arange(n_e), np.arange(n_e)])),
        ),
        shape=(n_nodes, n_e),
    )
    # second differences along rows and columns
    trip = [
        (idx[:, :-2], idx[:, 1:-1], idx[:, 2:]),
        (idx[:-2, :], idx[1:-1, :], idx[2:, :]),
    ]
    ra, rb, rc = (np.concatenate([t[k].ravel() for t in trip]) for k in range(3))
    n_t = ra.size
    d = scipy.sparse.csr_matrix(
        (
            np.concatenate([np.ones(n_t), -2 * np.ones(n_t), np.ones(n_t)]),
            (np.tile(np.arange(n_t), 3), np.concatenate([ra, rb, rc])),
        ),
        shape=(n_t, n_nodes),
    )
    laplacian = (d.T @ d).tocsr()
    n_dof = 3 * n_nodes
    bandwidth = 3 * 2 * cols + 2  # bending couples node k with k ± 2·cols
    # spring block entries: upper triangle of the (i,i) and (j,j) blocks, the full (i,j) block (negated)
    upper = [(p, q) for p in range(3) for q in range(p, 3)]
    sel: list[int] = []
    sign: list[float] = []
    offs: list[tuple[int, int, int, int]] = []
    for node in (0, 1):
        for p, q in upper:
            sel.append(3 * p + q)
            sign.append(1.0)
            offs.append((node, p, node, q))
    for p in range(3):
        for q in range(3):
            sel.append(3 * p + q)
            sign.append(-1.0)
            offs.append((0, p, 1, q))
    ends = edges  # (E, 2)
    rows_dof = np.stack([3 * ends[:, o[0]] + o[1] for o in offs], axis=1)
    cols_dof = np.stack([3 * ends[:, o[2]] + o[3] for o in offs], axis=1)
    spring_flat = _band_index(rows_dof, cols_dof, bandwidth, n_dof)
    return _Topology(
        rows=rows,
        cols=cols,
        n_dof=n_dof,
        bandwidth=bandwidth,
        edges=edges,
        is_shear=is_shear,
        incidence_t=incidence_t,
        spring_flat=spring_flat,
        spring_sel=np.array(sel, dtype=np.int64),
        spring_sign=np.array(sign),
        laplacian=laplacian,
    )


def _sparse_to_band(a: scipy.sparse.spmatrix, u: int, n: int) -> npt.NDArray[np.float64]:
    """Upper banded storage (u+1, n) of a symmetric sparse matrix of bandwidth ≤ u."""
    coo = scipy.sparse.coo_matrix(a)
    keep = coo.row <= coo.col
    i, j, v = coo.row[keep].astype(np.int64), coo.col[keep].astype(np.int64), coo.data[keep]
    if np.any(j - i > u):
        raise SimError(f"internal: matrix bandwidth {int(np.max(j - i))} exceeds {u}")
    ab = np.bincount(_band_index(i, j, u, n), weights=v, minlength=(u + 1) * n)
    return np.asarray(ab, dtype=np.float64).reshape(u + 1, n)


def simulate_tissue(
    size: tuple[float, float],
    attachment_xy: tuple[float, float],
    lift_height: float,
    stiffness: float = 1.0,
    pull: float = RETRACTION_PULL,
    material: TissueMaterial | None = None,
) -> TissueSolution:
    """Quasi-static shape of the retracted tissue.

    Args:
        size: tissue extent (x, y) [m]; the near edge at y = −0.35, centred on x = 0 (see ``cell_geometry``).
        attachment_xy: attachment point (x, y) [m], task frame; must lie on the tissue.
        lift_height: lift of the grasped far-edge row [m] (+z).
        stiffness: relative stiffness [-], scales stretch, shear and bending stiffness.
        pull: displacement of the grasped row away from the robot [m] (towards −y).
        material: physical constants (nominal when None).
    Returns:
        the equilibrium; ``grid`` shape (R, C, 3) [m].
    Raises:
        SimError: invalid arguments, or the solver did not reach equilibrium.
    """
    mat = material if material is not None else TissueMaterial()
    if not (math.isfinite(stiffness) and stiffness > 0):
        raise SimError(f"stiffness must be finite and > 0, got {stiffness}")
    if not (math.isfinite(lift_height) and lift_height >= 0) or not math.isfinite(pull):
        raise SimError(f"lift_height must be finite and ≥ 0 m and pull finite, got {lift_height}, {pull}")
    rows, cols = grid_shape(size, mat.spacing)
    topo = _topology(rows, cols)
    cx, cy = tissue_centre(size)
    x0, y0 = cx - size[0] / 2, cy - size[1] / 2  # y0: far edge
    hx, hy = size[0] / (cols - 1), size[1] / (rows - 1)
    z_mid = TABLE_Z + mat.thickness / 2
    gx, gy = np.meshgrid(x0 + hx * np.arange(cols), y0 + hy * np.arange(rows))
    rest = np.stack([gx, gy, np.full_like(gx, z_mid)], axis=-1)  # (R, C, 3)
    driven = np.zeros((rows, cols), dtype=bool)  # the grasped far-edge row: fixed degrees of freedom
    driven[0, :] = True
    driven_flat = driven.ravel()
    n_dof, u = topo.n_dof, topo.bandwidth

    # attachment: a small glued patch centred on the attachment point; every node within ``radius`` is held
    # at its rest position by a spring whose stiffness falls smoothly with the distance (so the shape varies
    # continuously with the attachment's position, whatever the grid).
    if not (x0 <= attachment_xy[0] <= x0 + size[0] and y0 <= attachment_xy[1] <= y0 + size[1]):
        raise SimError(
            f"attachment {attachment_xy} m is off the tissue x in [{x0:.4f}, {x0 + size[0]:.4f}], "
            f"y in [{y0:.4f}, {y0 + size[1]:.4f}] m"
        )
    radius = mat.attachment_radius_cells * max(hx, hy)
    r2 = ((gx - attachment_xy[0]) ** 2 + (gy - attachment_xy[1]) ** 2) / radius**2
    kernel = np.where(r2 < 1.0, (1.0 - r2) ** 2, 0.0).ravel()
    kernel[driven_flat] = 0.0
    if not kernel.sum() > 0:
        raise SimError(f"attachment {attachment_xy} m is too close to the grasped far edge y = {y0:.4f} m")
    att_nodes = np.flatnonzero(kernel)

    # stiffnesses
    k_s = mat.stretch_stiffness * stiffness
    k_e = np.where(topo.is_shear, k_s * mat.shear_ratio, k_s)
    k_b = mat.bending_rigidity * stiffness / (hx * hy)
    k_att = (k_s * mat.attachment_ratio / kernel.sum()) * kernel[att_nodes]  # [N/m] per glued node
    x_rest = rest.reshape(-1, 3)
    # weak friction of the part resting in front of the attachment (nearer the robot): an in-plane tether of
    # every such node to where it lay; it keeps that part from sliding (and buckling) under the flap's pull
    k_fric = np.where(rest[..., 1].ravel() > attachment_xy[1], mat.friction_ratio * k_s, 0.0)
    rest_len = np.linalg.norm(x_rest[topo.edges[:, 0]] - x_rest[topo.edges[:, 1]], axis=1)
    area = np.full((rows, cols), hx * hy)
    area[0, :] *= 0.5
    area[-1, :] *= 0.5
    area[:, 0] *= 0.5
    area[:, -1] *= 0.5
    weight = (mat.areal_density * GRAVITY * area).ravel()  # [N] per node

    # constant Hessian part: bending (per coordinate) + attachment + a tiny regularisation
    lap = topo.laplacian
    const = scipy.sparse.kron(k_b * lap, scipy.sparse.identity(3), format="coo")
    ab_const = _sparse_to_band(const, u, n_dof)
    for c in range(3):
        ab_const[u, 3 * att_nodes + c] += k_att
    ab_const[u] += 1e-6 * k_s
    ab_const[u, 0::3] += k_fric
    ab_const[u, 1::3] += k_fric

    z_min = z_mid

    def energy_grad(x: npt.NDArray[np.float64], want_grad: bool) -> tuple[float, npt.NDArray[np.float64]]:
        dx = x[topo.edges[:, 0]] - x[topo.edges[:, 1]]
        length = np.sqrt(np.einsum("ij,ij->i", dx, dx))
        stretch = length - rest_len
        lap_x = lap @ x
        att_err = x[att_nodes] - x_rest[att_nodes]
        e = (
            0.5 * float(k_e @ (stretch * stretch))
            + 0.5 * k_b * float(np.einsum("ij,ij->", x, lap_x))
            + float(weight @ (x[:, 2] - z_mid))
            + 0.5 * float(k_att @ np.einsum("ij,ij->i", att_err, att_err))
            + 0.5 * float(k_fric @ np.einsum("ij,ij->i", x[:, :2] - x_rest[:, :2], x[:, :2] - x_rest[:, :2]))
        )
        if not want_grad:
            return e, x
        f = (k_e * stretch / np.maximum(length, 1e-12))[:, None] * dx  # (E, 3)
        g = topo.incidence_t @ f + k_b * lap_x
        g[:, 2] += weight
        g[att_nodes] += k_att[:, None] * att_err
        g[:, :2] += k_fric[:, None] * (x[:, :2] - x_rest[:, :2])
        return e, g

    def hessian_band(x: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        dx = x[topo.edges[:, 0]] - x[topo.edges[:, 1]]
        length = np.maximum(np.sqrt(np.einsum("ij,ij->i", dx, dx)), 1e-12)
        d = dx / length[:, None]
        c = 1.0 - rest_len / length  # < 0 in compression: the exact (possibly indefinite) Hessian
        ddt = d[:, :, None] * d[:, None, :]
        blk = k_e[:, None, None] * ((1.0 - c)[:, None, None] * ddt + c[:, None, None] * np.eye(3))
        vals = blk.reshape(-1, 9)[:, topo.spring_sel] * topo.spring_sign
        ab = np.bincount(topo.spring_flat.ravel(), weights=vals.ravel(), minlength=(u + 1) * n_dof)
        return ab.reshape(u + 1, n_dof) + ab_const

    # initial guess: the grasp displacement fades linearly from the far edge to the attachment row
    disp = np.array([0.0, -pull, lift_height])
    s = np.clip((attachment_xy[1] - rest[..., 1]) / max(attachment_xy[1] - y0, 1e-9), 0.0, 1.0)
    x = (rest + s[..., None] * disp).reshape(-1, 3).copy()
    x[driven_flat] = x_rest[driven_flat] + disp

    fixed_base = np.repeat(driven_flat, 3)
    e, g = energy_grad(x, True)
    residual = math.inf
    iterations = 0
    for iterations in range(1, mat.max_iterations + 1):  # noqa: B007 - iterations is reported
        on_table = x[:, 2] <= z_min + 1e-12
        active = on_table & (g[:, 2] > 0)
        fixed = fixed_base.copy()
        fixed[2::3] |= active
        gf = np.where(fixed, 0.0, g.ravel())
        residual = float(np.max(np.abs(gf)))
        if residual < mat.force_tolerance:
            break
        # exact Hessian; where it is indefinite (compressed springs buckling), shift it until it is not.
        # Fixed dofs get a huge diagonal (their step is then ~0 and is zeroed below).
        ab_x = hessian_band(x)
        ab_x[u, fixed] += _FIXED_DIAGONAL * k_s
        p = None
        shift = 0.0
        for _ in range(12):
            ab = ab_x if shift == 0.0 else ab_x + shift * _unit_diagonal(u, n_dof)
            try:
                p = scipy.linalg.solveh_banded(ab, -gf, lower=False, check_finite=False)
                break
            except np.linalg.LinAlgError:
                shift = max(10.0 * shift, 1e-3 * k_s)
        if p is None:
            raise SimError(f"tissue solver: Hessian not positive definite at iteration {iterations}")
        p[fixed] = 0.0
        step = p.reshape(-1, 3)
        alpha = 1.0
        for _ in range(30):
            x_new = x + alpha * step
            np.maximum(x_new[:, 2], z_min, out=x_new[:, 2])
            e_new, _ = energy_grad(x_new, False)
            if e_new <= e + 1e-4 * float(np.sum(g * (x_new - x))):
                break
            alpha *= 0.5
        else:
            break  # no decrease possible: at a (numerical) minimum
        x = x_new
        e, g = energy_grad(x, True)
        if alpha * float(np.max(np.abs(step))) < 1e-12:
            break
    # residual of the final state
    on_table = x[:, 2] <= z_min + 1e-12
    fixed = fixed_base.copy()
    fixed[2::3] |= on_table & (g[:, 2] > 0)
    residual = float(np.max(np.abs(np.where(fixed, 0.0, g.ravel()))))
    limit = max(100 * mat.force_tolerance, 1e-3 * float(weight.max()))
    if not residual <= limit:
        raise SimError(
            f"tissue solver did not reach equilibrium: residual force {residual:.3e} N > {limit:.3e} N after "
            f"{iterations} iterations (size {size}, attachment {attachment_xy}, lift {lift_height}, "
            f"stiffness {stiffness})"
        )
    return TissueSolution(
        grid=x.reshape(rows, cols, 3),
        rest_grid=rest,
        iterations=iterations,
        residual=residual,
        energy=e,
    )
