"""Explicit zenoh sessions: validation, the config really set, loopback pub/sub, mutual TLS."""

from __future__ import annotations

import json
import queue
import subprocess
import time
from pathlib import Path

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from hardware.errors import HardwareError
from hardware.zenoh_session import (
    DROP_WAIT_US,
    TX_QUEUE_REAL_TIME,
    ZenohEndpoints,
    ZenohMode,
    open_session,
    put_blocking,
    zenoh_config,
)
from tests.conftest import free_port


def test_validation() -> None:
    with pytest.raises(HardwareError, match="neither connect nor listen"):
        ZenohEndpoints()
    with pytest.raises(HardwareError, match="not valid"):
        ZenohEndpoints(connect=("127.0.0.1:7447",))
    with pytest.raises(HardwareError, match="tuple of endpoints"):
        ZenohEndpoints(connect="tcp/127.0.0.1:7447")  # type: ignore[arg-type]
    with pytest.raises(HardwareError, match="valid"):
        ZenohEndpoints(mode="router", connect=("tcp/127.0.0.1:7447",))  # type: ignore[arg-type]
    with pytest.raises(HardwareError, match="client mode needs"):
        ZenohEndpoints(mode=ZenohMode.CLIENT, listen=("tcp/127.0.0.1:7447",))
    with pytest.raises(HardwareError, match="need TLS"):
        ZenohEndpoints(connect=("tls/127.0.0.1:7447",))
    with pytest.raises(HardwareError, match="missing"):
        ZenohEndpoints(connect=("tls/127.0.0.1:7447",), tls_root_ca=Path("/nonexistent"))
    assert ZenohEndpoints(mode="client", connect=("tcp/127.0.0.1:1",)).mode == ZenohMode.CLIENT  # type: ignore[arg-type]


def test_config_is_explicit() -> None:
    cfg = zenoh_config(ZenohEndpoints(connect=("tcp/127.0.0.1:7447",)))
    assert json.loads(cfg.get_json("mode")) == "peer"
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(cfg.get_json("listen/endpoints")) == []  # not zenoh's default tcp/[::]:0
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("scouting/gossip/enabled")) is False


def test_a_session_reaches_only_the_endpoints_it_is_given() -> None:
    """Gossip scouting (zenoh's default) would connect the runtime to every peer its bridge knows — here one
    listening on another address — in plain text, past the endpoints the cell config names."""
    bridge_ep = f"tcp/127.0.0.1:{free_port()}"
    bridge = open_session(ZenohEndpoints(listen=(bridge_ep,)))
    try:
        other = open_session(ZenohEndpoints(listen=(f"tcp/127.0.0.2:{free_port()}",), connect=(bridge_ep,)))
        try:
            time.sleep(0.5)
            runtime = open_session(ZenohEndpoints(connect=(bridge_ep,)))
            try:
                deadline = time.monotonic() + 3.0
                while time.monotonic() < deadline and not list(runtime.info.peers_zid()):
                    time.sleep(0.05)
                time.sleep(1.5)  # gossip connects within ~1 s when it is on
                peers = {str(z) for z in runtime.info.peers_zid()}
                assert peers == {str(bridge.info.zid())}, peers
            finally:
                runtime.close()
        finally:
            other.close()
    finally:
        bridge.close()


def test_the_control_streams_queue_and_drop_wait_are_set_on_every_session() -> None:
    # zenoh's defaults (2 entries, 1000 µs) made the loop's command put wait a whole 1 ms period
    defaults = zenoh.Config()
    assert json.loads(defaults.get_json("transport/link/tx/queue/size/real_time")) < TX_QUEUE_REAL_TIME
    wait0 = defaults.get_json("transport/link/tx/queue/congestion_control/drop/wait_before_drop")
    assert json.loads(wait0) > DROP_WAIT_US
    for ep in (ZenohEndpoints(connect=("tcp/127.0.0.1:7447",)), ZenohEndpoints(listen=("tcp/127.0.0.1:7447",))):
        cfg = zenoh_config(ep)
        assert json.loads(cfg.get_json("transport/link/tx/queue/size/real_time")) == TX_QUEUE_REAL_TIME
        wait = cfg.get_json("transport/link/tx/queue/congestion_control/drop/wait_before_drop")
        assert json.loads(wait) == DROP_WAIT_US
        data_q = "transport/link/tx/queue/size/data"  # the rest left at zenoh's
        assert cfg.get_json(data_q) == defaults.get_json(data_q)


