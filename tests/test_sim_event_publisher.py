"""Sim events leave a mock node's loop without waiting and reach the wire in order, none dropped."""

from __future__ import annotations

import threading
import time

import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.ros_messages import MsgType, decode
from hardware.zenoh_link import ZenohLink
from hardware.zenoh_session import ZenohEndpoints, open_session
from sim_mock.event_publisher import SimEventPublisher, declare_sim_event_publisher, sim_event_payload
from sim_mock.sim_wire import SimEventKind, SimEventRecord
from tests.conftest import free_port


class SlowSink:
    """A publisher whose put takes ``delay_s`` (a congested BLOCK put); records what it got, in order."""

    def __init__(self, delay_s: float, fail_first: int = 0) -> None:
        self.delay_s = delay_s
        self.fail_first = fail_first
        self.got: list[bytes] = []
        self.threads: set[str] = set()
        self.done = threading.Event()

    def put(self, payload: bytes) -> None:
        self.threads.add(threading.current_thread().name)
        time.sleep(self.delay_s)
        if self.fail_first > 0:
            self.fail_first -= 1
            raise RuntimeError("link closed")
        self.got.append(payload)


def _events(n: int) -> list[SimEventRecord]:
    return [SimEventRecord(SimEventKind.ESU_OUTPUT, f"event {i}", float(i)) for i in range(n)]


def test_publish_never_waits_for_a_slow_put_and_close_flushes_in_order() -> None:
    sink = SlowSink(0.05)
    pub = SimEventPublisher(sink, "test-events")
    t0 = time.perf_counter()
    for i in range(10):
        pub.publish(100.0 + i, _events(1))
    queued = time.perf_counter() - t0
    assert queued < 0.02, f"publish waited {queued * 1e3:.1f} ms for puts of 50 ms each"  # 10 puts: 0.5 s
    assert pub.close(timeout_s=5.0)
    assert sink.threads == {"test-events"}  # not the caller's thread
    msgs = [decode(MsgType.SIM_EVENT, b) for b in sink.got]
    assert [m.header.stamp.sec for m in msgs] == [100 + i for i in range(10)]
    assert pub.sent == 10 and pub.errors == 0


def test_a_failing_put_is_counted_and_the_next_event_still_goes_out() -> None:
    sink = SlowSink(0.0, fail_first=1)
    pub = SimEventPublisher(sink)
    pub.publish(1.0, _events(3))
    assert pub.close()
    assert pub.errors == 1 and "link closed" in pub.last_error and pub.sent == 2
    assert [decode(MsgType.SIM_EVENT, b).detail for b in sink.got] == ["event 1", "event 2"]


@settings(max_examples=50, deadline=None)
@given(
    st.sampled_from(list(SimEventKind)),
    st.text(max_size=80).filter(lambda s: "\x00" not in s),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(0.0, 2.0**31 - 1.0),  # builtin_interfaces/Time.sec is an int32
)
def test_the_payload_round_trips_and_is_finite(kind: SimEventKind, detail: str, value: float, wall: float) -> None:
    m = decode(MsgType.SIM_EVENT, sim_event_payload(wall, SimEventRecord(kind, detail, value)))
    assert m.kind == kind.value and m.detail == detail
    assert m.value == (value if value == value and abs(value) != float("inf") else 0.0)
    assert m.header.stamp.sec == int(wall)


def test_over_zenoh_every_event_arrives_in_order() -> None:
    """A real session pair on loopback: a burst of events queued at once all arrive, in order, from the BLOCK
    publisher the mocks declare (on an idle machine a DROP one might pass too: this checks the sender's order
    and completeness, the congestion control is checked by its value)."""
    port = free_port()
    a = open_session(ZenohEndpoints(listen=(f"tcp/127.0.0.1:{port}",)))
    b = open_session(ZenohEndpoints(connect=(f"tcp/127.0.0.1:{port}",)))
    got: list[str] = []
    sub = b.declare_subscriber(
        "test/sim/events", lambda s: got.append(decode(MsgType.SIM_EVENT, s.payload.to_bytes()).detail)
    )
    link = ZenohLink("test", None, a)
    try:
        sink = declare_sim_event_publisher(link, "test/sim/events")
        assert sink.congestion_control == zenoh.CongestionControl.BLOCK
        # until the subscriber's declaration has reached the publisher's side: polled, not a fixed sleep (a stall
        # of the shared CI machine can delay it past one)
        deadline = time.monotonic() + 10.0
        while not sink.matching_status.matching:
            assert time.monotonic() < deadline, "the subscriber never matched the publisher"
            time.sleep(0.02)
        pub = SimEventPublisher(sink)
        pub.publish(1.0, _events(500))
        assert pub.close(timeout_s=10.0)
        deadline = time.monotonic() + 5.0
        while len(got) < 500 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert got == [f"event {i}" for i in range(500)]
    finally:
        sub.undeclare()
        link.release()
        b.close()  # type: ignore[no-untyped-call]
        a.close()  # type: ignore[no-untyped-call]


def test_close_reports_a_sender_that_does_not_end() -> None:
    sink = SlowSink(1.0)
    pub = SimEventPublisher(sink)
    pub.publish(1.0, _events(1))
    time.sleep(0.05)  # the put is in flight
    assert pub.close(timeout_s=0.1) is False  # the caller learns the sender did not end
    assert pub.close(timeout_s=3.0) is True
