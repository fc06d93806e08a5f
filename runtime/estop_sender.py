"""Raising the e-stop from a node of its own: ``cautery estop`` in another terminal, or any script.

The runtime of a trial (and ``cautery move``) subscribes ``<prefix>/estop``; a message there latches its
e-stop (cautery off first, then a jerk-limited stop, then hold; see ``safety.estop``). This sender opens a
*client* session to the cell's endpoints — on the real cell the zenoh bridge (a router), in the mock cell
the mock KUKA process (a peer) — declares a publisher on the key and publishes an ``EStop`` message with
``BLOCK`` congestion control at real-time priority. A client, not a peer: the node a client connects to
forwards its publications to the runtime connected there too, while two peers connected to a third are not
routed to each other (measured on zenoh 1.x; gossip, which would connect them directly, is off).

Zenoh confirms no delivery. What can be known is whether any subscriber of the key is reachable (the
publisher's matching status): the sender publishes at once, then waits up to ``wait_s`` for a subscriber to
match and publishes again the moment one does (a runtime whose subscription was still on its way). The
report says whether one matched. No match means that no node listened — no trial running, or the network
down — and the e-stop was **not** delivered to anyone: the command says so and exits non-zero. An e-stop
latches: sending it twice is harmless.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import zenoh

from hardware.errors import HardwareError
from hardware.ros_messages import MsgType, encode, header, new
from hardware.value_checks import real
from hardware.wire_keys import ProjectTopic, WireKeys
from hardware.zenoh_session import ZenohEndpoints, open_session
from runtime.errors import CauteryRuntimeError

__all__ = ["EStopSendError", "EStopSendReport", "send_estop"]

LINGER_S = 0.2
"""[s] the session stays open this long after the last publish, so the message leaves before it closes."""

POLL_S = 0.01
"""[s] how often the sender looks for a matching subscriber while it waits."""


class EStopSendError(CauteryRuntimeError):
    """The e-stop could not be published at all (the session did not open, or zenoh refused the put)."""


@dataclass(frozen=True)
class EStopSendReport:
    """What :func:`send_estop` did.

    Attributes:
        key: the zenoh key published on, e.g. ``lbr/estop``.
        listener: a subscriber of the key was reachable when the e-stop was (last) published.
        published: how many times the message was published (1, or 2 when a subscriber matched after the
            first).
        waited_s: how long the sender waited for a subscriber [s].
    """

    key: str
    listener: bool
    published: int
    waited_s: float


def send_estop(
    endpoints: ZenohEndpoints,
    prefix: str,
    reason: str,
    source: str = "cli",
    wait_s: float = 2.0,
) -> EStopSendReport:
    """Publish an ``EStop`` on ``<prefix>/estop`` through a session to ``endpoints``.

    Args:
        endpoints: the session to open (a client to the cell's node, see the module docstring).
        prefix: the project key prefix (the robot namespace, ``lbr``).
        reason: why, as the receivers log it.
        source: who, as the receivers log it (``cli``).
        wait_s: how long to wait for a subscriber to match [s], in [0, 30].

    Raises:
        EStopSendError: the session did not open, or the put was refused (nothing was published).
    """
    wait = real("estop wait_s", wait_s, "s", low=0.0, high=30.0)
    if not isinstance(reason, str) or not isinstance(source, str):
        raise EStopSendError(f"e-stop source and reason must be text, got {source!r} and {reason!r}")
    key = WireKeys(prefix, prefix).project(ProjectTopic.ESTOP)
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
        except Exception as e:  # zenoh.ZError
            raise EStopSendError(f"the e-stop was NOT sent: declaring the publisher on {key!r} failed: {e}") from e

        def publish() -> None:
            msg = new(MsgType.ESTOP, header=header(time.time()), source=source, reason=reason)
            try:
                publisher.put(encode(MsgType.ESTOP, msg))
            except Exception as e:  # zenoh.ZError
                raise EStopSendError(f"the e-stop was NOT sent: the put on {key!r} failed: {e}") from e

        def matched() -> bool:
            try:
                status = publisher.matching_status  # a MatchingStatus (the stubs call it a bool)
                return bool(getattr(status, "matching", status))
            except Exception:  # noqa: BLE001 - unknown: keep waiting (and say no listener at the end)
                return False

        t0 = time.monotonic()
        listener = matched()
        publish()
        published = 1
        while not listener and time.monotonic() - t0 < wait:
            time.sleep(POLL_S)
            listener = matched()
            if listener:  # a subscriber that was on its way: it may have missed the first
                publish()
                published += 1
        waited = time.monotonic() - t0
        time.sleep(LINGER_S)
        return EStopSendReport(key=key, listener=listener, published=published, waited_s=waited)
    finally:
        try:
            session.close()  # type: ignore[no-untyped-call]
        except Exception:  # noqa: BLE001, S110 - the e-stop is out (or the error above says it is not)
            pass
