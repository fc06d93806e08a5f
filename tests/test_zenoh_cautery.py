"""The cautery line over real zenoh (loopback): its status decoder, and that no enable outlives a disconnect.

A second session on 127.0.0.1 plays the unit: it listens on the command key (the callback only copies the
payload out) and publishes statuses.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.cautery import CauteryMode, CauteryState
from hardware.cautery_codec import cautery_state_from_status, encode_cautery_status
from hardware.errors import HardwareError, MessageError, NotConnectedError
from hardware.ros_messages import MsgType, decode, encode, header, new
from hardware.wire_keys import ProjectTopic, WireKeys
from hardware.zenoh_cautery import ZenohCautery
from hardware.zenoh_session import ZenohEndpoints, open_session
from tests.conftest import free_port

KEYS = WireKeys("lbr")
CMD_KEY = KEYS.project(ProjectTopic.CAUTERY_COMMAND)
STATUS_KEY = KEYS.project(ProjectTopic.CAUTERY_STATUS)


# ============================================================================ the status decoder
def _status(enabled: bool, mode: str, fault: str = "") -> bytes:
    msg = new(MsgType.CAUTERY_STATUS, header=header(12.5), enabled=enabled, mode=mode, fault=fault)
    return encode(MsgType.CAUTERY_STATUS, msg)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_property_status_decoder_on_arbitrary_bytes(data: bytes) -> None:
    try:
        state = cautery_state_from_status(data, 3.0)
    except MessageError:
        return
    assert isinstance(state, CauteryState) and state.stamp == 3.0
    assert not (state.enabled and state.mode is CauteryMode.OFF)


@settings(max_examples=300, deadline=None)
@given(
    st.booleans(),
    st.sampled_from(["off", "cut", "coag", "CUT", "", "burn"]),
    st.text(max_size=20),
    st.integers(0, 80),
    st.integers(0, 255),
)
def test_property_status_decoder_on_corrupted_statuses(
    enabled: bool, mode: str, fault: str, pos: int, byte: int
) -> None:
    raw = bytearray(_status(enabled, mode, fault))
    raw[pos % len(raw)] = byte
    try:
        state = cautery_state_from_status(bytes(raw), 1.0)
    except MessageError:
        return
    assert state.mode.value in ("off", "cut", "coag") and isinstance(state.enabled, bool)


@settings(max_examples=200, deadline=None)
@given(
    st.booleans(),
    st.sampled_from(list(CauteryMode)),
    st.floats(0.0, 1e6),
    st.text(max_size=30),
    st.floats(0.0, 2.0**31 - 1.0),
)
def test_property_status_round_trip(enabled: bool, mode: CauteryMode, stamp: float, fault: str, wall: float) -> None:
    if enabled and mode is CauteryMode.OFF:
        with pytest.raises(HardwareError, match="contradictory"):
            CauteryState(enabled, mode, stamp, fault)
        with pytest.raises(MessageError, match="contradictory"):
            cautery_state_from_status(_status(True, "off"), stamp)
        return
    state = CauteryState(enabled, mode, stamp, fault)
    assert cautery_state_from_status(encode_cautery_status(state, wall), stamp) == state


def test_status_refusals_name_the_field() -> None:
    with pytest.raises(MessageError, match=r"CauteryStatus.mode: 'burn' is not valid; valid: \['off', 'cut', 'coag'\]"):
        cautery_state_from_status(_status(True, "burn"), 1.0)
    with pytest.raises(MessageError, match="CauteryStatus"):
        cautery_state_from_status(_status(False, "off"), float("nan"))
    with pytest.raises(MessageError, match="12 bytes"):
        cautery_state_from_status(b"\x00\x01\x00\x00" + bytes(8), 1.0)


# ============================================================================ over zenoh
@dataclass
class Unit:
    """The unit's side of the wire: received commands (enable, mode, seq) and a status publisher."""

    session: zenoh.Session
    endpoint: str
    commands: queue.Queue[tuple[bool, str, int]]

    def last_command(self, settle: float = 0.3) -> tuple[bool, str, int]:
        """The newest command once nothing new arrived for ``settle`` [s] (at most 5 s)."""
        last: tuple[bool, str, int] | None = None
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            try:
                last = self.commands.get(timeout=settle)
            except queue.Empty:
                break
        assert last is not None, "no command received"
        return last


@pytest.fixture
def unit() -> Iterator[Unit]:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    session = open_session(ZenohEndpoints(listen=(endpoint,)))
    raw: queue.Queue[bytes] = queue.Queue()
    sub = session.declare_subscriber(CMD_KEY, lambda s: raw.put(bytes(s.payload.to_bytes())))  # copy out only
    decoded: queue.Queue[tuple[bool, str, int]] = queue.Queue()
    stop = threading.Event()

    def decoder() -> None:  # decoding off the callback thread
        while not stop.is_set():
            try:
                data = raw.get(timeout=0.05)
            except queue.Empty:
                continue
            m = decode(MsgType.CAUTERY_COMMAND, data)
            decoded.put((bool(m.enable), str(m.mode), int(m.seq)))

    th = threading.Thread(target=decoder, daemon=True)
    th.start()
    try:
        yield Unit(session, endpoint, decoded)
    finally:
        stop.set()
        th.join(2.0)
        sub.undeclare()
        session.close()  # type: ignore[no-untyped-call]


