"""The shared parts of the zenoh device links: the newest-value cell and the session/entity lifecycle."""

from __future__ import annotations

import threading
import time

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hardware.errors import HardwareError
from hardware.zenoh_link import LatestValue, ZenohLink
from hardware.zenoh_session import ZenohEndpoints, open_session
from tests.conftest import free_port


@given(st.lists(st.tuples(st.booleans(), st.integers(), st.booleans()), max_size=40))
def test_property_latest_value_keeps_the_newest_put_and_counts_refusals(ops: list[tuple[bool, int, bool]]) -> None:
    lv: LatestValue[int] = LatestValue(-1)
    expected, errors = -1, 0
    for is_put, value, replace in ops:
        if is_put:
            lv.put(value)
            expected = value
        else:
            lv.refuse(f"bad {value}", value if replace else None)
            errors += 1
            if replace:
                expected = value
        assert lv.get() == expected
    assert lv.errors == errors
    assert lv.last_error == (f"bad {[v for p, v, _ in ops if not p][-1]}" if errors else "")


def test_wait_first_and_wait_newer() -> None:
    lv: LatestValue[str] = LatestValue()
    assert lv.get() is None and lv.wait_first(0.05) is None and lv.wait_newer(0.05) is None
    lv.refuse("garbage", None)
    assert lv.wait_first(0.05) is None  # a refusal is not a value
    threading.Timer(0.1, lv.put, args=("a",)).start()
    assert lv.wait_first(2.0) == "a"
    assert lv.wait_first(0.0) == "a"  # at once once there is one
    assert lv.wait_newer(0.05) is None  # nothing newer than "a"
    threading.Timer(0.1, lv.put, args=("b",)).start()
    assert lv.wait_newer(2.0) == "b"


def test_link_needs_exactly_one_of_endpoints_and_session() -> None:
    ep = ZenohEndpoints(connect=("tcp/127.0.0.1:1",))
    with pytest.raises(HardwareError, match="TestDev: give exactly one"):
        ZenohLink("TestDev", None, None)
    s = open_session(ZenohEndpoints(listen=(f"tcp/127.0.0.1:{free_port()}",)))
    try:
        with pytest.raises(HardwareError, match="exactly one"):
            ZenohLink("TestDev", ep, s)
    finally:
        s.close()  # type: ignore[no-untyped-call]


def test_link_declares_on_loopback_and_releases_everything() -> None:
    port = free_port()
    peer = open_session(ZenohEndpoints(listen=(f"tcp/127.0.0.1:{port}",)))
    link = ZenohLink("TestDev", ZenohEndpoints(connect=(f"tcp/127.0.0.1:{port}",)), None)
    got: list[bytes] = []
    try:
        link.declare_subscriber("test/link/in", lambda s: got.append(bytes(s.payload.to_bytes())))
        pub = link.declare_publisher("test/link/out")
        echo: list[bytes] = []
        peer_sub = peer.declare_subscriber("test/link/out", lambda s: echo.append(bytes(s.payload.to_bytes())))
        deadline = time.monotonic() + 5.0
        while (not got or not echo) and time.monotonic() < deadline:
            peer.put("test/link/in", b"ping")
            pub.put(b"pong")
            time.sleep(0.05)
        assert got and got[0] == b"ping" and echo and echo[0] == b"pong"
        link.release()
        assert link.session is None
        n = len(got)
        for _ in range(5):
            peer.put("test/link/in", b"late")
            time.sleep(0.05)
        assert len(got) == n  # the subscriber is gone
        link.release()  # idempotent, never raises
        peer_sub.undeclare()
    finally:
        link.release()
        peer.close()  # type: ignore[no-untyped-call]


def test_adopted_session_is_not_closed_by_the_link() -> None:
    s = open_session(ZenohEndpoints(listen=(f"tcp/127.0.0.1:{free_port()}",)))
    try:
        link = ZenohLink("TestDev", None, s)
        link.declare_publisher("test/link/adopted")
        link.release()
        assert not s.is_closed()
        s.put("test/link/adopted", b"still open")  # usable after the link released its entities
    finally:
        s.close()  # type: ignore[no-untyped-call]
