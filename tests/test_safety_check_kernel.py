"""The compiled supervisor kernel ``safety._check_kernel`` (real Med 7 / Med 14 URDFs, real Pinocchio).

* It is built and in use: ``ToolKinematics(...).native`` and the supervisor's fast path runs on it (no skip:
  these tests fail when the kernel is not built).
* Its tip / manipulability agree with Pinocchio's Python bindings (tip 1e-12 m, w 1e-12 relative away from
  singularities, within the determinant's conditioning near them).
* Its fused RUNNING pass gives exactly :class:`FusedRunningCheck`'s answers (joints + Cartesian, with the same
  kinematics) on Hypothesis setpoint triples — violating values, NaN / inf, values placed exactly on and one
  ulp beyond a bound, workspace faces and speed / manipulability bounds through the tip — with v_est / a_fd
  bit for bit.
* Wrong buffers and descriptions raise TypeError / ValueError naming the argument and the expected shape.
* ToolKinematics falls back to the Python path (with a warning) for a model the kernel cannot represent or
  disagrees with.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

import safety.tool_kinematics as tool_kinematics
from hardware.robot_description import urdf
from safety import (
    COMMANDING_ACTIVE,
    CONNECTION_GOOD,
    ArmSnapshot,
    JointLimits,
    SafetyLimits,
    SetpointSupervisor,
    ToolKinematics,
    WorkspaceBox,
    stop_acceleration,
)
from safety import _check_kernel as kernel
from safety.fused_check import FusedRunningCheck
from safety.tool_kinematics import chain_description
from tests.setpoint_triples import HOME, JL, JL_STEP, KIN, SLACK, T_FLANGE_TCP, URDF, N, on_edge, setpoint_triple

URDFS = {arm: urdf(arm, T_FLANGE_TCP) for arm in ("med7", "med14")}
EPS = float(np.finfo(np.float64).eps)


def python_tip_and_w(model: pin.Model, data: pin.Data, fid: int, q: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Pinocchio's Python bindings, the reference: tip [m], sqrt(det(J Jᵀ)) [-] and cond(J) [-]."""
    J = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    det = float(np.linalg.det(J @ J.T))
    w = math.sqrt(det) if det > 0.0 else (0.0 if det <= 0.0 else math.nan)
    return np.array(data.oMf[fid].translation), w, float(np.linalg.cond(J))


def make_limits(box: WorkspaceBox, tool_speed: float, w_min: float, jl: JointLimits = JL) -> SafetyLimits:
    return SafetyLimits(jl, box, tool_speed, w_min, 0.05, 0.02, 0.01)


def fused_pair(lim: SafetyLimits, dt: float) -> tuple[FusedRunningCheck, kernel.FusedCheck]:
    """The Python pass and the kernel's, on the same bounds as the supervisor builds them."""
    jl = lim.joints
    v_limit = np.minimum(jl.v_max, jl.max_step / dt)
    py = FusedRunningCheck(lim, dt, stop_acceleration(jl), v_limit * (1.0 - SLACK), jl.lower + SLACK, jl.upper - SLACK)
    native = KIN.native_kinematics
    assert native is not None
    return py, py.native(native)


# ------------------------------------------------------------------------------------- the kernel is in use
def test_the_kernel_is_built_and_used() -> None:
    """No skip: fails when safety._check_kernel is not built or not taken."""
    for text in URDFS.values():
        tk = ToolKinematics(text)
        assert tk.native is True and isinstance(tk.native_kinematics, kernel.Kinematics)
    lim = make_limits(WorkspaceBox.from_corners([-3.0] * 3, [3.0] * 3), 0.1, 0.02)
    sup = SetpointSupervisor(URDF, lim, dt=0.001)
    native = sup._native
    assert isinstance(native, kernel.FusedCheck) and native.kinematics is sup._kin.native_kinematics