def test_a_blocking_put_arrives_with_block_congestion_control_and_real_time_priority() -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    a = open_session(ZenohEndpoints(listen=(ep,)))
    b = open_session(ZenohEndpoints(mode=ZenohMode.CLIENT, connect=(ep,)))
    got: queue.Queue[tuple[bytes, object, object]] = queue.Queue()
    try:
        a.declare_subscriber(
            "test/estop", lambda s: got.put((s.payload.to_bytes(), s.congestion_control, s.priority))
        )
        deadline = time.monotonic() + 3.0
        item = None
        while item is None and time.monotonic() < deadline:
            put_blocking(b, "test/estop", b"stop")
            try:
                item = got.get(timeout=0.1)
            except queue.Empty:
                continue
        assert item is not None
        payload, congestion, priority = item
        assert payload == b"stop"
        assert congestion == zenoh.CongestionControl.BLOCK and priority == zenoh.Priority.REAL_TIME
    finally:
        b.close()
        a.close()


def test_put_blocking_on_a_closed_session_raises_a_hardware_error_naming_the_key() -> None:
    s = open_session(ZenohEndpoints(listen=(f"tcp/127.0.0.1:{free_port()}",)))
    s.close()
    with pytest.raises(HardwareError, match=r"put on 'test/estop' failed") as info:
        put_blocking(s, "test/estop", b"stop")
    assert info.value.__cause__ is not None


def _pubsub(listener: ZenohEndpoints, dialer: ZenohEndpoints, timeout_s: float = 3.0) -> bytes | None:
    a = open_session(listener)
    b = open_session(dialer)
    got: queue.Queue[bytes] = queue.Queue()
    try:
        sub = a.declare_subscriber("test/key", lambda s: got.put(s.payload.to_bytes()))
        pub = b.declare_publisher("test/key")
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            pub.put(b"ping")
            try:
                return got.get(timeout=0.1)
            except queue.Empty:
                continue
        sub.undeclare()
        return None
    finally:
        b.close()
        a.close()


def test_loopback_pub_sub() -> None:
    ep = f"tcp/127.0.0.1:{free_port()}"
    assert (
        _pubsub(ZenohEndpoints(listen=(ep,)), ZenohEndpoints(mode=ZenohMode.CLIENT, connect=(ep,))) == b"ping"
    )


def test_busy_listen_port_raises_hardware_error() -> None:
    ep = ZenohEndpoints(listen=(f"tcp/127.0.0.1:{free_port()}",))
    s = open_session(ep)
    try:
        with pytest.raises(HardwareError, match="failed to open"):
            open_session(ep)
    finally:
        s.close()


def _openssl(*args: str, cwd: Path) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


def _make_ca(d: Path, name: str) -> None:
    _openssl(
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-days",
        "2",
        "-subj",
        f"/CN={name}",
        "-keyout",
        f"{name}.key",
        "-out",
        f"{name}.pem",
        "-addext",
        "basicConstraints=critical,CA:TRUE",
        "-addext",
        "keyUsage=critical,keyCertSign",
        cwd=d,
    )


def _make_leaf(d: Path, ca: str, name: str) -> None:
    _openssl(
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-subj",
        f"/CN={name}",
        "-keyout",
        f"{name}.key",
        "-out",
        f"{name}.csr",
        cwd=d,
    )
    (d / f"{name}.ext").write_text(
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
        "keyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth,clientAuth\n"
    )
    _openssl(
        "x509",
        "-req",
        "-in",
        f"{name}.csr",
        "-CA",
        f"{ca}.pem",
        "-CAkey",
        f"{ca}.key",
        "-CAcreateserial",
        "-days",
        "2",
        "-out",
        f"{name}.pem",
        "-extfile",
        f"{name}.ext",
        cwd=d,
    )


