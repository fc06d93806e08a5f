"""The mock cell's tissue scene: deterministic, attachment-dependent, physically sane, validated."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import griddata

from sim_mock.cell_geometry import (
    ATTACHMENT_X_RANGE,
    ATTACHMENT_Y_RANGE,
    RETRACTION_PULL,
    TABLE_Z,
    TISSUE_THICKNESS,
    TISSUE_TOP_Z,
)
from sim_mock.errors import SimError
from sim_mock.scene import Scene, generate_scene, sample_attachment
from sim_mock.scene_params import (
    LIFT_HEIGHT_RANGE,
    SEED_MAX,
    STIFFNESS_RANGE,
    TISSUE_SIZE_MAX,
    TISSUE_SIZE_MIN,
    SceneParams,
)

Z_MID = TABLE_Z + TISSUE_THICKNESS / 2


def top_height_along_y(scene: Scene, x: float, ys: np.ndarray) -> np.ndarray:
    """Height [m] of the tissue's top surface above the points (x, y) of the table, shape like ``ys``."""
    top = scene.top_surface().reshape(-1, 3)
    return griddata(top[:, :2], top[:, 2], np.stack([np.full_like(ys, x), ys], axis=1), method="linear")


def lift_off_y(scene: Scene, x: float) -> float:
    """The y [m] where the top surface along the line x first rises 0.5 mm above the flat tissue (coming from
    the robot side)."""
    ys = np.linspace(-0.37, -0.53, 321)
    z = top_height_along_y(scene, x, ys)
    lifted = np.flatnonzero(z > TISSUE_TOP_Z + 5e-4)
    assert lifted.size, "tissue not lifted at all along this line"
    return float(ys[lifted[0]])


def test_same_seed_same_scene_and_different_seeds_differ() -> None:
    a = generate_scene(SceneParams(seed=11))
    b = generate_scene(SceneParams(seed=11))
    c = generate_scene(SceneParams(seed=12))
    assert np.array_equal(a.grid, b.grid)
    assert np.array_equal(a.attachment_task, b.attachment_task)
    va, fa = a.mesh()
    vb, fb = b.mesh()
    assert np.array_equal(va, vb) and np.array_equal(fa, fb)
    assert not np.array_equal(a.attachment_task, c.attachment_task)
    assert np.max(np.abs(a.grid - c.grid)) > 1e-3


def test_attachment_changes_the_shape_where_the_tissue_is_attached() -> None:
    # same x, attachment 2 cm apart along y: the tissue peels off the table just behind the attachment (the
    # glued patch has a radius of ~1.9 cm, and the flap leaves the table tangentially)
    far = generate_scene(SceneParams(attachment=(0.0, -0.41)))
    near = generate_scene(SceneParams(attachment=(0.0, -0.39)))
    y_far, y_near = lift_off_y(far, 0.0), lift_off_y(near, 0.0)
    assert -0.41 - 0.022 < y_far < -0.41 and -0.39 - 0.022 < y_near < -0.39, (y_far, y_near)
    assert y_near - y_far > 0.012
    # between the two attachments one tissue lies flat, the other is already lifted by > 1 mm
    ys = np.linspace(-0.425, -0.40, 11)
    dz = top_height_along_y(near, 0.0, ys) - top_height_along_y(far, 0.0, ys)
    assert np.max(dz) > 1e-3
    flat = top_height_along_y(far, 0.0, np.linspace(-0.405, -0.37, 8))
    assert np.allclose(flat, TISSUE_TOP_Z, atol=2e-4)


def test_lateral_attachment_changes_the_shape() -> None:
    left = generate_scene(SceneParams(attachment=(-0.025, -0.40)))
    right = generate_scene(SceneParams(attachment=(0.025, -0.40)))
    # mirror images of each other (the cell is symmetric about x = 0) ...
    mirrored = right.grid[:, ::-1].copy()
    mirrored[..., 0] *= -1
    assert np.allclose(left.grid, mirrored, atol=1e-6)
    # ... and measurably different: heights at the same table points differ by > 3 mm somewhere
    xs = np.linspace(-0.08, 0.08, 17)
    ys = np.linspace(-0.52, -0.38, 15)
    pts = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    tl, tr = left.top_surface().reshape(-1, 3), right.top_surface().reshape(-1, 3)
    zl = griddata(tl[:, :2], tl[:, 2], pts)
    zr = griddata(tr[:, :2], tr[:, 2], pts)
    assert np.nanmax(np.abs(zl - zr)) > 3e-3


def test_attachment_is_held_and_far_edge_follows_the_grasp() -> None:
    params = SceneParams(attachment=(0.013, -0.402), lift_height=0.07)
    s = generate_scene(params)
    # the attachment point of the mid-surface stays on the table (within 0.2 mm)
    rest_xy = np.stack(
        np.meshgrid(np.linspace(-0.1, 0.1, s.grid.shape[1]), np.linspace(-0.55, -0.35, s.grid.shape[0])), -1
    ).reshape(-1, 2)
    at = [float(griddata(rest_xy, s.grid.reshape(-1, 3)[:, k], [(0.013, -0.402)])[0]) for k in range(3)]
    assert np.allclose(at, [0.013, -0.402, Z_MID], atol=2e-4)
    # grasped far edge moved rigidly by (0, -pull, +lift)
    far = s.grid[0]
    assert np.allclose(far[:, 1], -0.55 - RETRACTION_PULL)
    assert np.allclose(far[:, 2], Z_MID + 0.07)
    assert np.allclose(far[:, 0], np.linspace(-0.1, 0.1, far.shape[0]))
    assert np.allclose(s.attachment_task, [0.013, -0.402, TISSUE_TOP_Z])


