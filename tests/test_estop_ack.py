"""The acknowledged e-stop over real zenoh sessions on loopback: a runtime's latch queryable
(``runtime.estop_acknowledger``) and the sender (``runtime.estop_sender``), with a peer in the middle as the mock
KUKA is. Only a query by name latches; only a runtime's answer counts as delivered."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh

from hardware.ros_messages import MsgType, encode, header, new
from hardware.wire_keys import ProjectTopic, WireKeys
from hardware.zenoh_session import ZenohEndpoints, ZenohMode, open_session
from runtime.estop_acknowledger import latch_query_handler
from runtime.estop_sender import EStopSendError, send_estop
from safety.estop import EStopLatch, EStopSource
from tests.conftest import free_port

KEYS = WireKeys("lbr", "lbr")
LATCH_KEY = KEYS.project(ProjectTopic.ESTOP_LATCH)


@pytest.fixture
def hub() -> Iterator[str]:
    """A peer that listens (the mock KUKA's place); yields its endpoint."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    s = open_session(ZenohEndpoints(listen=(ep,)))
    yield ep
    s.close()


class _Runtime:
    """A peer connected to the hub with the latch queryable, as ``runtime.cell.open_cell`` declares it."""

    def __init__(self, ep: str, name: str) -> None:
        self.latch = EStopLatch()
        self.session = open_session(ZenohEndpoints(connect=(ep,)))
        self.q = self.session.declare_queryable(LATCH_KEY, latch_query_handler(self.latch, LATCH_KEY, name))

    def close(self) -> None:
        self.q.undeclare()
        self.session.close()


def _client(ep: str) -> ZenohEndpoints:
    return ZenohEndpoints(mode=ZenohMode.CLIENT, connect=(ep,))


def _settle(hub: str) -> None:
    """Until the latch queryables declared so far are seen from a client of the hub (where ``send_estop``
    queries from), at most 10 s; then 0.3 s more for the rest of them (matching says only "at least one")."""
    s = open_session(_client(hub))
    try:
        querier = s.declare_querier(LATCH_KEY, target=zenoh.QueryTarget.ALL)
        deadline = time.monotonic() + 10.0
        while not querier.matching_status.matching:
            assert time.monotonic() < deadline, "the latch queryable never reached the hub's clients"
            time.sleep(0.02)
        querier.undeclare()
    finally:
        s.close()
    time.sleep(0.3)


def test_a_runtime_latches_on_the_query_alone_and_answers(hub: str) -> None:
    """No subscriber of the e-stop topic at all: the query is the e-stop, and its answer the acknowledgement."""
    rt = _Runtime(hub, "cell-a")
    try:
        _settle(hub)
        report = send_estop(_client(hub), "lbr", "test: query path", wait_s=2.0)
        assert report.delivered and len(report.acknowledged) == 1, report
        (ack,) = report.acknowledged
        assert ack.startswith("runtime pid ") and "(cell-a): latched: cli: test: query path" in ack, ack
        assert rt.latch.is_triggered
        record = rt.latch.record
        assert record is not None and record.source is EStopSource.ZENOH and record.reason == "cli: test: query path"
        assert report.waited_s < 1.0
    finally:
        rt.close()


def test_two_runtimes_each_answer_once(hub: str) -> None:
    a, b = _Runtime(hub, "cell-a"), _Runtime(hub, "cell-b")
    try:
        _settle(hub)
        report = send_estop(_client(hub), "lbr", "both", wait_s=2.0)
        assert sorted(x.split("(")[1].split(")")[0] for x in report.acknowledged) == ["cell-a", "cell-b"], report
        assert a.latch.is_triggered and b.latch.is_triggered
    finally:
        a.close()
        b.close()


def test_a_query_that_only_matches_the_key_neither_latches_nor_is_answered(hub: str) -> None:
    rt = _Runtime(hub, "cell-a")
    client = open_session(_client(hub))
    try:
        _settle(hub)
        replies = list(client.get("lbr/**", target=zenoh.QueryTarget.ALL, timeout=0.5))
        assert not [r for r in replies if r.ok is not None]
        assert not rt.latch.is_triggered  # a tool listing keys must not e-stop a trial
        # by name, without a payload: an e-stop all the same
        replies = list(client.get(LATCH_KEY, target=zenoh.QueryTarget.ALL, timeout=2.0))
        assert [r for r in replies if r.ok is not None]
        record = rt.latch.record
        assert record is not None and record.reason == "undecodable e-stop query"
    finally:
        client.close()
        rt.close()


def test_an_answer_that_is_not_a_runtimes_is_no_acknowledgement(hub: str) -> None:
    """An echo of the query (or a stored value on the key) decodes as an EStop but latched nothing."""
    s = open_session(ZenohEndpoints(connect=(hub,)))

    def echo(query: Any) -> None:
        with query:
            query.reply(LATCH_KEY, query.payload.to_bytes())

    stored = encode(MsgType.ESTOP, new(MsgType.ESTOP, header=header(0.0), source="storage", reason="latched: old"))

    def storage(query: Any) -> None:
        with query:
            query.reply(LATCH_KEY, stored)

    qs = [s.declare_queryable(LATCH_KEY, echo), s.declare_queryable(LATCH_KEY, storage)]
    try:
        _settle(hub)
        report = send_estop(_client(hub), "lbr", "nobody", wait_s=0.3)
        assert not report.delivered and report.acknowledged == (), report
    finally:
        for q in qs:
            q.undeclare()
        s.close()


def test_bad_arguments_and_an_unreachable_cell_are_estop_send_errors() -> None:
    with pytest.raises(EStopSendError, match="wait_s"):
        send_estop(_client("tcp/127.0.0.1:1"), "lbr", "x", wait_s=float("nan"))
    with pytest.raises(EStopSendError, match="NOT sent: cannot reach the cell"):
        send_estop(_client(f"tcp/127.0.0.1:{free_port()}"), "lbr", "x", wait_s=0.1)