def test_mutual_tls(tmp_path: Path) -> None:
    """Both sides certified by the cell CA talk; a dialer trusting the cell CA but holding a certificate
    of another CA gets nothing (the listener authenticates clients)."""
    _make_ca(tmp_path, "cell_ca")
    _make_ca(tmp_path, "other_ca")
    _make_leaf(tmp_path, "cell_ca", "mock")
    _make_leaf(tmp_path, "cell_ca", "runtime")
    _make_leaf(tmp_path, "other_ca", "intruder")

    def ep(name: str, ca: str, **kw: tuple[str, ...]) -> ZenohEndpoints:
        return ZenohEndpoints(
            tls_root_ca=tmp_path / f"{ca}.pem",
            tls_cert=tmp_path / f"{name}.pem",
            tls_key=tmp_path / f"{name}.key",
            **kw,  # type: ignore[arg-type]
        )

    cfg = zenoh_config(ep("runtime", "cell_ca", connect=("tls/localhost:1",)))
    assert json.loads(cfg.get_json("transport/link/tls/enable_mtls")) is True
    url = f"tls/localhost:{free_port()}"
    assert _pubsub(ep("mock", "cell_ca", listen=(url,)), ep("runtime", "cell_ca", connect=(url,))) == b"ping"
    url = f"tls/localhost:{free_port()}"
    assert (
        _pubsub(ep("mock", "cell_ca", listen=(url,)), ep("intruder", "cell_ca", connect=(url,)), 1.5) is None
    )
    with pytest.raises(HardwareError, match="not tls/ or quic/"):
        ep("runtime", "cell_ca", connect=("tcp/127.0.0.1:1",))


endpoint_like = st.one_of(
    st.builds(
        lambda proto, host, port: f"{proto}/{host}:{port}",
        st.sampled_from(["tcp", "udp", "tls", "quic", "ws", "TCP"]),
        st.sampled_from(["127.0.0.1", "[::1]", "localhost", "", " a"]),
        st.integers(0, 70000),
    ),
    st.text(max_size=12),
    st.integers(),
    st.none(),
)
endpoint_lists = st.one_of(st.lists(endpoint_like, max_size=3).map(tuple), endpoint_like)


@settings(max_examples=300, deadline=None)
@given(
    mode=st.one_of(st.sampled_from(["peer", "client", "router", ""]), st.sampled_from(list(ZenohMode)), st.none()),
    connect=endpoint_lists,
    listen=endpoint_lists,
    multicast=st.one_of(st.booleans(), st.integers(0, 1), st.none()),
)
def test_property_endpoints_validator(mode: object, connect: object, listen: object, multicast: object) -> None:
    """Arbitrary values: a valid ZenohEndpoints whose config carries exactly those endpoints, or
    HardwareError (before the review ``connect=None`` or ``connect=5`` raised TypeError)."""
    try:
        ep = ZenohEndpoints(mode=mode, connect=connect, listen=listen, multicast_scouting=multicast)  # type: ignore[arg-type]
    except HardwareError:
        return
    assert isinstance(ep.mode, ZenohMode) and isinstance(ep.connect, tuple) and isinstance(ep.listen, tuple)
    assert all(isinstance(e, str) and " " not in e and "\n" not in e for e in ep.connect + ep.listen)
    try:
        cfg = zenoh_config(ep)
    except HardwareError:
        return  # zenoh itself refused an endpoint it cannot parse: still the package error
    assert json.loads(cfg.get_json("connect/endpoints")) == list(ep.connect)
    assert json.loads(cfg.get_json("listen/endpoints")) == list(ep.listen)
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is ep.multicast_scouting
