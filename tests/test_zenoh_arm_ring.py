"""ZenohArm reads its state from a ring on the reader's thread: no Python runs when a state arrives.

Over real zenoh sessions on loopback: a publisher session listens, the arm's own session connects to it, and
the test publishes ``LBRState`` payloads as the bridge (or the mock KUKA) would.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy as np
import pytest
import zenoh

from hardware import zenoh_arm
from hardware.errors import DeviceTimeoutError, HardwareError
from hardware.zenoh_arm import STATE_RING_CAPACITY, ZenohArm
from hardware.zenoh_link import ZenohLink
from hardware.zenoh_session import ZenohEndpoints, open_session
from tests.conftest import free_port
from tests.lbr_state_builders import lbr_state_bytes

Q0 = np.array([0.1, 0.5, 0.0, -1.2, 0.0, 0.9, 0.0])


def state_bytes(index: int, q: np.ndarray | None = None) -> bytes:
    """A valid LBRState (commanding) whose ``time_stamp_nano_sec`` is ``index`` and joint 7 is ``index`` mrad."""
    joints = (Q0 if q is None else q).copy()
    joints[6] = index * 1e-3
    return lbr_state_bytes(
        sample_time=0.001,
        modes=(4, 3, 0, 0, 0, 0, 0, 0),
        sec=1,
        nanosec=index,
        measured=joints,
        ipo=joints,
        tracking=1.0,
    )


def index_of(state: zenoh_arm.ArmState | None) -> int:
    return -1 if state is None else round((state.stamp - 1.0) * 1e9)


def until(predicate: Callable[[], bool], timeout_s: float = 3.0) -> bool:
    """Poll ``predicate`` every 2 ms until it holds (True) or ``timeout_s`` passes (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.002)
    return predicate()


class Wire:
    """A listening publisher session and a ZenohArm on its own session connected to it."""

    def __init__(self) -> None:
        port = free_port()
        self.session = open_session(ZenohEndpoints(listen=(f"tcp/127.0.0.1:{port}",)))
        self.pub = self.session.declare_publisher("lbr/state", congestion_control=zenoh.CongestionControl.BLOCK)
        self.arm = ZenohArm(endpoints=ZenohEndpoints(connect=(f"tcp/127.0.0.1:{port}",)), connect_timeout_s=0.0)
        self.arm.connect()
        self.sent = 0
        self._probes: list[zenoh.Subscriber[None]] = []

    def put(self, payload: bytes | None = None) -> int:
        self.sent += 1
        self.pub.put(state_bytes(self.sent) if payload is None else payload)
        return self.sent

    def linked(self, timeout_s: float = 10.0) -> None:
        """Publish until the arm reads a state (the two sessions have found each other)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.put()
            time.sleep(0.01)
            if self.arm.latest_state() is not None:
                time.sleep(0.05)
                self.arm.latest_state()  # empty the ring
                return
        raise AssertionError("the arm never read a state over loopback")

    def arrivals_at_the_arm(self) -> list[bytes]:
        """The ``lbr/state`` payloads the arm's own session receives from now on, seen by a second (callback)
        subscriber beside the arm's ring: a test can wait for a delivery without reading the ring (a read
        empties it and moves the receive-time bound)."""
        session = self.arm._link.session
        assert session is not None
        got: list[bytes] = []
        self._probes.append(session.declare_subscriber("lbr/state", lambda s: got.append(s.payload.to_bytes())))
        return got

    def delivered(self, got: list[bytes], payload: bytes, timeout_s: float = 5.0) -> None:
        """Until ``payload`` is the newest of ``got`` (:meth:`arrivals_at_the_arm`): in the arm's ring too. A
        poll with a generous deadline, not a fixed sleep: a stall of the shared CI machine (100-300 ms) can
        delay a delivery over loopback past any short sleep."""
        assert until(lambda: bool(got) and got[-1] == payload, timeout_s), f"not delivered within {timeout_s} s"
        time.sleep(0.2)  # the ring is filled in the same dispatch as the probe, maybe just after it (a margin)

    def close(self) -> None:
        for probe in self._probes:
            probe.undeclare()
        self.arm.disconnect()
        self.pub.undeclare()
        self.session.close()  # type: ignore[no-untyped-call]


@pytest.fixture
def wire() -> Iterator[Wire]:
    w = Wire()
    try:
        w.linked()
        yield w
    finally:
        w.close()


@contextmanager
def streaming(wire: Wire, period_s: float) -> Iterator[None]:
    """Publish a state (``wire.put()``) every ``period_s`` [s] on a background thread while the block runs;
    the thread is stopped and joined when the block ends, however it ends."""
    stop = threading.Event()

    def publish() -> None:
        while not stop.is_set():
            wire.put()
            time.sleep(period_s)

    t = threading.Thread(target=publish, daemon=True)
    t.start()
    try:
        yield
    finally:
        stop.set()
        t.join()


def test_states_are_decoded_on_the_readers_thread_only_when_it_reads(
    wire: Wire, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A zenoh callback would decode each state on its own thread as it arrives (and take the interpreter
    from the control loop to do it): here nothing is decoded until the reader reads, on the reader's thread."""
    decoded_on: list[int] = []
    decode = zenoh_arm.arm_state_from_cdr

    def recording(data: bytes, received: float) -> zenoh_arm.ArmState | None:
        decoded_on.append(threading.get_ident())
        return decode(data, received)

    monkeypatch.setattr(zenoh_arm, "arm_state_from_cdr", recording)
    for _ in range(5):
        last = wire.put()
        time.sleep(0.002)
    time.sleep(0.1)
    assert decoded_on == []  # five states arrived, none decoded yet
    assert until(lambda: index_of(wire.arm.latest_state()) == last)
    assert decoded_on and set(decoded_on) == {threading.get_ident()}


