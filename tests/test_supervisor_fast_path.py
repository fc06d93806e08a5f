"""The supervisor's fused fast path gives exactly the reference path's verdicts (real Med 7 URDF, Pinocchio).

Two supervisors with the same limits see the same random setpoint streams: one with the fused pass
(``fast_path=True``, the default), one running the pure checks of ``safety.checks`` only. Streams include
violating setpoints (jumps, accelerations past the limit, values placed exactly on and one ulp around a
bound, workspace faces through the tip), NaN / inf, wrong shapes and types, stale / future / missing arm
states, wrong session states, tracking errors, e-stops, clock faults, trips, the planned stop, HOLD and
operator resets. After every check both must agree on: ok, the setpoint, every violation (kind, value, bound,
index, message), the mode, the events logged, the stored motion state (stop start, stop envelope, hold
position, last tip) — bit for bit. Plus the fused joint / Cartesian passes alone against the pure checks.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from safety import (
    COMMANDING_ACTIVE,
    CONNECTION_GOOD,
    ArmSnapshot,
    EStopLatch,
    EStopSource,
    JointLimits,
    SafetyEvent,
    SafetyLimits,
    SetpointSupervisor,
    SupervisorMode,
    Violation,
    ViolationKind,
    WorkspaceBox,
    check_joint_acceleration,
    check_joint_positions,
    check_joint_velocity,
    check_manipulability,
    check_step,
    check_tool_speed,
    check_tracking,
    check_workspace,
    plan_joint_stop,
    stop_acceleration,
)
from safety.braking import brake_bound
from safety.fused_check import SPEED_MARGIN, WORKSPACE_MARGIN, FusedRunningCheck
from tests.setpoint_triples import HOME, JL, JL_STEP, KIN, SLACK, URDF, N, on_edge, setpoint_triple

STARTS = {
    "home": HOME,
    "near A2 upper limit": np.r_[0.0, JL.upper[1] - 0.02, 0.0, -1.0, 0.0, 0.5, 0.0],
    "near A4 lower limit": np.r_[0.3, 0.5, 0.0, JL.lower[3] + 0.02, 0.0, 0.4, 0.0],
    "near singular (A4 → 0)": np.r_[0.0, 0.3, 0.0, -0.68, 0.0, 0.3, 0.0],
}
KINDS = [
    "jump", "over acceleration", "nan", "inf", "wrong shape", "list", "text", "stale", "future", "no state",
    "session", "quality", "tracking", "nan measured", "estop", "clock", "nan clock", "repeat", "trip",
    "on position bound", "on step bound", "on velocity bound", "reset",
]  # fmt: skip


def box_through(q: np.ndarray, axis: int, offset: float) -> WorkspaceBox:
    """A box whose upper face on ``axis`` passes ``offset`` [m] beyond the tip at ``q`` (base frame)."""
    p = KIN.tip(q)
    lo = p - 0.05
    hi = p + 0.05
    hi[axis] = p[axis] + offset
    return WorkspaceBox.from_corners(lo, hi)


def make_limits(box: WorkspaceBox, tool_speed: float, w_min: float, jl: JointLimits = JL) -> SafetyLimits:
    return SafetyLimits(
        joints=jl,
        workspace=box,
        max_tool_speed=tool_speed,
        min_manipulability=w_min,
        state_timeout=0.05,
        max_tracking_error=0.02,
        cautery_max_distance=0.01,
    )


def same_float(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def same_violation(a: Violation, b: Violation) -> bool:
    return (
        a.kind is b.kind
        and a.index == b.index
        and a.message == b.message
        and same_float(a.value, b.value)
        and same_float(a.bound, b.bound)
    )


def same_event(a: SafetyEvent, b: SafetyEvent) -> bool:
    return (
        same_violation(a.violation, b.violation)
        and same_float(a.time, b.time)
        and a.mode is b.mode
        and a.action is b.action
        and a.phase == b.phase
    )


def same_array(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return a.shape == b.shape and a.tobytes() == b.tobytes()  # bit for bit


def assert_same_state(fast: SetpointSupervisor, ref: SetpointSupervisor, where: str) -> None:
    assert fast.mode is ref.mode, where
    assert same_array(fast.last_accepted, ref.last_accepted), where
    assert same_array(fast.last_tip, ref.last_tip), where
    assert same_array(fast.hold_position, ref.hold_position), where
    sf, sr = fast.stop_start(), ref.stop_start()
    assert (sf is None) == (sr is None), where
    if sf is not None and sr is not None:
        assert same_array(sf.q, sr.q) and same_array(sf.qd, sr.qd) and same_array(sf.qdd, sr.qdd), where
    ef, er = fast.stop_envelope, ref.stop_envelope
    assert (ef is None) == (er is None), where
    if ef is not None and er is not None:
        assert same_array(ef.lower, er.lower) and same_array(ef.upper, er.upper), where
    assert fast.accepted_count == ref.accepted_count, where
    evf, evr = fast.events(), ref.events()
    assert len(evf) == len(evr) and all(same_event(a, b) for a, b in zip(evf, evr, strict=True)), where


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    start_name=st.sampled_from(sorted(STARTS)),
    box_kind=st.sampled_from(["huge", "huge", "tight", "face through the tip"]),
    face_offset=st.sampled_from([-2e-9, -1e-12, 0.0, 1e-12, 5e-10, 2e-9, 1e-6, 1e-4, 1e-3]),
    axis=st.integers(0, 2),
    tool_speed=st.sampled_from([0.2, 0.2, 0.1, 0.03]),
    w_min=st.sampled_from([0.0, 0.02, 0.02, 0.05]),
    dt=st.sampled_from([0.001, 0.005]),
    seed=st.integers(0, 2**32 - 1),
    a_scale=st.sampled_from([0.05, 0.3, 1.0, 1.02]),
    drift=st.sampled_from([0.05, 0.05, 0.4]),
    p_fault=st.sampled_from([0.0, 0.02, 0.05, 0.15, 0.4]),
    steps=st.integers(20, 120),
)
def test_fast_path_verdicts_equal_the_reference(
    start_name: str,
    box_kind: str,
    face_offset: float,
    axis: int,
    tool_speed: float,
    w_min: float,
    dt: float,
    seed: int,
    a_scale: float,
    drift: float,
    p_fault: float,
    steps: int,
) -> None:
    rng = np.random.default_rng(seed)
    start = STARTS[start_name]
    if box_kind == "huge":
        box = WorkspaceBox.from_corners([-3.0, -3.0, -3.0], [3.0, 3.0, 3.0])
    elif box_kind == "tight":
        box = WorkspaceBox.from_corners(KIN.tip(start) - 0.01, KIN.tip(start) + 0.01)
    else:
        box = box_through(start, axis, face_offset)
    lim = make_limits(box, tool_speed, w_min)
    estop = EStopLatch()
    fast = SetpointSupervisor(URDF, lim, dt=dt, estop=estop, fast_path=True)
    ref = SetpointSupervisor(URDF, lim, dt=dt, estop=estop, fast_path=False)
    bias = rng.uniform(-drift, drift, N)
    now = 500.0
    hist = [start.copy(), start.copy()]  # the last two accepted setpoints (as the fast one sees them)
    stop_rows: list[np.ndarray] = []
    for k in range(steps):
        kind = str(rng.choice(KINDS)) if rng.random() < p_fault else "walk"
        if fast.mode is SupervisorMode.STOPPING and stop_rows and rng.random() < 0.85:
            kind = "stop row"
        elif fast.mode is SupervisorMode.HOLD and rng.random() < 0.15:
            kind = "reset"
        q1, q2 = hist[-1], hist[-2]
        measured = q2.copy()
        received = now - 0.0005
        session = COMMANDING_ACTIVE
        quality = int(rng.choice([2, 3]))  # GOOD, EXCELLENT: commandable
        v_fd = (q1 - q2) / dt
        # random walk in acceleration, biased, with velocity damping (time constant 0.05 s)
        a = (
            JL.a_max
            * a_scale
            * np.clip(bias + rng.uniform(-0.5, 0.5, N) - v_fd / (0.05 * JL.a_max), -1.0, 1.0)
        )
        q: object = 2.0 * q1 - q2 + a * dt * dt
        i = int(rng.integers(N))
        snap: ArmSnapshot | None = None
        if kind == "jump":
            q = q1 + rng.normal(0.0, float(rng.choice([1e-4, 1e-3, 1e-2])), N)
        elif kind == "over acceleration":
            qq = 2.0 * q1 - q2
            qq[i] += float(rng.choice([1.0, -1.0])) * JL.a_max[i] * float(rng.uniform(1.0, 1.5)) * dt * dt
            q = qq
        elif kind in ("nan", "inf"):
            qq = np.array(q, dtype=float)
            qq[i] = math.nan if kind == "nan" else float(rng.choice([math.inf, -math.inf]))
            q = qq
        elif kind == "wrong shape":
            q = np.asarray(q)[: int(rng.integers(0, N))]
        elif kind == "list":
            q = np.asarray(q).tolist()
        elif kind == "text":
            q = "seven joints"
        elif kind == "stale":
            received = now - float(rng.uniform(0.045, 0.2))
        elif kind == "future":
            received = now + float(rng.uniform(0.0005, 0.003))
        elif kind == "no state":
            snap = ArmSnapshot(np.full(N, math.nan), -1, -math.inf, connection_quality=CONNECTION_GOOD)
        elif kind == "session":
            session = int(rng.choice([0, 1, 2, 3, 5]))
        elif kind == "quality":
            quality = int(rng.choice([-1, 0, 1, 4, 7]))  # POOR, FAIR, and values no arm sends (below and above)
        elif kind == "tracking":
            measured = q1 + rng.uniform(-0.03, 0.03, N)
        elif kind == "nan measured":
            measured[i] = math.nan
        elif kind == "estop":
            estop.trigger(EStopSource.ZENOH, "test")
        elif kind == "clock":
            now -= float(rng.uniform(0.0, 0.02))
        elif kind == "repeat":
            q = q1.copy()
        elif kind == "trip":
            v = Violation(ViolationKind.DEADLINE, 11.0, 10.0, None, "test trip")
            fast.trip(v, now)
            ref.trip(v, now)
        elif kind == "on position bound":
            qq = np.array(q1)
            qq[i] = float(rng.choice([JL.upper[i], JL.lower[i]]))
            qq[i] = (
                float(np.nextafter(qq[i], rng.choice([-math.inf, math.inf]))) if rng.random() < 0.5 else qq[i]
            )
            q = qq
        elif kind == "on step bound":
            qq = np.array(q1)
            qq[i] = q1[i] + float(rng.choice([1.0, -1.0])) * float(
                np.nextafter(JL.max_step[i], rng.choice([0.0, 1.0]))
            )
            q = qq
        elif kind == "on velocity bound":
            qq = np.array(q1)
            qq[i] = q1[i] + JL.v_max[i] * dt * float(rng.choice([1.0, -1.0]))
            q = qq
        elif kind == "stop row":
            q = stop_rows.pop(0)
        elif kind == "reset":
            if fast.mode is not SupervisorMode.RUNNING:
                if estop.is_triggered:
                    estop.reset("operator: cleared")
                if fast.mode is SupervisorMode.STOPPING:  # a reset needs the stop held (it refuses STOPPING)
                    fast.enter_hold()
                    ref.enter_hold()
                fast.reset("operator: resumed")
                ref.reset("operator: resumed")
                hist = [q1.copy(), q1.copy()]
                measured = q1.copy()
                q = q1.copy()
        if snap is None:
            snap = ArmSnapshot(measured, session, received, connection_quality=quality)
        phase = f"p{k % 3}"
        fast.set_phase(phase)
        ref.set_phase(phase)
        mode_before = fast.mode
        t_check = math.nan if kind == "nan clock" else now
        vf = fast.check(q, t_check, snap)  # type: ignore[arg-type]
        vr = ref.check(q, t_check, snap)  # type: ignore[arg-type]
        where = f"step {k} ({kind}, {mode_before.value})"
        assert vf.ok == vr.ok, (where, vf.violations, vr.violations)
        assert same_array(vf.q, vr.q), where
        assert vf.mode is vr.mode, where
        assert len(vf.violations) == len(vr.violations), (where, vf.violations, vr.violations)
        assert all(same_violation(a, b) for a, b in zip(vf.violations, vr.violations, strict=True)), where
        assert vf.cautery_allowed == vr.cautery_allowed, where
        assert_same_state(fast, ref, where)
        event(f"{mode_before.value}: {kind} -> {'ok' if vf.ok else 'rejected'}")
        if not vf.ok and mode_before is SupervisorMode.RUNNING and kind == "walk":
            event(f"running walk rejected: {sorted({x.kind.value for x in vf.violations})}")
        if vf.ok and mode_before is not SupervisorMode.HOLD:
            assert vf.q is not None
            hist = [hist[-1], np.array(vf.q)]
        if mode_before is SupervisorMode.RUNNING and fast.mode is SupervisorMode.STOPPING:
            s = fast.stop_start()
            assert s is not None
            stop_rows = list(plan_joint_stop(s.q, s.qd, s.qdd, JL, dt).positions)
        now += dt
    assert ref.fast_accepts == 0
    event(f"fast accepts {min(fast.fast_accepts // 20 * 20, 60)}+")


def test_fast_path_is_taken_on_a_smooth_motion() -> None:
    """The fused pass accepts every setpoint of a smooth motion after the first (which seeds the history)."""
    lim = make_limits(WorkspaceBox.from_corners([-3.0] * 3, [3.0] * 3), 0.1, 0.02)
    for fast_path, expected in ((True, 199), (False, 0)):
        sup = SetpointSupervisor(URDF, lim, dt=0.001, fast_path=fast_path)
        d = np.array([1.0, 0.5, 0.0, 0.3, 0.0, 0.2, 0.1])
        now, meas = 10.0, HOME.copy()
        for k in range(200):
            q = HOME + 0.02 * (1.0 - math.cos(2 * math.pi * 0.5 * (k + 1) * 0.001)) * d
            snap = ArmSnapshot(meas, COMMANDING_ACTIVE, now - 0.0005, connection_quality=CONNECTION_GOOD)
            v = sup.check(q, now, snap)
            assert v.ok and v.violations == ()
            meas = q
            now += 0.001
        assert sup.accepted_count == 200 and sup.fast_accepts == expected


# ------------------------------------------------------------------------- the fused passes alone
def _fused(jl: JointLimits, dt: float) -> FusedRunningCheck:
    lim = make_limits(WorkspaceBox.from_corners([-3.0] * 3, [3.0] * 3), 0.1, 0.02, jl)
    v_limit = np.minimum(jl.v_max, jl.max_step / dt)
    return FusedRunningCheck(
        lim, dt, stop_acceleration(jl), v_limit * (1.0 - SLACK), jl.lower + SLACK, jl.upper - SLACK
    )


SPECIAL = st.sampled_from([math.nan, math.inf, -math.inf])


BOUNDS = ["lo", "hi", "step", "velocity", "tracking"]


@settings(max_examples=600, deadline=None)
@given(
    binding_step=st.booleans(),
    dt=st.sampled_from([0.001, 0.005]),
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([0.2, 0.5, 0.9, 1.0, 1.1, 3.0]),
    special=st.one_of(
        st.none(), st.none(), st.none(), st.tuples(st.integers(0, 3), st.integers(0, N - 1), SPECIAL)
    ),
    snap=st.one_of(
        st.none(), st.tuples(st.integers(0, N - 1), st.sampled_from(BOUNDS), st.booleans(), st.booleans())
    ),
    tracked=st.booleans(),
)
def test_fused_joint_pass_is_the_reference_predicate(
    binding_step: bool,
    dt: float,
    seed: int,
    scale: float,
    special: tuple[int, int, float] | None,
    snap: tuple[int, str, bool, bool] | None,
    tracked: bool,
) -> None:
    """fused.joints(...) is not None exactly when every pure joint check passes and the stop bound holds, and
    then its estimates are the supervisor's numpy expressions bit for bit. Values are also placed exactly on
    a bound (the last float that passes the reference, or the first that fails) with the other checks slack,
    so that each comparison is tested alone."""
    rng = np.random.default_rng(seed)
    jl = JL_STEP if binding_step else JL
    if snap is not None:
        scale = min(scale, 0.2)  # the other joints well inside their limits
    f = _fused(jl, dt)
    q, q1, q2, qm = setpoint_triple(rng, jl, scale, dt)
    mid = 0.5 * (jl.lower + jl.upper)
    if snap is not None:
        j, which, beyond, negative = snap
        sign = -1.0 if negative else 1.0
        if which == "lo":
            q[j] = float(np.nextafter(jl.lower[j], -math.inf)) if beyond else jl.lower[j]
        elif which == "hi":
            q[j] = float(np.nextafter(jl.upper[j], math.inf)) if beyond else jl.upper[j]
        elif which in ("step", "velocity"):
            # |q − q1| (or |q − q1|/dt) on its bound while slowing down gently (0.4·j·dt rad/s²): the velocity
            # estimate and the stop's peak speed then stay below the bound and only that comparison decides
            s = jl.max_step[j] if which == "step" else jl.v_max[j] * dt
            c1 = mid[j] + sign * (s + 0.4 * jl.j_max[j] * dt**3)
            q2[j], q1[j] = mid[j], c1
            if which == "step":
                q[j] = on_edge(lambda x: abs(x - c1), c1 + sign * s, jl.max_step[j], beyond, sign)
            else:
                q[j] = on_edge(lambda x: abs((x - c1) / dt), c1 + sign * s, jl.v_max[j], beyond, sign)
        else:
            c1 = q1[j]
            qm[j] = on_edge(lambda x: abs(c1 - x), c1 + sign * 0.02, 0.02, beyond, sign)
        event(f"on the {which} bound, {'beyond' if beyond else 'inside'}")
    arrays = [q, q1, q2, qm]
    if special is not None:
        arrays[special[0]][special[1]] = special[2]
    got = f.joints(q.tolist(), q1.tolist(), q2.tolist(), qm.tolist() if tracked else None)

    ref_ok = all(
        c is None
        for c in (
            check_joint_positions(q, jl),
            check_joint_velocity(q, q1, dt, jl),
            check_joint_acceleration(q, q1, q2, dt, jl),
            check_step(q, q1, jl),
            check_tracking(q1, qm, 0.02) if tracked else None,
        )
    )
    a_fd = (q - 2.0 * q1 + q2) / (dt * dt)
    v_est = (q - q1) / dt + (0.5 * dt) * a_fd
    a_stop = stop_acceleration(jl)
    v_limit = np.minimum(jl.v_max, jl.max_step / dt)
    bound_ok = bool((np.abs(a_fd) <= a_stop).all())
    if bound_ok:
        peak, exc = brake_bound(v_est, a_fd, a_stop, jl.j_max)
        bound_ok = bool(
            (peak <= v_limit * (1.0 - SLACK)).all()
            & ((q - exc) >= jl.lower + SLACK).all()
            & ((q + exc) <= jl.upper - SLACK).all()
        )
    event(f"reference {'ok' if ref_ok else 'violation'}, bound {'ok' if bound_ok else 'fails'}")
    assert (got is not None) == (ref_ok and bound_ok)
    if got is not None:
        assert np.array(got[0]).tobytes() == v_est.tobytes()
        assert np.array(got[1]).tobytes() == a_fd.tobytes()


@settings(max_examples=500, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    step=st.sampled_from([0.0, 1e-5, 1e-4, 1e-3]),
    offset=st.sampled_from([-1e-3, -1e-8, -2e-9, -1e-12, 0.0, 1e-12, 2e-9, 1e-8, 1e-3, 1e-3, 1e-3]),
    axis=st.integers(0, 2),
    speed_factor=st.sampled_from([2.0, 2.0, 2.0, 1.0, 1.0 + 1e-12, 1.0 + 2e-8, 0.5]),
    w_factor=st.sampled_from([0.5, 0.5, 0.5, 1.0, 1.0 + 1e-12]),
    nan=st.integers(0, 5).map(lambda k: k == 0),
)
def test_fused_cartesian_pass_never_accepts_what_the_reference_refuses(
    seed: int, step: float, offset: float, axis: int, speed_factor: float, w_factor: float, nan: bool
) -> None:
    """fused.cartesian True ⇒ workspace, tool speed and manipulability pass; and beyond 10× the margins the
    fused pass accepts whatever the reference accepts."""
    rng = np.random.default_rng(seed)
    q = HOME + rng.uniform(-0.3, 0.3, N)
    p, w = KIN.tip_and_manipulability(q)
    p1 = p + rng.normal(0.0, 1.0, 3) * step
    c, s = math.cos(0.4), math.sin(0.4)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = rng.uniform(-0.1, 0.1, 3)
    p_frame = T[:3, :3].T @ (p - T[:3, 3])
    lo, hi = p_frame - 0.05, p_frame + 0.05
    hi[axis] = p_frame[axis] + offset
    box = WorkspaceBox.from_corners(lo, hi, T)
    dt = 0.001
    speed = float(np.linalg.norm(p - p1)) / dt
    tool_speed = speed * speed_factor if speed > 0.0 else 1e-3
    w_min = w * w_factor
    lim = make_limits(box, tool_speed, w_min)
    v_limit = np.minimum(JL.v_max, JL.max_step / dt)
    f = FusedRunningCheck(lim, dt, stop_acceleration(JL), v_limit, JL.lower, JL.upper)
    if nan:
        p = p.copy()
        p[axis] = math.nan
    got = f.cartesian(p.tolist(), p1.tolist(), w)
    refs = (
        check_workspace(p, box),
        check_tool_speed(p, p1, dt, tool_speed),
        check_manipulability(w, w_min),
    )
    ref_ok = all(r is None for r in refs)
    if got:
        assert ref_ok, refs
    p_box = box.to_box(p)
    clear = (
        bool(np.all(np.abs(p_box) <= box.half_extents - 10 * WORKSPACE_MARGIN))
        and speed <= tool_speed * (1.0 - 10 * SPEED_MARGIN)
        and w >= w_min
    )
    if ref_ok and clear:
        assert got
    event(f"reference {'ok' if ref_ok else 'violation'}, fused {'ok' if got else 'defers'}")