def test_the_fast_path_runs_on_the_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    """With the Python fused pass disabled (it raises), the fast path still accepts a smooth motion: the
    kernel's pass is what runs; the stored state equals the reference path's bit for bit."""

    def broken(*args: object) -> None:
        raise AssertionError("the Python fused pass must not run when the kernel is loaded")

    monkeypatch.setattr(FusedRunningCheck, "joints", broken)
    monkeypatch.setattr(FusedRunningCheck, "cartesian", broken)
    lim = make_limits(WorkspaceBox.from_corners([-3.0] * 3, [3.0] * 3), 0.1, 0.02)
    fast = SetpointSupervisor(URDF, lim, dt=0.001)
    ref = SetpointSupervisor(URDF, lim, dt=0.001, fast_path=False)
    d = np.array([1.0, 0.5, 0.0, 0.3, 0.0, 0.2, 0.1])
    now, meas = 10.0, HOME.copy()
    for k in range(100):
        q = HOME + 0.02 * (1.0 - math.cos(2 * math.pi * 0.5 * (k + 1) * 0.001)) * d
        arm = ArmSnapshot(meas, COMMANDING_ACTIVE, now - 0.0005, connection_quality=CONNECTION_GOOD)
        vf, vr = fast.check(q, now, arm), ref.check(q, now, arm)
        assert vf.ok and vr.ok and vf.violations == vr.violations == ()
        meas = q
        now += 0.001
    assert fast.fast_accepts == 99 and ref.fast_accepts == 0
    sf, sr = fast.stop_start(), ref.stop_start()
    assert sf is not None and sr is not None
    for a, b in ((sf.q, sr.q), (sf.qd, sr.qd), (sf.qdd, sr.qdd), (fast.last_tip, ref.last_tip)):
        assert a is not None and b is not None and a.tobytes() == b.tobytes()


# ------------------------------------------------------------------------------------ kinematics vs Python
@pytest.mark.parametrize("arm", sorted(URDFS))
def test_tip_and_manipulability_match_pinocchio_python(arm: str) -> None:
    """Seeded random configurations over the joint ranges: tip within 1e-12 m; w within 1e-12 relative where
    cond(J) <= 50 (two LU determinants of J Jᵀ differ by ~eps·cond(J)² relative, so near a singularity the
    bound is that, ×4)."""
    text = URDFS[arm]
    tk = ToolKinematics(text)
    model = pin.buildModelFromXML(text)
    data = model.createData()
    fid = model.getFrameId("tcp")
    rng = np.random.default_rng(7)
    well = 0
    for _ in range(400):
        q = rng.uniform(model.lowerPositionLimit, model.upperPositionLimit)
        p_ref, w_ref, cond = python_tip_and_w(model, data, fid, q)
        p, w = tk.tip_and_manipulability(q)
        assert np.max(np.abs(p - p_ref)) <= 1e-12
        assert np.max(np.abs(tk.tip(q) - p_ref)) <= 1e-12
        bound = 1e-12 if cond <= 50.0 else 4.0 * EPS * cond * cond
        well += cond <= 50.0
        assert abs(w - w_ref) <= bound * w_ref, (q.tolist(), w, w_ref, cond)
    assert well >= 300


def test_singular_and_nan_configurations() -> None:
    """At q = 0 the Med 7 is singular: w = 0 (det <= 0 → 0 as in Python, or a tiny positive root); NaN in →
    NaN out, no exception."""
    p, w = KIN.tip_and_manipulability(np.zeros(N))
    assert p.tolist() == KIN._python_tip(np.zeros(N)).tolist() and 0.0 <= w <= 1e-6
    p, w = KIN.tip_and_manipulability(np.full(N, np.nan))
    assert np.isnan(p).all() and math.isnan(w)
    q = HOME.copy()
    q[3] = math.inf
    p, w = KIN.tip_and_manipulability(q)
    assert not np.isfinite(p).all() and math.isnan(w)


