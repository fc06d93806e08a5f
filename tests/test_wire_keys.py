"""Zenoh keys of the wire: zenoh-bridge-ros2dds names (no leading slash), project keys under a prefix."""

from __future__ import annotations

import pytest
import zenoh
from hypothesis import example, given, settings
from hypothesis import strategies as st

from hardware.errors import HardwareError
from hardware.ros_messages import MsgType
from hardware.wire_keys import (
    ProjectTopic,
    WireKeys,
    command_key,
    joint_states_key,
    normalize_namespace,
    project_key,
    state_key,
)


def test_driver_keys_match_the_bridge_naming() -> None:
    # ROS topic /lbr/command/joint_position -> zenoh key lbr/command/joint_position
    assert command_key("/lbr") == "lbr/command/joint_position"
    assert state_key() == "lbr/state"
    assert joint_states_key("robots/left/") == "robots/left/joint_states"


def test_project_keys_under_prefix() -> None:
    assert project_key(ProjectTopic.CAUTERY_COMMAND) == "lbr/cautery/command"
    assert project_key("sim/truth", "cell1") == "cell1/sim/truth"
    keys = WireKeys("lbr", "cell")
    assert keys.state == "lbr/state" and keys.project(ProjectTopic.ESTOP) == "cell/estop"
    assert WireKeys("/lbr/").prefix == "lbr"
    table = WireKeys().all_keys()
    assert table["lbr/state"] == MsgType.LBR_STATE
    assert table["lbr/sim/events"] == MsgType.SIM_EVENT
    assert len(table) == 3 + len(ProjectTopic)
    for key in table:
        zenoh.KeyExpr(key)  # every key is a canonical zenoh key expression


@pytest.mark.parametrize("bad", ["", "/", "lbr//x", "lbr/*", "lbr/**", "1lbr", "lbr$", "a b", "lbr/?x", "#"])
def test_bad_namespaces_are_refused(bad: str) -> None:
    with pytest.raises(HardwareError, match="namespace"):
        normalize_namespace(bad)


def test_unknown_project_topic() -> None:
    with pytest.raises(HardwareError, match="valid"):
        project_key("cautery/cmd")


@given(st.lists(st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,8}", fullmatch=True), min_size=1, max_size=4))
def test_valid_namespaces_give_canonical_keys(segments: list[str]) -> None:
    ns = "/".join(segments)
    assert normalize_namespace("/" + ns + "/") == ns
    assert str(zenoh.KeyExpr(state_key(ns))) == f"{ns}/state"


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.text(alphabet="ab_/1*$?# \n", max_size=12), st.text(max_size=8), st.none(), st.integers()))
@example("lbr\n")  # accepted before the review: keys "lbr\n/state" that nobody publishes on
def test_property_namespace_validator_on_arbitrary_input(ns: object) -> None:
    """Any input: a canonical namespace (idempotent, wildcard-free, no empty segment) or HardwareError."""
    try:
        out = normalize_namespace(ns)  # type: ignore[arg-type]
    except HardwareError:
        return
    assert normalize_namespace(out) == out
    assert out and not out.startswith("/") and not out.endswith("/") and "//" not in out
    assert set(out) <= set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_/")  # "lbr\n": refused
    keys = WireKeys(out)
    assert keys.state == f"{out}/state" and all(k.startswith(out + "/") for k in keys.all_keys())
