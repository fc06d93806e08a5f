"""Rigid transform helpers: validation (property-tested), compose/invert, angles, (xyz, quaternion)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from calibration.errors import CalibrationError, InvalidTransform
from calibration.transform import (
    ORTHONORMAL_TOL,
    compose,
    from_xyz_quat,
    invert,
    make_transform,
    nearest_rotation,
    rotation_angle,
    to_xyz_quat,
    transform_points,
    validate_transform,
)

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
quats = st.tuples(finite, finite, finite, finite).filter(lambda q: math.sqrt(sum(c * c for c in q)) > 1e-3)
vec3 = st.tuples(finite, finite, finite)


def _T(q: tuple[float, ...], t: tuple[float, ...]) -> np.ndarray:
    qa = np.asarray(q) / np.linalg.norm(q)
    return from_xyz_quat(t, qa)


@settings(max_examples=200, deadline=None)
@given(quats, vec3)
def test_valid_transforms_pass_and_round_trip(q: tuple[float, ...], t: tuple[float, ...]) -> None:
    T = _T(q, t)
    V = validate_transform(T)
    assert np.array_equal(V, T)
    xyz, q2 = to_xyz_quat(T)
    assert q2[3] >= 0
    np.testing.assert_allclose(from_xyz_quat(xyz, q2), T, atol=1e-12)
    np.testing.assert_allclose(compose(T, invert(T)), np.eye(4), atol=1e-9)
    np.testing.assert_allclose(invert(T), np.linalg.inv(T), atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(quats, vec3, st.integers(0, 2), st.integers(0, 2), st.floats(10 * ORTHONORMAL_TOL, 0.5))
def test_perturbed_rotation_is_refused(
    q: tuple[float, ...], t: tuple[float, ...], i: int, j: int, eps: float
) -> None:
    T = _T(q, t)
    T[i, j] += eps
    with pytest.raises(InvalidTransform, match="rotation"):
        validate_transform(T, "T_base_camera")


@settings(max_examples=300, deadline=None)
@given(arrays(np.float64, st.sampled_from([(4, 4), (3, 3), (4,), (4, 4, 1)]), elements=st.floats(width=64)))
def test_arbitrary_arrays_are_valid_or_invalid_transform(a: np.ndarray) -> None:
    """Any numeric array either validates (and is then rigid) or raises InvalidTransform, nothing else."""
    try:
        T = validate_transform(a)
    except InvalidTransform:
        return
    assert T.shape == (4, 4)
    assert np.all(np.isfinite(T))
    assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-5)
    assert abs(np.linalg.det(T[:3, :3]) - 1) < 1e-5


def test_specific_refusals_name_the_matrix() -> None:
    T = np.eye(4)
    bad_bottom = T.copy()
    bad_bottom[3, 0] = 0.1
    with pytest.raises(InvalidTransform, match="T_x is not a rigid transform: bottom row"):
        validate_transform(bad_bottom, "T_x")
    reflection = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(InvalidTransform, match="determinant"):
        validate_transform(reflection)
    nan = T.copy()
    nan[0, 3] = np.nan
    with pytest.raises(InvalidTransform, match="non-finite"):
        validate_transform(nan)
    with pytest.raises(InvalidTransform, match=r"shape \(4, 4\)"):
        validate_transform(np.eye(3))
    with pytest.raises(InvalidTransform, match="not numeric"):
        validate_transform([["a"] * 4] * 4)
    with pytest.raises(InvalidTransform, match="quaternion norm"):
        from_xyz_quat([0, 0, 0], [0, 0, 0, 1.01])
    assert issubclass(InvalidTransform, CalibrationError)


def test_rotation_angle_and_points() -> None:
    Ra = Rotation.from_euler("z", 10, degrees=True).as_matrix()
    Rb = Rotation.from_euler("z", 10.2, degrees=True).as_matrix()
    assert rotation_angle(Ra, Rb) == pytest.approx(math.radians(0.2), abs=1e-12)
    assert rotation_angle(
        np.eye(3), Rotation.from_euler("x", 180, degrees=True).as_matrix()
    ) == pytest.approx(math.pi)
    T = make_transform(Ra, [1.0, 2.0, 3.0])
    assert rotation_angle(T, make_transform(Rb, [0, 0, 0])) == pytest.approx(math.radians(0.2), abs=1e-12)
    p = np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.3]])
    q = transform_points(T, p)
    np.testing.assert_allclose(q, p @ Ra.T + [1.0, 2.0, 3.0])
    np.testing.assert_allclose(transform_points(invert(T), q), p, atol=1e-12)
    # projection onto SO(3) of a noisy rotation is a rotation close to it
    noisy = Ra + 1e-3 * np.random.default_rng(0).normal(size=(3, 3))
    Rn = nearest_rotation(noisy)
    assert rotation_angle(Rn, Ra) < 3e-3
    np.testing.assert_allclose(Rn.T @ Rn, np.eye(3), atol=1e-12)
    assert np.linalg.det(nearest_rotation(-np.eye(3))) == pytest.approx(1.0)