def test_tool_kinematics_converts_other_arrays_like_before() -> None:
    """Strided, int, float32 and (n, 1) arrays are taken (as Pinocchio's bindings took them); a list or a
    wrong size raises TypeError / ValueError."""
    q = HOME.copy()
    p_ref, w_ref = KIN.tip_and_manipulability(q)
    for other in (np.repeat(q, 2)[::2], q.reshape(N, 1)):
        p, w = KIN.tip_and_manipulability(other)
        assert p.tolist() == p_ref.tolist() and w == w_ref
        assert KIN.tip(other).tolist() == p_ref.tolist()
    assert KIN.tip(np.zeros(N, dtype=int)).tolist() == KIN.tip(np.zeros(N)).tolist()
    assert KIN.tip(q.astype(np.float32)).tolist() == KIN.tip(q.astype(np.float32).astype(np.float64)).tolist()
    with pytest.raises(TypeError, match="numpy array of 7"):
        KIN.tip(q.tolist())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="7 joint positions"):
        KIN.tip_and_manipulability(np.zeros(6))


# ---------------------------------------------------------------------------------- the fused pass vs Python
SPECIAL = st.sampled_from([math.nan, math.inf, -math.inf])
BOUNDS = ["lo", "hi", "step", "velocity", "tracking", "step exactly", "tracking exactly"]
FACE_OFFSETS = [-1e-6, -2e-9, 0.0, 5e-10, 1e-9, 1.0000001e-9, 2e-9, 1e-6, 1e-2]
SPEED_FACTORS = [0.0, 0.5, 1.0 - 2e-9, 1.0 - 1e-9, 1.0, 1.0 + 1e-9, 2.0]