@pytest.mark.parametrize(
    "params",
    [
        SceneParams(seed=1),
        SceneParams(seed=2, stiffness=STIFFNESS_RANGE[0]),
        SceneParams(seed=3, stiffness=30.0, lift_height=0.1),
        SceneParams(seed=4, lift_height=0.0),
        SceneParams(seed=5, tissue_size=(0.15, 0.25)),
    ],
)
def test_tissue_never_below_the_table(params: SceneParams) -> None:
    s = generate_scene(params)
    assert np.all(s.grid[..., 2] >= Z_MID - 1e-12)
    assert np.all(s.top_surface()[..., 2] >= TABLE_Z)
    assert s.solver_residual < 1e-3


def test_no_lift_leaves_the_tissue_flat_and_stiffness_changes_the_shape() -> None:
    flat = generate_scene(SceneParams(seed=9, lift_height=0.0))
    assert np.max(flat.grid[..., 2]) - Z_MID < 1e-6
    soft = generate_scene(SceneParams(seed=9, stiffness=0.3))
    stiff = generate_scene(SceneParams(seed=9, stiffness=3.0))
    assert np.max(np.abs(soft.grid[..., 2] - stiff.grid[..., 2])) > 2e-3


def test_mesh_is_a_closed_slab_plus_table() -> None:
    s = generate_scene(SceneParams(seed=6))
    v, f = s.mesh(include_table=False)
    assert v.dtype == np.float64 and v.shape[1] == 3
    assert f.dtype == np.int32 and f.shape[1] == 3
    assert f.min() >= 0 and f.max() < len(v)
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2), "the tissue slab must be closed (every edge shared by two triangles)"
    v2, f2 = s.mesh(include_table=True)
    assert len(f2) == len(f) + 2 and np.allclose(v2[-4:, 2], TABLE_Z)


@settings(max_examples=200, deadline=None)
@given(st.integers(min_value=0, max_value=SEED_MAX))
def test_sampled_attachment_lies_in_the_rectangle(seed: int) -> None:
    x, y = sample_attachment(np.random.default_rng(seed))
    assert ATTACHMENT_X_RANGE[0] <= x <= ATTACHMENT_X_RANGE[1]
    assert ATTACHMENT_Y_RANGE[0] <= y <= ATTACHMENT_Y_RANGE[1]


@settings(max_examples=8, deadline=None)
@given(st.integers(min_value=0, max_value=SEED_MAX))
def test_generated_scene_uses_the_seeded_attachment(seed: int) -> None:
    s = generate_scene(SceneParams(seed=seed))
    x, y = sample_attachment(np.random.default_rng(seed))
    assert s.attachment_task.tolist() == [x, y, TISSUE_TOP_Z]


finite_or_not = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.floats(min_value=-1.0, max_value=200.0)
)


@settings(max_examples=300, deadline=None)
@given(
    seed=st.one_of(st.integers(min_value=-(2**40), max_value=2**40), st.booleans()),
    sx=finite_or_not,
    sy=finite_or_not,
    stiffness=finite_or_not,
    lift=finite_or_not,
    att=st.one_of(st.none(), st.tuples(finite_or_not, finite_or_not)),
)
def test_scene_params_validation(
    seed: int, sx: float, sy: float, stiffness: float, lift: float, att: tuple[float, float] | None
) -> None:
    def ok_range(v: float, lo: float, hi: float) -> bool:
        return math.isfinite(v) and lo <= v <= hi

    valid = (
        not isinstance(seed, bool)
        and 0 <= seed <= SEED_MAX
        and ok_range(sx, TISSUE_SIZE_MIN[0], TISSUE_SIZE_MAX)
        and ok_range(sy, TISSUE_SIZE_MIN[1], TISSUE_SIZE_MAX)
        and ok_range(stiffness, *STIFFNESS_RANGE)
        and ok_range(lift, *LIFT_HEIGHT_RANGE)
    )
    if valid and att is not None:
        probe = SceneParams(seed=0, tissue_size=(sx, sy))
        (x_lo, x_hi), (y_lo, y_hi) = probe.attachment_bounds()
        valid = ok_range(att[0], x_lo, x_hi) and ok_range(att[1], y_lo, y_hi)
    if valid:
        p = SceneParams(
            seed=seed, tissue_size=(sx, sy), stiffness=stiffness, attachment=att, lift_height=lift
        )
        assert p.tissue_size == (sx, sy)
    else:
        with pytest.raises(SimError):
            SceneParams(
                seed=seed, tissue_size=(sx, sy), stiffness=stiffness, attachment=att, lift_height=lift
            )


def test_attachment_override_bounds_follow_the_tissue() -> None:
    p = SceneParams(tissue_size=(0.2, 0.2))
    (x_lo, x_hi), (y_lo, y_hi) = p.attachment_bounds()
    assert (x_lo, x_hi) == pytest.approx((-0.09, 0.09))
    assert (y_lo, y_hi) == pytest.approx((-0.54, -0.36))
    with pytest.raises(SimError, match="must lie on the tissue"):
        SceneParams(attachment=(0.095, -0.40))
    with pytest.raises(SimError, match="tissue_size.y"):
        SceneParams(tissue_size=(0.2, 0.06))