def test_received_is_the_previous_read_never_later_than_the_arrival(wire: Wire) -> None:
    arm = wire.arm
    got = wire.arrivals_at_the_arm()
    before = time.monotonic()
    arm.latest_state()  # a read: the ring is empty after it
    after = time.monotonic()
    time.sleep(0.05)
    t_put = time.monotonic()
    sent = wire.put()
    wire.delivered(got, state_bytes(sent))  # not read: reading would move the bound
    state = arm.latest_state()
    assert state is not None and index_of(state) == sent
    # it arrived after t_put; all the reader knows is that it came after its previous read
    assert before <= state.received <= after < t_put


def test_wait_for_state_returns_a_state_that_arrived_after_the_call(wire: Wire) -> None:
    with streaming(wire, period_s=0.001):
        time.sleep(0.05)
        for _ in range(20):
            old = wire.arm.latest_state()
            t_call = time.monotonic()
            state = wire.arm.wait_for_state(1.0)
            assert state.received >= t_call
            assert old is not None and index_of(state) > index_of(old)
    time.sleep(0.05)
    wire.arm.latest_state()
    t0 = time.monotonic()
    with pytest.raises(DeviceTimeoutError, match="no new state on 'lbr/state' within 0.200 s"):
        wire.arm.wait_for_state(0.2)  # nothing arrives any more
    assert 0.2 <= time.monotonic() - t0 < 1.0


def test_a_full_ring_yields_its_newest_state(wire: Wire) -> None:
    for _ in range(3 * STATE_RING_CAPACITY + 5):
        last = wire.put()
    assert until(lambda: index_of(wire.arm.latest_state()) == last)
    assert wire.arm.decode_errors == 0


def test_invalid_states_are_counted_and_never_replace_the_good_one(wire: Wire) -> None:
    good = wire.put()
    assert until(lambda: index_of(wire.arm.latest_state()) == good)
    state = wire.arm.latest_state()
    q_nan = Q0.copy()
    q_nan[2] = np.nan
    wire.put(state_bytes(99, q_nan))  # the fixed layout, a NaN joint
    assert until(lambda: wire.arm.latest_state() is state and wire.arm.decode_errors == 1)
    assert "must be finite" in wire.arm.last_decode_error
    wire.put(b"\x00\x01\x00\x00garbage")  # not an LBRState at all
    assert until(lambda: wire.arm.latest_state() is state and wire.arm.decode_errors == 2)
    assert wire.arm.last_decode_error  # the garbage's reason, kept
    time.sleep(0.05)
    assert wire.arm.latest_state() is state  # the good state stays, with its old receive time: it goes stale


def test_a_read_never_waits_for_another_threads_read(wire: Wire, monkeypatch: pytest.MonkeyPatch) -> None:
    """The control loop's read must not wait behind a slow reader on another thread: it gets the stored state."""
    known = wire.arm.latest_state()
    assert known is not None
    decode = zenoh_arm.arm_state_from_cdr
    inside, done = threading.Event(), threading.Event()  # the other thread's slow decode started, ended

    def slow(data: bytes, received: float) -> zenoh_arm.ArmState | None:
        inside.set()
        time.sleep(0.5)
        done.set()
        return decode(data, received)

    monkeypatch.setattr(zenoh_arm, "arm_state_from_cdr", slow)
    got = wire.arrivals_at_the_arm()
    sent = wire.put()
    wire.delivered(got, state_bytes(sent))  # in the ring, for the other thread's read to find
    other = threading.Thread(target=wire.arm.latest_state)
    other.start()
    try:
        assert inside.wait(2.0)
        t = time.perf_counter()
        assert wire.arm.latest_state() is known  # the other thread holds the ring: the stored state, at once
        assert not done.is_set()  # returned while the other thread's read was still inside its slow decode
        # well below the 0.5 s slow decode; the margin is for a stall of the shared CI machine
        assert time.perf_counter() - t < 0.15
    finally:
        other.join()
    assert index_of(wire.arm.latest_state()) == sent  # the slow reader stored what it read


