"""The runtime's half of ``cautery estop``: a queryable on ``<prefix>/estop/latch`` that latches the e-stop and
answers (see :mod:`runtime.estop_sender` for the sender's half).

A query on exactly that key latches the e-stop first (its ``EStop`` payload gives the reason; a missing or
undecodable payload still stops), then is answered with an ``EStop`` whose ``source`` is
:data:`ACK_SOURCE_PREFIX` + this runtime and whose ``reason`` is :data:`ACK_REASON_PREFIX` + what the latch
holds. A query whose key expression only *matches* the key (``lbr/**``: a tool listing keys, a storage
catching up) neither latches nor is answered: an e-stop is asked for by name.

The answer comes from zenoh's thread once the latch is set; the control loop checks the latch every cycle
(cautery off first, then the stop). It says the latch holds, not that the arm has already stopped.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

from hardware.ros_messages import MsgType, decode, encode, header, new
from safety.estop import EStopLatch, EStopSource

__all__ = ["ACK_REASON_PREFIX", "ACK_SOURCE_PREFIX", "latch_query_handler"]

ACK_SOURCE_PREFIX = "runtime "
"""Start of an acknowledgement's ``source`` (then ``pid <n> (<cell name>)``)."""

ACK_REASON_PREFIX = "latched: "
"""Start of an acknowledgement's ``reason`` (then the latch record's reason)."""


def latch_query_handler(estop: EStopLatch, key: str, cell_name: str) -> Callable[[Any], None]:
    """The queryable callback for ``key`` (the cell's ``<prefix>/estop/latch``): latch ``estop``, answer.

    Never raises into zenoh's thread; the latch is set before anything that could fail (the answer).
    """
    source = f"{ACK_SOURCE_PREFIX}pid {os.getpid()} ({cell_name})"

    def on_query(query: Any) -> None:
        try:
            with query:  # released when done: the sender's get ends without waiting out its timeout
                try:
                    asked = str(query.key_expr)
                except Exception:  # noqa: BLE001 - unknown key: not asked by name
                    return
                if asked != key:  # a pattern that only matches the key (lbr/**): not an e-stop
                    return
                try:
                    payload = query.payload
                    m = decode(MsgType.ESTOP, bytes(payload.to_bytes()))
                    why = f"{m.source or 'wire'}: {m.reason or 'e-stop query'}"
                except Exception:  # noqa: BLE001 - no payload, or undecodable: still an e-stop asked by name
                    why = "undecodable e-stop query"
                estop.trigger(EStopSource.ZENOH, why)
                record = estop.record
                ack = new(
                    MsgType.ESTOP,
                    header=header(time.time()),
                    source=source,
                    reason=f"{ACK_REASON_PREFIX}{record.reason if record is not None else why}",
                )
                query.reply(key, encode(MsgType.ESTOP, ack))
        except Exception:  # noqa: BLE001, S110 - the latch holds (set above); the sender reports no answer
            pass

    return on_query
