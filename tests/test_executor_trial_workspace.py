"""The workspace check of a trial's motion, alone (``trial_workspace_violations``): the points the motion
passes — every waypoint, both ends of the cut's stroke, the retract point — each inside the cell's box, or a
WORKSPACE violation naming the point, the axis, the value and the bound. The trial asks it before the
operator reviews a plan (``test_trial_runner.py``); the executor refuses with the same check."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime.cell_config import load_cell_config
from runtime.executor.errors import ExecutorError
from runtime.executor.executor import trial_workspace_violations
from safety.violation import ViolationKind

CFG = load_cell_config("sim")
LO, HI = np.array(CFG.safety.workspace_min), np.array(CFG.safety.workspace_max)
AMP, UP = CFG.cut.amplitude, CFG.control.retract_height
# where every point of the motion stays inside: the stroke (±x) and the retract (+z) included
INNER_LO = LO + np.array([AMP, 0.0, CFG.cut.depth]) + 1e-6
INNER_HI = HI - np.array([AMP, 0.0, UP + CFG.cut.depth]) - 1e-6

_point = st.tuples(*(st.floats(float(a), float(b)) for a, b in zip(INNER_LO, INNER_HI, strict=True)))


@given(st.lists(_point, min_size=1, max_size=8))
@settings(max_examples=200, deadline=None)
def test_a_motion_inside_the_box_has_no_violation(points: list[tuple[float, float, float]]) -> None:
    assert trial_workspace_violations(np.array(points), CFG, np.eye(4)) == ()


@given(st.lists(_point, min_size=2, max_size=8), st.data())
@settings(max_examples=200, deadline=None)
def test_a_waypoint_outside_the_box_is_named_with_its_axis_value_and_bound(
    points: list[tuple[float, float, float]], data: st.DataObject
) -> None:
    wp = np.array(points)
    i = data.draw(st.integers(0, len(wp) - 2), label="waypoint")  # not the last: the cut would move with it
    axis = data.draw(st.integers(0, 2), label="axis")
    beyond = data.draw(st.floats(1e-4, 0.5), label="beyond")
    wp[i, axis] = HI[axis] + beyond
    bad = trial_workspace_violations(wp, CFG, np.eye(4))
    named = [v for v in bad if v.message.startswith(f"waypoint {i} ")]
    assert len(named) == 1, bad
    v = named[0]
    assert v.kind is ViolationKind.WORKSPACE and v.value > v.bound
    assert v.value == pytest.approx(wp[i, v.index]) and v.bound == pytest.approx(HI[v.index])


def test_the_retract_point_above_the_box_is_named() -> None:
    centre = (INNER_LO + INNER_HI) / 2
    centre[2] = HI[2] - UP / 2  # the cut fits, the retract (UP above it) does not
    bad = trial_workspace_violations(centre[None, :], CFG, np.eye(4))
    assert [v.message.split(" at ")[0] for v in bad] == ["retract point"], bad


def test_bad_waypoints_are_refused_by_name() -> None:
    with pytest.raises(ExecutorError, match=r"shape \(N, 3\)"):
        trial_workspace_violations(np.zeros((2, 2)), CFG, np.eye(4))
    with pytest.raises(ExecutorError, match="numbers"):
        trial_workspace_violations([["a", "b", "c"]], CFG, np.eye(4))


@given(st.lists(_point, min_size=2, max_size=8), st.data())
@settings(max_examples=100, deadline=None)
def test_a_non_finite_waypoint_is_a_violation(points: list[tuple[float, float, float]], data: st.DataObject) -> None:
    """NaN compares false with every bound: it used to pass the box check as inside."""
    wp = np.array(points)
    i = data.draw(st.integers(0, len(wp) - 2), label="waypoint")  # the last one the cut refuses itself
    axis = data.draw(st.integers(0, 2), label="axis")
    wp[i, axis] = data.draw(st.sampled_from([np.nan, np.inf, -np.inf]), label="value")
    bad = trial_workspace_violations(wp, CFG, np.eye(4))
    assert [v.kind for v in bad] == [ViolationKind.NON_FINITE], bad
    assert bad[0].index == axis and bad[0].message.startswith(f"waypoint {i} ")


def _rotation(rx: float, rz: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xz", [rx, rz]).as_matrix()
    T[:3, 3] = [0.41, -0.07, 0.13]
    return T


@given(
    axis=st.integers(0, 2),
    high=st.booleans(),
    u=st.floats(0.0, 1.0),
    v=st.floats(0.0, 1.0),
    rx=st.floats(-3.1, 3.1),
    rz=st.floats(-3.1, 3.1),
)
@settings(max_examples=200, deadline=None)
def test_a_move_target_on_a_face_of_the_box_is_inside_in_the_frame_it_is_given(
    axis: int, high: bool, u: float, v: float, rx: float, rz: float
) -> None:
    """``cautery move --to 0 -0.6 0.1`` (the box's y face, task frame) was refused "task y = -0.6000 m, bound
    -0.6000 m": the target went to base and back, rounded past the face. A task target is judged as given; a
    base target mapped by the cell's frame is judged in the task frame, and the message shows the excess."""
    from runtime.executor.executor import Frame, target_workspace_violations

    p = LO + (HI - LO) * np.array([u, v, u])
    p[axis] = HI[axis] if high else LO[axis]
    T = _rotation(rx, rz)
    assert target_workspace_violations(p[None, :], Frame.TASK, T, CFG.safety) == ()
    p_base = T[:3, :3] @ p + T[:3, 3]
    bad = target_workspace_violations(p_base[None, :], Frame.BASE, T, CFG.safety)
    for viol in bad:  # only by rounding: then the message says so instead of "-0.6000 m, bound -0.6000 m"
        assert abs(viol.value - viol.bound) < 1e-12 and "past the bound by" in viol.message, viol.message
    out = p.copy()
    out[axis] += 1e-4 if high else -1e-4
    (viol,) = target_workspace_violations(out[None, :], Frame.TASK, T, CFG.safety)
    assert viol.kind is ViolationKind.WORKSPACE and viol.index == axis and "past the bound" not in viol.message
    assert f"task {'xyz'[axis]} = {out[axis]:.4f} m" in viol.message and "target 0 (task frame)" in viol.message
    from runtime.executor.executor import workspace_violations

    edge = p.copy()
    edge[axis] = np.nextafter(edge[axis], np.inf if high else -np.inf)  # one rounding past the face
    (viol,) = workspace_violations([("t", edge)], CFG.safety)
    assert f"= {float(edge[axis])!r} m (past the bound by" in viol.message, viol.message
