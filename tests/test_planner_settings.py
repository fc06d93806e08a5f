"""PlannerSettings validation (Hypothesis): accepted exactly when every field is within its bounds."""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from models.defaults import paper_stack_spec
from models.manifest import Manifest, StackFiles, StackRole, contract_io
from runtime.errors import CauteryRuntimeError
from runtime.planner import (
    ConvergenceSettings,
    GateMode,
    InvalidPlannerSettings,
    PlannerSettings,
    SeedPolicy,
)
from runtime.planner.settings import MAX_HORIZON, MAX_ROLLOUTS, MAX_SCORED_POSITIONS

COUNTS = st.one_of(
    st.none(),
    st.integers(-5, 2 * MAX_ROLLOUTS),
    st.booleans(),
    st.floats(allow_nan=True),
    st.just("200"),
)
REASONS = st.one_of(st.none(), st.just(""), st.just("   "), st.text(min_size=1, max_size=20), st.just(3))
MODES = st.one_of(st.sampled_from(list(GateMode)), st.just("off"), st.just(True))


def _count_ok(v: Any, hi: int) -> bool:
    return v is None or (type(v) is int and 1 <= v <= hi)


@settings(max_examples=400, deadline=None)
@given(rollouts=COUNTS, horizon=COUNTS, gate=MODES, reason=REASONS)
def test_settings_accepted_iff_valid(rollouts: Any, horizon: Any, gate: Any, reason: Any) -> None:
    ok = _count_ok(rollouts, MAX_ROLLOUTS) and _count_ok(horizon, MAX_HORIZON) and isinstance(gate, GateMode)
    if ok:
        if gate is GateMode.OFF:
            ok = isinstance(reason, str) and bool(reason.strip())
        else:
            ok = reason is None
    if ok and rollouts is not None and horizon is not None:
        ok = rollouts * (horizon + 1) <= MAX_SCORED_POSITIONS
    if ok:
        s = PlannerSettings(rollouts=rollouts, horizon=horizon, gate=gate, gate_off_reason=reason)
        assert s.rollouts == rollouts and s.horizon == horizon and s.gate is gate
    else:
        with pytest.raises(InvalidPlannerSettings) as info:
            PlannerSettings(rollouts=rollouts, horizon=horizon, gate=gate, gate_off_reason=reason)
        e = info.value
        assert isinstance(e, CauteryRuntimeError)
        assert e.field in str(e) and "allowed" in str(e)


def _manifest(rollouts: int, horizon: int) -> Manifest:
    spec = paper_stack_spec(data="settings test", tool="tests").model_copy(
        update={"rollouts": rollouts, "horizon": horizon}
    )
    files = {}
    for role in StackRole:
        ins, outs = contract_io(role, 256, 256)
        files[role.value] = {"file": f"{role.value}.onnx", "sha256": "0" * 64, "inputs": ins, "outputs": outs}
    return Manifest.build(spec, StackFiles(**files))


@settings(max_examples=60, deadline=None)
@given(
    m_n=st.integers(1, 1000),
    m_t=st.integers(1, 100),
    n=st.one_of(st.none(), st.integers(1, 1000)),
    t=st.one_of(st.none(), st.integers(1, 100)),
)
def test_resolve_defaults_to_the_manifest(m_n: int, m_t: int, n: int | None, t: int | None) -> None:
    assert PlannerSettings(rollouts=n, horizon=t).resolve(_manifest(m_n, m_t)) == (
        m_n if n is None else n,
        m_t if t is None else t,
    )


def test_resolve_refuses_too_many_positions() -> None:
    with pytest.raises(InvalidPlannerSettings, match="positions"):
        PlannerSettings(rollouts=MAX_ROLLOUTS).resolve(_manifest(200, 999))


@pytest.mark.parametrize(
    ("field", "value"),
    [("seed_policy", "required"), ("convergence", (0.005, 0.001)), ("gate_off_reason", 5)],
)
def test_other_fields_are_typed(field: str, value: object) -> None:
    with pytest.raises(InvalidPlannerSettings, match=field):
        PlannerSettings(**{field: value})  # type: ignore[arg-type]


def test_defaults_are_the_paper_and_the_gate_is_on() -> None:
    s = PlannerSettings()
    assert s.rollouts is None and s.horizon is None  # from the manifest: 200 × 30 in the paper stack
    assert s.gate is GateMode.ENFORCE and s.gate_off_reason is None
    assert s.seed_policy is SeedPolicy.REQUIRED
    assert s.convergence == ConvergenceSettings(0.005, 0.001)
    with pytest.raises(InvalidPlannerSettings, match="gate_off_reason"):
        PlannerSettings(gate=GateMode.OFF)
