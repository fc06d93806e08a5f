"""Cut motion: amplitude, frequency, direction (task x), at rest at the centre at both ends; retract."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime.cell_config import CutConfig, load_cell_config
from runtime.executor import CutMotion, ExecutorError, retract_waypoint, transform_points

CELL = load_cell_config("sim")
CENTER = np.array([0.02, -0.41, 0.04])


def _t_base_task() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    T[0, 3] = 0.2
    return T


def _sample(cut: CutMotion, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ts = np.arange(0.0, cut.duration + dt / 2, dt)
    P, V = zip(*(cut.cut_path_task(float(t)) for t in ts), strict=True)
    return ts, np.array(P), np.array(V)


def test_defaults_are_the_documented_ones() -> None:
    c = CELL.cut
    assert (c.amplitude, c.frequency, c.duration) == (0.004, 1.0, 3.0)
    cut = CutMotion.from_config(CENTER, c, _t_base_task())
    assert cut.ramp == 1.0
    assert cut.peak_speed() == pytest.approx(0.004 * 2 * math.pi, rel=0.05)


def test_amplitude_direction_and_frequency() -> None:
    cut = CutMotion(CENTER, amplitude=0.004, frequency=2.0, duration=3.0)
    ts, P, V = _sample(cut)
    off = P - CENTER
    np.testing.assert_allclose(off[:, 1:], 0.0, atol=1e-15)  # only along task x
    assert np.abs(off[:, 0]).max() == pytest.approx(0.004, rel=1e-5)
    flat = (ts >= cut.ramp) & (ts <= cut.duration - cut.ramp)
    x = off[flat, 0]
    assert np.abs(x).max() == pytest.approx(0.004, rel=1e-5)
    # zero crossings every half period in the flat part (grid offset from the exact zeros)
    tf = np.arange(cut.ramp + 1.234e-4, cut.duration - cut.ramp, 1e-3)
    xf = np.array([cut.offset(float(t))[0] for t in tf])
    crossings = tf[:-1][xf[:-1] * xf[1:] < 0.0]
    gaps = np.diff(crossings)
    assert gaps.size >= 6
    np.testing.assert_allclose(gaps, 0.5 / cut.frequency, atol=2e-3)
    # frequency of the whole path by its spectrum
    spec = np.abs(np.fft.rfft(off[:, 0], n=1 << 16))
    freqs = np.fft.rfftfreq(1 << 16, d=ts[1] - ts[0])
    assert freqs[int(np.argmax(spec))] == pytest.approx(2.0, abs=0.05)


def test_velocity_is_the_derivative_of_position() -> None:
    cut = CutMotion(CENTER, amplitude=0.003, frequency=1.7, duration=2.5)
    h = 1e-6
    for t in np.linspace(0.01, 2.49, 97):
        pp, _ = cut.cut_path_task(float(t) + h)
        pm, _ = cut.cut_path_task(float(t) - h)
        _, v = cut.cut_path_task(float(t))
        np.testing.assert_allclose(v, (pp - pm) / (2 * h), atol=1e-7)
        _, vp, _ = cut.offset(float(t) + h)
        _, vm, _ = cut.offset(float(t) - h)
        assert cut.offset(float(t))[2] == pytest.approx((vp - vm) / (2 * h), abs=1e-5)


def test_starts_and_ends_at_rest_at_the_centre() -> None:
    cut = CutMotion(CENTER, amplitude=0.004, frequency=1.0, duration=3.0, T_base_task=_t_base_task())
    for t in (0.0, cut.duration, -1.0, cut.duration + 1.0):
        p, v = cut.cut_path(t)
        np.testing.assert_allclose(p, cut.center_base, atol=1e-15)
        np.testing.assert_allclose(v, 0.0, atol=1e-15)
        assert cut.offset(t)[2] == 0.0
    # continuity at the ends: tiny motion just inside
    eps = 1e-4
    for t in (eps, cut.duration - eps):
        x, v, a = cut.offset(t)
        assert abs(x) < 1e-9 and abs(v) < 1e-5 and abs(a) < 0.01


def test_path_is_returned_in_the_base_frame() -> None:
    T = _t_base_task()
    cut = CutMotion(CENTER, amplitude=0.004, frequency=1.0, duration=3.0, T_base_task=T)
    np.testing.assert_allclose(cut.center_base, transform_points(T, CENTER))
    p, v = cut.cut_path(1.5)
    pt, vt = cut.cut_path_task(1.5)
    np.testing.assert_allclose(p, transform_points(T, pt), atol=1e-15)
    # task x is base y in the sim calibration: left/right seen from the robot
    np.testing.assert_allclose(v, [0.0, vt[0], 0.0], atol=1e-15)
    assert abs(v[1]) > 0.01


def test_depth_lowers_the_centre() -> None:
    cut = CutMotion.from_config(CENTER, CutConfig(depth=0.002), np.eye(4))
    np.testing.assert_allclose(cut.center_task, CENTER - [0.0, 0.0, 0.002])


@settings(max_examples=60, deadline=None)
@given(
    amplitude=st.floats(1e-4, 0.02),
    frequency=st.floats(0.05, 5.0),
    duration=st.floats(0.05, 30.0),
    t=st.floats(-5.0, 40.0),
)
def test_property_bounded_and_at_rest_outside(
    amplitude: float, frequency: float, duration: float, t: float
) -> None:
    cut = CutMotion(CENTER, amplitude=amplitude, frequency=frequency, duration=duration)
    x, v, _ = cut.offset(t)
    assert abs(x) <= amplitude * (1 + 1e-12)
    w = 2 * math.pi * frequency
    assert abs(v) <= amplitude * (w + math.pi / cut.ramp) * (1 + 1e-12)
    if t <= 0.0 or t >= duration:
        assert x == 0.0 and v == 0.0
    for end in (0.0, duration):
        assert cut.offset(end)[:2] == (0.0, 0.0)


def test_retract_goes_straight_up_in_the_task_frame() -> None:
    r = retract_waypoint(CENTER, CELL.control.retract_height)
    np.testing.assert_allclose(r, CENTER + [0.0, 0.0, 0.08])
    with pytest.raises(ExecutorError, match="retract_height"):
        retract_waypoint(CENTER, 0.0)
    with pytest.raises(ExecutorError, match="center_task"):
        retract_waypoint([0.0, math.nan, 0.0], 0.05)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"amplitude": 0.0}, "amplitude"),
        ({"amplitude": 0.05}, "amplitude"),
        ({"frequency": math.nan}, "frequency"),
        ({"duration": -1.0}, "duration"),
        ({"center_task": [0.0, 0.0]}, "center_task"),
    ],
)
def test_invalid_cut_parameters_are_refused(kwargs: dict[str, object], fragment: str) -> None:
    args: dict[str, object] = {"center_task": CENTER, "amplitude": 0.004, "frequency": 1.0, "duration": 3.0}
    args.update(kwargs)
    with pytest.raises(ExecutorError, match=fragment):
        CutMotion(**args)  # type: ignore[arg-type]