@settings(max_examples=1000, deadline=None)
@given(
    binding_step=st.booleans(),
    dt=st.sampled_from([0.001, 0.005]),
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([0.1, 0.2, 0.2, 0.5, 0.9, 1.0, 1.1, 3.0]),
    special=st.one_of(
        st.none(), st.none(), st.none(), st.none(), st.tuples(st.integers(0, 3), st.integers(0, N - 1), SPECIAL)
    ),
    snap=st.one_of(
        st.none(), st.none(), st.tuples(st.integers(0, N - 1), st.sampled_from(BOUNDS), st.booleans(), st.booleans())
    ),
    tracked=st.booleans(),
    yaw=st.sampled_from([0.0, 0.0, 0.7, -2.1]),
    axis=st.integers(0, 2),
    cart_edge=st.sampled_from(["none", "none", "face", "speed", "w"]),
    face=st.sampled_from(FACE_OFFSETS),
    speed=st.sampled_from(SPEED_FACTORS),
    w_factor=st.sampled_from([0.0, 0.5, 1.0, 1.0 + 1e-15, 2.0]),
)
def test_fused_call_gives_the_python_pass_answers(
    binding_step: bool,
    dt: float,
    seed: int,
    scale: float,
    special: tuple[int, int, float] | None,
    snap: tuple[int, str, bool, bool] | None,
    tracked: bool,
    yaw: float,
    axis: int,
    cart_edge: str,
    face: float,
    speed: float,
    w_factor: float,
) -> None:
    """kernel.running(...) is not None exactly when FusedRunningCheck.joints is not None and .cartesian (on
    ToolKinematics' tip and w) is True; then v_est, a_fd, p and w are the Python pass's bit for bit."""
    rng = np.random.default_rng(seed)
    if snap is not None and snap[1] == "step exactly":
        binding_step, dt = True, 0.005  # the step limit binding (max_step/dt < v_max)
    jl = JL_STEP if binding_step else JL
    if snap is not None:
        scale = min(scale, 0.2)
    q, q1, q2, qm = setpoint_triple(rng, jl, scale, dt)
    mid = 0.5 * (jl.lower + jl.upper)
    if snap is not None:
        j, which, beyond, negative = snap
        sign = -1.0 if negative else 1.0
        if which == "step exactly":
            # |q − q1| == max_step with no rounding (q1 = s, q = 2s), slowing down gently: a '<' for '<=' shows
            s_j = float(jl.max_step[j])
            q1[j], q[j] = sign * s_j, sign * 2.0 * s_j
            q2[j] = q1[j] - sign * (s_j + 0.4 * float(jl.j_max[j]) * dt**3)
            if beyond:
                q[j] = float(np.nextafter(q[j], sign * math.inf))
            assert (abs(q[j] - q1[j]) == s_j) is not beyond
        elif which == "tracking exactly":
            # |q1 − q_meas| == max_tracking_error (0.02) with no rounding: q1 = 0.04, q_meas = 0.02, at rest
            q2[j] = q1[j] = q[j] = sign * 0.04
            qm[j] = sign * 0.02
            if beyond:
                qm[j] = float(np.nextafter(qm[j], -sign * math.inf))
            assert (abs(q1[j] - qm[j]) == 0.02) is not beyond
            tracked = True
        elif which == "lo":
            q[j] = float(np.nextafter(jl.lower[j], -math.inf)) if beyond else float(jl.lower[j])
        elif which == "hi":
            q[j] = float(np.nextafter(jl.upper[j], math.inf)) if beyond else float(jl.upper[j])
        elif which in ("step", "velocity"):
            # |q − q1| (or |q − q1|/dt) on its bound while slowing down gently (0.4·j·dt rad/s²), so that the
            # velocity estimate and the stop bound stay slack and only that comparison decides
            step = float(jl.max_step[j]) if which == "step" else float(jl.v_max[j]) * dt
            c1 = float(mid[j]) + sign * (step + 0.4 * float(jl.j_max[j]) * dt**3)
            q2[j], q1[j] = mid[j], c1
            if which == "step":
                q[j] = on_edge(lambda x: abs(x - c1), c1 + sign * step, float(jl.max_step[j]), beyond, sign)
            else:
                q[j] = on_edge(lambda x: abs((x - c1) / dt), c1 + sign * step, float(jl.v_max[j]), beyond, sign)
        else:
            c1 = float(q1[j])
            qm[j] = on_edge(lambda x: abs(c1 - x), c1 + sign * 0.02, 0.02, beyond, sign)
            tracked = True
        event(f"on the {which} bound, {'beyond' if beyond else 'inside'}")
    if special is not None:
        which_array, j, value = special
        (q, q1, q2, qm)[which_array][j] = value
        if which_array == 3:
            tracked = True
    # Cartesian limits through the tip at q: a (rotated) box face, the speed bound or w_min on the edge
    if cart_edge != "face":
        face = 1e-2
    if cart_edge != "speed":
        speed = 0.5
    if cart_edge != "w":
        w_factor = 0.5
    p_q, w_q = KIN.tip_and_manipulability(q)
    finite = bool(np.isfinite(p_q).all() and math.isfinite(w_q))
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    centre = T[:3, :3].T @ p_q if finite else np.zeros(3)
    lo, hi = centre - 0.05, centre + 0.05
    hi[axis] = centre[axis] + face
    box = WorkspaceBox.from_corners(lo, hi, T)
    tool_speed = 0.1
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    p1 = (p_q if finite else np.zeros(3)) - direction * speed * tool_speed * dt
    w_min = w_q * w_factor if finite and w_q > 0.0 else 0.02
    py, native = fused_pair(make_limits(box, tool_speed, w_min, jl), dt)

    motion = py.joints(q.tolist(), q1.tolist(), q2.tolist(), qm.tolist() if tracked else None)
    expected = motion is not None and py.cartesian(p_q.tolist(), p1.tolist(), w_q)
    v_est, a_fd, p = np.empty(N), np.empty(N), np.empty(3)
    got = native.running(q, q1, q2, qm if tracked else None, p1, v_est, a_fd, p)
    event(f"python {'accepts' if expected else 'defers'}, joints {'ok' if motion is not None else 'defer'}")
    event(f"cartesian edge: {cart_edge}, python {'accepts' if expected else 'defers'}")
    assert (got is not None) == expected
    if got is not None:
        assert motion is not None
        assert v_est.tobytes() == np.array(motion[0]).tobytes()
        assert a_fd.tobytes() == np.array(motion[1]).tobytes()
        assert p.tobytes() == p_q.tobytes() and got == w_q


def test_fused_call_without_tracking_ignores_the_measurement() -> None:
    """q_meas None skips the tracking test (as the Python pass), a far measurement given makes it defer."""
    lim = make_limits(WorkspaceBox.from_corners([-3.0] * 3, [3.0] * 3), 0.1, 0.02)
    _, native = fused_pair(lim, 0.001)
    q = HOME.copy()
    p1 = KIN.tip(q)
    out = (np.empty(N), np.empty(N), np.empty(3))
    assert native.running(q, q, q, None, p1, *out) is not None
    assert native.running(q, q, q, q + 0.5, p1, *out) is None
    assert native.running(q, q, q, q, p1, *out) is not None
    assert native.n == N and native.kinematics is KIN.native_kinematics


