"""One commander per arm (hardware.command_claim): real zenoh sessions on loopback, real liveliness tokens.

helper-60 started two ``cautery move`` on one mock arm: both streamed (95 and 24 setpoints) until the mock's
velocity guard tripped. A runtime now claims the arm before it may command it; a second claim is refused
while the first is alive, two at the same instant are never both granted, and a claim dies with its session.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest

from hardware.command_claim import CommandClaim, CommandClaimedError
from hardware.errors import HardwareError
from hardware.wire_keys import WireKeys
from hardware.zenoh_session import ZenohEndpoints, ZenohMode, open_session
from tests.conftest import free_port

KEY = WireKeys("lbr").commanders


@pytest.fixture
def sessions() -> Iterator[list[Any]]:
    """As a cell's: [the arm's node (a peer listening, as the mock), runtime A's and runtime B's peer sessions
    connected to it, and a client of it for each runtime's question]."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    node = open_session(ZenohEndpoints(listen=(endpoint,)))
    peers = [open_session(ZenohEndpoints(connect=(endpoint,))) for _ in range(2)]
    clients = [open_session(ZenohEndpoints(mode=ZenohMode.CLIENT, connect=(endpoint,))) for _ in range(2)]
    yield [node, *peers, *clients]
    for s in (node, *peers, *clients):
        s.close()


def claim(sessions: list[Any], i: int, **kw: Any) -> CommandClaim:
    """Runtime ``i``'s (1 or 2) claim: its token on its peer session, its question on its client."""
    return CommandClaim(sessions[i], KEY, query_session=sessions[i + 2], **kw)


def test_a_second_claim_is_refused_while_the_first_is_held_and_taken_once_it_is_released(
    sessions: list[Any],
) -> None:
    a, b = claim(sessions, 1), claim(sessions, 2)
    a.claim()
    assert a.held and a.key.startswith(KEY + "/")
    with pytest.raises(CommandClaimedError, match=r"another runtime is commanding the arm 'lbr'") as e:
        b.claim()
    assert e.value.holders == [a.key] and not b.held and "nothing was sent" in str(e.value)
    assert b.others() == [a.key]  # the refused claim withdrew its own token
    a.release()
    a.release()  # idempotent
    b.claim()
    assert b.held and a.others() == [b.key]
    b.release()


def test_a_claim_dies_with_its_session(sessions: list[Any]) -> None:
    """A runtime killed while it holds the claim (its session gone): the next one is not blocked by it."""
    a = claim(sessions, 1)
    a.claim()
    b = claim(sessions, 2, timeout_s=1.0)
    assert b.others() == [a.key]
    sessions[1].close()
    deadline = time.monotonic() + 10.0
    while b.others() and time.monotonic() < deadline:  # zenoh withdraws the dead session's token
        time.sleep(0.05)
    b.claim()
    assert b.held
    b.release()


def test_an_answer_that_does_not_list_the_claims_own_token_is_refused(sessions: list[Any]) -> None:
    """Asked where the tokens cannot be seen (here: a session of a network of its own), no other holder is
    proof of nothing: the claim is refused, not granted on an empty answer."""
    alone = open_session(ZenohEndpoints(listen=(f"tcp/127.0.0.1:{free_port()}",)))
    try:
        c = CommandClaim(sessions[1], KEY, query_session=alone)
        with pytest.raises(HardwareError, match="did not list this claim's own token") as e:
            c.claim()
        assert not isinstance(e.value, CommandClaimedError) and not c.held
        assert claim(sessions, 2).others() == []  # its token withdrawn
    finally:
        alone.close()


def test_a_token_that_appears_and_stays_while_the_claim_is_held_is_reported(sessions: list[Any]) -> None:
    """A runtime stalled past zenoh's lease loses its token; another claims; both come back. The holder's
    watch reports the other token once it has stayed ``confirm_s`` (the cell latches its e-stop on it) — but
    not a second runtime's claim attempt, refused because this one holds the arm (its token withdrawn at once):
    that must not stop the runtime it was refused for."""
    seen: list[str] = []
    got = threading.Event()

    def conflict(key: str) -> None:
        seen.append(key)
        got.set()

    a = CommandClaim(sessions[1], KEY, query_session=sessions[3], confirm_s=1.0, on_conflict=conflict)
    a.claim()
    with pytest.raises(CommandClaimedError):
        claim(sessions, 2).claim()  # refused: its token came and went
    time.sleep(1.5)
    assert seen == [] and not got.is_set()
    intruder = sessions[2].liveliness().declare_token(f"{KEY}/pid1-elsewhere-00000000")  # and stays
    try:
        assert got.wait(5.0), "the other token was not reported"
        assert seen == [f"{KEY}/pid1-elsewhere-00000000"] and a.conflicts == tuple(seen)
    finally:
        intruder.undeclare()
    a.release()
    late = sessions[2].liveliness().declare_token(f"{KEY}/pid2-elsewhere-00000000")
    time.sleep(1.5)
    late.undeclare()
    assert seen == [f"{KEY}/pid1-elsewhere-00000000"]  # released: no longer watching


def test_the_confirmation_outlasts_a_refused_claims_token(sessions: list[Any]) -> None:
    with pytest.raises(HardwareError, match=r"confirm_s must be a finite number in \(0.7, 60.0\] s"):
        CommandClaim(sessions[1], KEY, confirm_s=0.7)


def _race(claims: list[CommandClaim]) -> list[bool]:
    """Both claims at once (a barrier): which were granted."""
    go = threading.Barrier(len(claims))
    granted = [False] * len(claims)

    def run(i: int) -> None:
        go.wait()
        try:
            claims[i].claim()
            granted[i] = True
        except CommandClaimedError:
            pass

    threads = [threading.Thread(target=run, args=(i,)) for i in range(len(claims))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(5.0)
    return granted


def test_claims_made_at_the_same_instant_are_never_both_granted(sessions: list[Any]) -> None:
    for _ in range(10):
        claims = [claim(sessions, 1), claim(sessions, 2)]
        granted = _race(claims)
        assert granted.count(True) <= 1, granted  # never both (both refused is allowed: no motion on doubt)
        for c in claims:
            c.release()


def test_a_claim_on_a_closed_session_fails_closed(sessions: list[Any]) -> None:
    c = claim(sessions, 2)
    sessions[2].close()
    with pytest.raises(HardwareError, match="command claim|commanders"):
        c.claim()
    assert not c.held


@pytest.mark.parametrize("bad", [0.0, -1.0, 11.0, True, "1", float("nan")])
def test_the_query_timeout_and_the_settle_time_are_validated(sessions: list[Any], bad: object) -> None:
    with pytest.raises(HardwareError, match=r"timeout_s must be a finite number in \(0.0, 10.0\] s, got"):
        CommandClaim(sessions[0], KEY, timeout_s=bad)  # type: ignore[arg-type]
    if bad != 0.0:
        with pytest.raises(HardwareError, match=r"settle_s must be a finite number in \[0.0, 1.0\] s, got"):
            CommandClaim(sessions[0], KEY, settle_s=bad)  # type: ignore[arg-type]


def test_peers_of_one_node_do_not_see_each_others_tokens_by_their_own_session(sessions: list[Any]) -> None:
    """Why the question goes through a client: asked on runtime B's own peer session, A's token is not seen
    (the node does not forward a peer's query to its other peers) — were the claim asked there, both moved."""
    a = claim(sessions, 1)
    a.claim()
    assert CommandClaim(sessions[2], KEY).others() == []  # the peer's own view: blind to A
    assert claim(sessions, 2).others() == [a.key]  # through the client: seen
    a.release()

