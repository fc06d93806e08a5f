"""Sim events of a mock node, published from their own thread: never dropped at the sender, never waited for.

A mock node's loop (the mock KUKA's 1 kHz simulation, the mock ESU's 100 Hz output logic with its watchdog)
hands each :class:`~sim_mock.sim_wire.SimEventRecord` to :meth:`SimEventPublisher.publish`, which only
queues it. One sender thread encodes and puts them, in order, on a ``BLOCK`` publisher
(:func:`declare_sim_event_publisher`):

* not ``DROP``: the events are rare and waited for — the trial's verdict waits for ``cut_registered``, a sim
  cell's opening for ``truth`` — and a ``DROP`` publisher gives up after the session's ``DROP_WAIT_US``
  (100 µs) of a full queue, which a loaded machine's stalled zenoh ``tx`` thread reaches (the mock KUKA's
  1 kHz joint states share that queue's priority);
* not from the node's loop: a ``BLOCK`` put waits for room in the queue (up to zenoh's
  ``block/wait_before_close``, 5 s, with a peer that stopped reading), and the mock unit's watchdog, which
  switches its output off, runs in the loop that produced the event.
"""

from __future__ import annotations

import math
import queue
import sys
import threading
from typing import Any, Protocol

import zenoh

from hardware.ros_messages import MsgType, encode, header, new
from hardware.zenoh_link import ZenohLink
from sim_mock.sim_wire import SimEventRecord

__all__ = ["EventSink", "SimEventPublisher", "declare_sim_event_publisher", "sim_event_payload"]


class EventSink(Protocol):
    """What the sender thread puts on (a ``zenoh.Publisher``)."""

    def put(self, payload: bytes) -> Any: ...


def declare_sim_event_publisher(link: ZenohLink, key: str) -> zenoh.Publisher:
    """The ``BLOCK`` publisher for sim events on ``key`` (released with ``link``)."""
    return link.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK)


def sim_event_payload(wall: float, ev: SimEventRecord) -> bytes:
    """The CDR ``cautery_msgs/msg/SimEvent`` of ``ev`` stamped ``wall`` [s since the epoch] (a value that is
    not finite goes out as 0.0: the message field is a finite float by contract)."""
    value = ev.value if math.isfinite(ev.value) else 0.0
    msg = new(MsgType.SIM_EVENT, header=header(wall), kind=ev.kind.value, detail=ev.detail, value=value)
    return encode(MsgType.SIM_EVENT, msg)


class SimEventPublisher:
    """Queues sim events and publishes them in order from one sender thread.

    Args:
        sink: the publisher to put on (:func:`declare_sim_event_publisher`).
        name: the sender thread's name.
    """

    _STOP = object()

    CLOSE_TIMEOUT_S = 6.0
    """[s] :meth:`close_and_report` waits this long: longer than zenoh's ``block/wait_before_close`` (5 s by
    default), after which a BLOCK put in flight has either gone out or failed, so the caller may then
    undeclare the publisher."""

    def __init__(self, sink: EventSink, name: str = "sim-events") -> None:
        self._sink = sink
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.sent = 0
        self.errors = 0
        self.last_error = ""
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    @property
    def sink(self) -> EventSink:
        return self._sink

    def publish(self, wall: float, events: list[SimEventRecord]) -> None:
        """Queue ``events`` stamped ``wall`` [s since the epoch]. Never blocks (after :meth:`close` nothing is sent)."""
        for ev in events:
            self._queue.put((wall, ev))

    def close(self, timeout_s: float = CLOSE_TIMEOUT_S) -> bool:
        """Publish what is queued, then end the sender thread. True when it ended within ``timeout_s`` [s]."""
        self._queue.put(self._STOP)
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def close_and_report(self, owner: str, timeout_s: float = CLOSE_TIMEOUT_S) -> bool:
        """:meth:`close` within ``timeout_s`` [s], then say on stderr what did not go out — failed puts, or a
        sender still in a put — since nothing else reads those counts. Returns :meth:`close`'s answer."""
        ended = self.close(timeout_s)
        if self.errors:
            print(
                f"{owner}: {self.errors} sim event(s) failed to publish (last: {self.last_error})",
                file=sys.stderr,
                flush=True,
            )
        if not ended:
            print(f"{owner}: the sim event sender is still in a put at shutdown", file=sys.stderr, flush=True)
        return ended

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is self._STOP:
                return
            wall, ev = item
            try:
                self._sink.put(sim_event_payload(wall, ev))
                self.sent += 1
            except Exception as e:  # noqa: BLE001 - zenoh.ZError or an encoding error: count it, go on
                self.errors += 1
                self.last_error = f"{type(e).__name__}: {e}"