# ----------------------------------------------------------------------------------------------- bad input
def test_bad_buffers_raise_errors_naming_the_argument() -> None:
    lim = make_limits(WorkspaceBox.from_corners([-3.0] * 3, [3.0] * 3), 0.1, 0.02)
    _, native = fused_pair(lim, 0.001)
    q = HOME.copy()
    p1 = KIN.tip(q)
    ok = [q, q, q, q, p1, np.empty(N), np.empty(N), np.empty(3)]

    def call(i: int, value: object) -> None:
        args = list(ok)
        args[i] = value
        native.running(*args)  # type: ignore[arg-type]

    with pytest.raises(TypeError, match=r"q must be a C-contiguous float64 array of shape \(7,\), got list"):
        call(0, q.tolist())
    with pytest.raises(ValueError, match=r"q1 must .* shape \(7,\), got shape \(6,\)"):
        call(1, np.zeros(6))
    with pytest.raises(ValueError, match=r"q2 must .* shape \(7,\), got shape \(7, 1\)"):
        call(2, np.zeros((7, 1)))
    with pytest.raises(TypeError, match=r"q_meas must .* got item format 'f'"):
        call(3, q.astype(np.float32))
    with pytest.raises(ValueError, match=r"p1 must .* \(3,\), got a non-contiguous"):
        call(4, np.zeros(6)[::2])
    read_only = np.empty(N)
    read_only.setflags(write=False)
    with pytest.raises(ValueError, match=r"v_est must be a writable C-contiguous float64 array of shape \(7,\)"):
        call(5, read_only)
    with pytest.raises(TypeError, match=r"a_fd must .* got item format 'l'"):
        call(6, np.zeros(N, dtype=np.int64))
    with pytest.raises(ValueError, match=r"p must .* \(3,\), got shape \(4,\)"):
        call(7, np.empty(4))
    with pytest.raises(TypeError, match="takes exactly 8 arguments"):
        native.running(*ok[:7])  # type: ignore[call-arg]
    kin = KIN.native_kinematics
    assert kin is not None
    with pytest.raises(ValueError, match=r"p_out must be a writable .* shape \(3,\)"):
        kin.tip(q, np.empty(2))
    with pytest.raises(TypeError, match=r"q must .* shape \(7,\), got str"):
        kin.tip_and_manipulability("q", np.empty(3))  # type: ignore[arg-type]


