"""Raising the e-stop from a node of its own: ``cautery estop`` in another terminal, or any script.

The runtime of a trial (and ``cautery move``) subscribes ``<prefix>/estop``; a message there latches its
e-stop (cautery off first, then a jerk-limited stop, then hold; see ``safety.estop``). This sender opens a
*client* session to the cell's endpoints — on the real cell the zenoh bridge (a router), in the mock cell
the mock KUKA process (a peer) — and publishes an ``EStop`` message there with ``BLOCK`` congestion control at
real-time priority. A client, not a peer: the node a client connects to forwards its messages to the runtime
connected there too, while two peers connected to a third are not routed to each other (measured on zenoh
1.x; gossip, which would connect them directly, is off).

Zenoh confirms no delivery, and a subscriber that matches the key may be anything (a recorder of
``lbr/**``). So each runtime also declares a queryable on ``<prefix>/estop/latch``
(:attr:`~hardware.wire_keys.ProjectTopic.ESTOP_LATCH`): a query there latches its e-stop and is answered
with an ``EStop`` naming that runtime and what its latch holds. After the publish the sender queries every
such queryable (one query reaches all of them and ends when all have answered), again and again until one
answers or ``wait_s`` has passed (a runtime whose declarations were still on their way). Only answers in the
acknowledger's form count (:mod:`runtime.estop_acknowledger`; not an echo, not a stored value), each runtime
once. The report lists them: each is a runtime whose latch holds — its control loop switches the cautery off
and stops the arm on its next cycle. None means that no runtime latched — none running, or the network down
— and the e-stop must be taken as **not** delivered. An e-stop latches: receiving it twice is harmless.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import zenoh

from hardware.errors import HardwareError
from hardware.ros_messages import MsgType, decode, encode, header, new
from hardware.value_checks import real
from hardware.wire_keys import ProjectTopic, WireKeys
from hardware.zenoh_session import ZenohEndpoints, open_session
from runtime.errors import CauteryRuntimeError
from runtime.estop_acknowledger import ACK_REASON_PREFIX, ACK_SOURCE_PREFIX

__all__ = ["EStopSendError", "EStopSendReport", "send_estop"]

LINGER_S = 0.2
"""[s] the session stays open this long after the last publish, so the message leaves before it closes."""

POLL_S = 0.05
"""[s] pause between two queries of the runtimes' latches while no runtime has answered."""

QUERY_TIMEOUT_S = 0.5
"""[s] how long one query waits for answers (a runtime answers within milliseconds)."""


class EStopSendError(CauteryRuntimeError):
    """The e-stop could not be published at all (the session did not open, or zenoh refused the put)."""


@dataclass(frozen=True)
class EStopSendReport:
    """What :func:`send_estop` did.

    Attributes:
        key: the zenoh key published on, e.g. ``lbr/estop``.
        acknowledged: each runtime that latched its e-stop and said so (its ``source: reason``), in order.
        subscriber_matched: some subscriber of the key was reachable at the end (not necessarily a runtime).
        waited_s: how long the sender waited for an acknowledgement [s].
    """

    key: str
    acknowledged: tuple[str, ...]
    subscriber_matched: bool
    waited_s: float

    @property
    def delivered(self) -> bool:
        """At least one runtime latched the e-stop."""
        return bool(self.acknowledged)


def send_estop(
    endpoints: ZenohEndpoints,
    prefix: str,
    reason: str,
    source: str = "cli",
    wait_s: float = 2.0,
) -> EStopSendReport:
    """Publish an ``EStop`` on ``<prefix>/estop`` through a session to ``endpoints`` and collect the runtimes'
    acknowledgements (module docstring).

    Args:
        endpoints: the session to open (a client to the cell's node, see the module docstring).
        prefix: the project key prefix (the robot namespace, ``lbr``).
        reason: why, as the receivers log it.
        source: who, as the receivers log it (``cli``).
        wait_s: how long to wait for a runtime's acknowledgement [s], in [0, 30] (0: one query).

    Raises:
        EStopSendError: a bad argument, the session did not open, or the put or the query was refused.
    """
    try:
        wait = real("estop wait_s", wait_s, "s", low=0.0, high=30.0)
    except HardwareError as e:
        raise EStopSendError(str(e)) from e
    if not isinstance(reason, str) or not isinstance(source, str):
        raise EStopSendError(f"e-stop source and reason must be text, got {source!r} and {reason!r}")
    keys = WireKeys(prefix, prefix)
    key, latch_key = keys.project(ProjectTopic.ESTOP), keys.project(ProjectTopic.ESTOP_LATCH)
    payload = encode(MsgType.ESTOP, new(MsgType.ESTOP, header=header(time.time()), source=source, reason=reason))
    try:
        session = open_session(endpoints)
    except HardwareError as e:
        raise EStopSendError(f"the e-stop was NOT sent: cannot reach the cell ({e})") from e
    try:
        try:
            publisher = session.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.BLOCK,
                priority=zenoh.Priority.REAL_TIME,
                express=True,
            )
            publisher.put(payload)  # every subscriber of the key, at once
        except Exception as e:  # zenoh.ZError
            raise EStopSendError(f"the e-stop was NOT sent: publishing on {key!r} failed: {e}") from e
        t0 = time.monotonic()
        acks: list[str] = []
        while True:
            remaining = wait - (time.monotonic() - t0)
            acks = _query_latches(session, latch_key, payload, max(min(remaining, QUERY_TIMEOUT_S), POLL_S))
            if acks or remaining <= 0.0:
                break
            time.sleep(POLL_S)
        waited = time.monotonic() - t0
        try:
            status = publisher.matching_status  # a MatchingStatus (the stubs call it a bool)
            matched = bool(getattr(status, "matching", status))
        except Exception:  # noqa: BLE001 - unknown: reported as not matched
            matched = False
        time.sleep(LINGER_S)
        return EStopSendReport(key=key, acknowledged=tuple(acks), subscriber_matched=matched, waited_s=waited)
    finally:
        try:
            session.close()  # type: ignore[no-untyped-call]
        except Exception:  # noqa: BLE001, S110 - the e-stop is out (or the error above says it is not)
            pass


def _query_latches(session: zenoh.Session, key: str, payload: bytes, timeout_s: float) -> list[str]:
    """One query of every runtime's latch queryable; each valid answer as ``"source: reason"``."""
    try:
        replies = session.get(
            key,
            payload=payload,
            target=zenoh.QueryTarget.ALL,  # every runtime, not the nearest one; the get ends when all answered
            consolidation=zenoh.ConsolidationMode.NONE,  # their answers share the key: keep each
            timeout=timeout_s,
            # the query latches too: sent as the e-stop message is
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )
    except Exception as e:  # zenoh.ZError
        raise EStopSendError(f"the e-stop query on {key!r} failed: {e}") from e
    acks: list[str] = []
    for reply in replies:
        ok = getattr(reply, "ok", None)
        if ok is None:  # an error reply: not an acknowledgement
            continue
        try:
            m = decode(MsgType.ESTOP, bytes(ok.payload.to_bytes()))
        except Exception:  # noqa: BLE001, S112 - not an answer of ours: not an acknowledgement
            continue
        # a runtime's answer only (runtime.estop_acknowledger), not an echo of the query or a stored value
        if not (m.source.startswith(ACK_SOURCE_PREFIX) and m.reason.startswith(ACK_REASON_PREFIX)):
            continue
        ack = f"{m.source}: {m.reason}"
        if ack not in acks:  # one runtime reached by two routes answers twice
            acks.append(ack)
    return acks