def test_reading_after_disconnect_returns_the_last_state_and_raises_nothing(wire: Wire) -> None:
    sent = wire.put()
    assert until(lambda: index_of(wire.arm.latest_state()) == sent, 5.0)  # polled: a stall may delay delivery
    state = wire.arm.latest_state()
    assert index_of(state) == sent
    wire.arm.disconnect()
    wire.put()
    assert wire.arm.latest_state() is state


@pytest.mark.parametrize("capacity", [0, -1, 1.5, True, "8"])
def test_a_polled_subscriber_needs_a_whole_positive_capacity(capacity: object) -> None:
    s = open_session(ZenohEndpoints(listen=(f"tcp/127.0.0.1:{free_port()}",)))
    link = ZenohLink("TestDev", None, s)
    try:
        with pytest.raises(HardwareError, match=r"TestDev: a polled subscriber's capacity must be an integer >= 1"):
            link.declare_polled_subscriber("a/b", capacity)  # type: ignore[arg-type]
    finally:
        link.release()
        s.close()  # type: ignore[no-untyped-call]


def test_a_read_takes_only_the_newest_state(wire: Wire) -> None:
    """The ring keeps one state: a bad one replaced by a newer good one before a read is never decoded (not
    counted); a bad newest one is counted and the stored state stays (it goes stale)."""
    got = wire.arrivals_at_the_arm()
    wire.put(b"\x00\x01\x00\x00garbage")
    good = wire.put()
    wire.delivered(got, state_bytes(good))  # both delivered (in order, one publisher), nothing read
    state = wire.arm.latest_state()
    assert index_of(state) == good
    assert wire.arm.decode_errors == 0
    wire.put()
    wire.put(b"\x00\x01\x00\x00garbage")
    wire.delivered(got, b"\x00\x01\x00\x00garbage")
    assert wire.arm.latest_state() is state
    assert wire.arm.decode_errors == 1


def test_a_waiter_beside_a_reading_loop_gets_fresh_states_and_stamps_never_go_back(wire: Wire) -> None:
    """The control loop reads every 1 ms while other threads wait for states (the executor, the calibration
    routines): each waiter's state arrived after its call, and the loop never sees a receive time go back."""
    stop = threading.Event()
    seen: list[float] = []

    def loop() -> None:
        while not stop.is_set():
            state = wire.arm.latest_state()
            if state is not None:
                seen.append(state.received)
            time.sleep(0.001)

    reader = threading.Thread(target=loop, daemon=True)
    with streaming(wire, period_s=0.001):
        reader.start()
        try:
            time.sleep(0.05)
            for _ in range(30):
                t_call = time.monotonic()
                assert wire.arm.wait_for_state(1.0).received >= t_call
        finally:
            stop.set()
            reader.join()
    assert len(seen) > 50
    assert all(b >= a for a, b in zip(seen, seen[1:], strict=False))


def test_a_reconnected_arm_waits_for_a_state_of_the_new_connection(wire: Wire) -> None:
    """connect() returns a state received after it subscribed, not the one kept from before the disconnect."""
    wire.put()
    assert until(lambda: wire.arm.latest_state() is not None)
    old = wire.arm.latest_state()
    wire.arm.disconnect()
    with streaming(wire, period_s=0.002):
        wire.arm.connect_timeout_s = 5.0
        t_connect = time.monotonic()
        wire.arm.connect()
        state = wire.arm.latest_state()
        assert state is not None and state is not old and state.received >= t_connect


def test_a_bad_setpoint_is_refused_and_nothing_is_published(wire: Wire) -> None:
    """``send_joint_position`` refuses (MessageError, naming the value) what is not 7 finite numbers, before
    anything reaches the wire; a good setpoint still goes out, byte for byte the encoder's."""
    from hardware.errors import MessageError
    from hardware.lbr_codec import encode_joint_position_command

    got: list[bytes] = []
    sub = wire.session.declare_subscriber(wire.arm.keys.command, lambda s: got.append(bytes(s.payload.to_bytes())))
    try:
        wire.linked()
        for bad in ("abc", [0.0] * 6, [0.0] * 6 + [float("nan")], [[0.0] * 7], [0.0] * 6 + [float("inf")]):
            with pytest.raises(MessageError, match="7 finite values"):
                wire.arm.send_joint_position(bad)  # type: ignore[arg-type]
        # the good one goes out after them: by the time it arrives, anything sent before it would have too
        wire.arm.send_joint_position(Q0)
        assert until(lambda: len(got) >= 1)
        time.sleep(0.05)
        assert got == [encode_joint_position_command(Q0)]
    finally:
        sub.undeclare()