def test_bad_descriptions_are_refused() -> None:
    model = pin.buildModelFromXML(URDF)
    joints, frame = chain_description(model, model.getFrameId("tcp"))
    kernel.Kinematics(joints, frame)  # the good one

    def refused(exc: type[Exception], pattern: str, j: np.ndarray = joints, f: np.ndarray = frame) -> None:
        with pytest.raises(exc, match=pattern):
            kernel.Kinematics(j, f)

    bad = joints.copy()
    bad[2, 0] = 5.0
    refused(ValueError, r"joints\[2, 0\]: the type must be 0 \(RX\), 1 \(RY\), 2 \(RZ\) or 3", bad)
    bad = joints.copy()
    bad[3, 1] = 4.0
    refused(ValueError, r"joints\[3, 1\]: the parent must be a joint index in \[0, 3\]", bad)
    bad = joints.copy()
    bad[1, 5] = 1.5
    refused(ValueError, r"joints\[1\]: R must be a rotation", bad)
    bad = joints.copy()
    bad[3, 2:5] = [0.0, -2.0, 0.0]  # row 3 = joint 4, the revolute about -y
    refused(ValueError, r"joints\[3, 2:5\]: the axis must be a unit vector", bad)
    bad = joints.copy()
    bad[0, 15] = math.nan
    refused(ValueError, r"joints\[0\]: the placement must be finite", bad)
    refused(ValueError, r"joints must have shape \(n, 17\)", joints[:, :16].copy())
    refused(TypeError, r"joints must be a float64 array of shape \(n, 17\)", joints.astype(np.float32))
    bad_frame = frame.copy()
    bad_frame[0] = 8.0
    refused(ValueError, r"frame\[0\]: the parent joint must be in \[0, 7\]", f=bad_frame)
    refused(ValueError, r"frame must be .* shape \(13,\), got shape \(12,\)", f=frame[:12].copy())
    kin = KIN.native_kinematics
    assert kin is not None
    py = FusedRunningCheck(
        make_limits(WorkspaceBox.from_corners([-3.0] * 3, [3.0] * 3), 0.1, 0.02), 0.001, stop_acceleration(JL),
        JL.v_max, JL.lower, JL.upper,
    )  # fmt: skip
    bounds, timing, cart = py.packed()
    with pytest.raises(TypeError, match="kinematics must be a safety._check_kernel.Kinematics"):
        kernel.FusedCheck(object(), bounds, timing, cart)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"joint_bounds must .* shape \(7, 12\), got shape \(6, 12\)"):
        kernel.FusedCheck(kin, bounds[:6].copy(), timing, cart)
    with pytest.raises(ValueError, match=r"timing\[0\] \(dt \[s\]\) must be finite and > 0"):
        kernel.FusedCheck(kin, bounds, np.zeros(4), cart)
    with pytest.raises(ValueError, match=r"cartesian must .* shape \(17,\)"):
        kernel.FusedCheck(kin, bounds, timing, cart[:16].copy())


# ------------------------------------------------------------------------------------------------ fallback
PRISMATIC_URDF = """<robot name="slide">
  <link name="base"/><link name="l1"/><link name="l2"/>
  <joint name="j1" type="prismatic"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="1 0 0"/><limit lower="-0.5" upper="0.5" effort="1" velocity="1"/>
  </joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
  <joint name="tcp_joint" type="fixed"><parent link="l2"/><child link="tcp"/><origin xyz="0.1 0 0"/></joint>
  <link name="tcp"/>
</robot>"""


def test_python_path_for_a_model_the_kernel_cannot_represent(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="safety.tool_kinematics"):
        tk = ToolKinematics(PRISMATIC_URDF)
    assert tk.native is False and tk.native_kinematics is None
    assert "Python Pinocchio path" in caplog.text and "JointModelPX" in caplog.text
    p = tk.tip(np.array([0.2, math.pi / 2]))
    assert np.allclose(p, [0.2, 0.1, 0.3], atol=1e-12)


def test_python_path_when_the_kernel_disagrees(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """A description 1 µm off (a wrong kernel) is detected by the probes: Python path, warning; the
    supervisor then runs the Python fused pass and still gives the reference's answers."""
    original = tool_kinematics.chain_description

    def off_by_a_micron(model: pin.Model, frame_id: int) -> tuple[np.ndarray, np.ndarray]:
        joints, frame = original(model, frame_id)
        frame = frame.copy()
        frame[12] += 1e-6
        return joints, frame

    monkeypatch.setattr(tool_kinematics, "chain_description", off_by_a_micron)
    with caplog.at_level(logging.WARNING, logger="safety.tool_kinematics"):
        tk = ToolKinematics(URDF)
        lim = make_limits(WorkspaceBox.from_corners([-3.0] * 3, [3.0] * 3), 0.1, 0.02)
        sup = SetpointSupervisor(URDF, lim, dt=0.001)
    assert tk.native is False and "disagrees" in caplog.text and "tip differs" in caplog.text
    assert sup._native is None
    now, meas = 10.0, HOME.copy()
    d = np.array([1.0, 0.5, 0.0, 0.3, 0.0, 0.2, 0.1])
    for k in range(20):
        q = HOME + 0.02 * (1.0 - math.cos(2 * math.pi * 0.5 * (k + 1) * 0.001)) * d
        snap = ArmSnapshot(meas, COMMANDING_ACTIVE, now - 0.0005, connection_quality=CONNECTION_GOOD)
        assert sup.check(q, now, snap).ok
        meas = q
        now += 0.001
    assert sup.fast_accepts == 19
