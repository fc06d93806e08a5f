"""Property tests of the mock cell's pure parts: the mock ESU's output rule, the truth pose decoder and the
mock nodes' config validators (arbitrary input: a value or ``SimError``, nothing else)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from hardware.cautery import CauteryMode
from sim_mock.errors import SimError
from sim_mock.mock_esu import EsuCore, MockEsuConfig, pose_to_matrix
from sim_mock.mock_kuka import MockKukaConfig

TIMEOUT = 0.5

esu_ops = st.lists(
    st.one_of(
        st.tuples(st.just("command"), st.booleans(), st.sampled_from(["cut", "coag", "off", "blend", ""])),
        st.tuples(
            st.just("control"), st.sampled_from(["fault", "rearm", "home", "degrade_link", "nonsense"]), st.just("")
        ),
        st.tuples(st.just("step"), st.just(False), st.just("")),
    ),
    max_size=50,
)


@settings(max_examples=400, deadline=None)
@given(esu_ops, st.lists(st.floats(0.0, 0.8), min_size=50, max_size=50))
def test_property_esu_energised_only_by_a_fresh_valid_enable(
    ops: list[tuple[str, object, str]], gaps: list[float]
) -> None:
    """The output is on only if the newest command asked for cut/coag, it is not older than the watchdog at
    the newest step, and no simulated fault is pending (a FAULT after the last REARM)."""
    esu = EsuCore(MockEsuConfig(command_timeout=TIMEOUT))
    t = 0.0
    last_cmd: tuple[float, bool, str] | None = None
    fault_pending = False
    last_step: float | None = None
    for (kind, a, b), gap in zip(ops, gaps, strict=False):
        t += gap
        if kind == "command":
            esu.command(t, bool(a), b)
            last_cmd = (t, bool(a), b)
        elif kind == "control":
            esu.control(str(a))
            if a == "fault":
                fault_pending = True
            elif a == "rearm":
                fault_pending = False
        else:
            esu.step(t)
            last_step = t
        if esu.enabled:
            assert last_cmd is not None and last_cmd[1] and last_cmd[2] in ("cut", "coag")
            assert esu.mode.value == last_cmd[2]
            assert not fault_pending
            if last_step is not None and last_step >= last_cmd[0]:
                assert last_step - last_cmd[0] <= TIMEOUT
        else:
            assert esu.mode is CauteryMode.OFF


finite = st.floats(-10.0, 10.0)
junk = st.one_of(st.none(), st.text(max_size=3), st.floats(allow_nan=True, allow_infinity=True), st.booleans())


@settings(max_examples=300, deadline=None)
@given(
    st.one_of(st.lists(finite, min_size=3, max_size=3), st.lists(finite, max_size=5), junk),
    st.one_of(st.lists(finite, min_size=4, max_size=4), st.lists(st.floats(), min_size=4, max_size=4), junk),
)
def test_property_pose_decoder_arbitrary(position: object, quat: object) -> None:
    try:
        T = pose_to_matrix(position, quat)  # type: ignore[arg-type]
    except SimError:
        return
    R = T[:3, :3]
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0.0
    assert np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0]) and np.allclose(T[:3, 3], position)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3), st.lists(finite, min_size=3, max_size=3))
def test_property_pose_round_trip(rotvec: list[float], position: list[float]) -> None:
    """matrix → (position, quaternion x y z w) as ``sim_truth_msg`` writes it → ``pose_to_matrix``: identity."""
    R = Rotation.from_rotvec(rotvec)
    T = pose_to_matrix(position, R.as_quat())
    assert np.allclose(T[:3, :3], R.as_matrix(), atol=1e-12) and np.allclose(T[:3, 3], position, atol=0.0)


@settings(max_examples=300, deadline=None)
@given(
    rate=st.one_of(st.floats(0.0, 2000.0), junk),
    timeout=st.one_of(st.floats(0.0, 20.0), junk),
    home=st.one_of(st.lists(st.floats(-3.5, 3.5), min_size=7, max_size=7), st.lists(finite, max_size=8), junk),
    namespace=st.sampled_from(["lbr", "robots/left", "lbr/*", "", "9x"]),
)
def test_property_mock_configs_raise_only_sim_error(
    rate: object, timeout: object, home: object, namespace: str
) -> None:
    for build in (
        lambda: MockKukaConfig(rate_hz=rate, command_timeout=timeout, home=home, namespace=namespace),  # type: ignore[arg-type]
        lambda: MockEsuConfig(rate_hz=rate, status_rate_hz=10.0, command_timeout=timeout, namespace=namespace),  # type: ignore[arg-type]
    ):
        try:
            cfg = build()
        except SimError:
            continue
        assert isinstance(cfg.rate_hz, (int, float)) and math.isfinite(float(cfg.rate_hz))
        assert cfg.prefix is not None