def _wait_for_link(cautery: ZenohCautery, u: Unit) -> None:
    """Until the unit hears the link's commands (the session connects in the background)."""
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        cautery.disable()
        try:
            u.commands.get(timeout=0.1)
            return
        except queue.Empty:
            continue
    raise AssertionError("the cautery link never reached the unit")


def test_enable_after_disconnect_is_refused_and_the_last_command_is_off(unit: Unit) -> None:
    cautery = ZenohCautery(ZenohEndpoints(connect=(unit.endpoint,)))
    with pytest.raises(NotConnectedError):
        cautery.enable()
    cautery.connect()
    try:
        _wait_for_link(cautery, unit)
        cautery.enable(CauteryMode.COAG)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            enable, mode, _ = unit.commands.get(timeout=5.0)
            if enable:
                assert mode == "coag"
                break
        else:
            raise AssertionError("the enable never arrived")
        with pytest.raises(HardwareError, match="valid"):
            cautery.enable("burn")  # type: ignore[arg-type]
        with pytest.raises(HardwareError, match="use disable"):
            cautery.enable(CauteryMode.OFF)
    finally:
        cautery.disconnect()
    assert unit.last_command()[:2] == (False, "off")
    with pytest.raises(NotConnectedError):
        cautery.enable()


def _renew_until_refused(cautery: ZenohCautery, go: threading.Event, refused: threading.Event) -> None:
    """A control loop renewing the enable lease as fast as it can until the link refuses."""
    go.wait()
    while True:
        try:
            cautery.enable(CauteryMode.CUT)
        except NotConnectedError:
            refused.set()
            return


def test_an_enable_racing_disconnect_never_outlives_it(unit: Unit) -> None:
    """Before the fix, ``disconnect`` published its off request and only then marked the link down: an
    ``enable`` from the control thread in between went out last, leaving the unit energised until its own
    watchdog fired."""
    port_session = open_session(ZenohEndpoints(connect=(unit.endpoint,)))
    try:
        for trial in range(12):
            cautery = ZenohCautery(session=port_session)
            cautery.connect()
            _wait_for_link(cautery, unit)
            go = threading.Event()
            refused = threading.Event()
            th = threading.Thread(target=_renew_until_refused, args=(cautery, go, refused))
            th.start()
            go.set()
            time.sleep(0.01 + 0.003 * trial)  # the loop is busy renewing
            cautery.disconnect()
            th.join(5.0)
            assert refused.is_set() and not th.is_alive()
            assert unit.last_command()[:2] == (False, "off"), f"trial {trial}: energised after disconnect"
    finally:
        port_session.close()  # type: ignore[no-untyped-call]


def test_invalid_status_is_counted_and_reported_as_a_fault(unit: Unit) -> None:
    cautery = ZenohCautery(ZenohEndpoints(connect=(unit.endpoint,)))
    cautery.connect()
    try:
        _wait_for_link(cautery, unit)
        pub = unit.session.declare_publisher(STATUS_KEY)
        deadline = time.monotonic() + 5.0
        while cautery.status_errors == 0 and time.monotonic() < deadline:
            pub.put(b"\x00\x01\x00\x00garbage")
            time.sleep(0.05)
        assert cautery.status_errors >= 1
        st = cautery.state()
        assert not st.enabled and st.fault.startswith("invalid status")
        good = CauteryState(True, CauteryMode.CUT, 0.0, "")
        while time.monotonic() < deadline:
            pub.put(encode_cautery_status(good, time.time()))
            try:
                got = cautery.wait_for_state(0.2)
            except HardwareError:
                continue
            if got.enabled:
                break
        got = cautery.state()
        assert got.enabled and got.mode is CauteryMode.CUT and got.fault == "" and got.stamp > 0.0
        pub.undeclare()
    finally:
        cautery.disconnect()


@settings(max_examples=100, deadline=None)
@given(st.one_of(st.floats(allow_nan=True), st.text(max_size=4), st.none(), st.booleans()), st.floats(-1.0, 2.0))
def test_property_link_parameters(keepalive: object, lease: float) -> None:
    try:
        c = ZenohCautery(ZenohEndpoints(connect=("tcp/127.0.0.1:1",)), keepalive_s=keepalive, lease_s=lease)  # type: ignore[arg-type]
    except HardwareError as e:
        assert "keepalive_s" in str(e) or "lease_s" in str(e)
        return
    assert 0.0 < c.keepalive_s <= 0.25 and c.keepalive_s <= c.lease_s <= 1.0


def test_a_connect_whose_first_publish_fails_leaves_nothing_running(
    unit: Unit, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The first (off) command cannot be published: connect raises the link's own error, and neither the
    keep-alive thread nor the session it opened is left behind (a failed ``__enter__`` has no ``__exit__``)."""
    first = ZenohCautery._publish_current

    def failing(self: ZenohCautery, wait: bool, repeat: bool = False) -> None:
        if wait and not repeat:
            raise zenoh.ZError("publisher gone (test)")
        first(self, wait, repeat)

    monkeypatch.setattr(ZenohCautery, "_publish_current", failing)
    cautery = ZenohCautery(ZenohEndpoints(connect=(unit.endpoint,)))
    with pytest.raises(HardwareError, match="first \\(off\\) command"):
        cautery.connect()
    assert not cautery.is_connected
    time.sleep(0.05)
    assert not [t for t in threading.enumerate() if t.name == "cautery-keepalive" and t.is_alive()]
