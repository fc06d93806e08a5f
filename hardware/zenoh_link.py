"""What every zenoh device link shares: the session it owns or adopts, its declared entities, the newest value.

:class:`ZenohLink` opens (or adopts) one session, declares publishers and subscribers on it and releases them
all — undeclared in order, the session closed only when the link opened it — without ever raising, so a
device's ``disconnect`` can always run to the end. :class:`LatestValue` holds the newest decoded value of a
subscribed topic with a sequence number under one condition: a zenoh callback (or the reader of a polled
subscriber, :meth:`ZenohLink.declare_polled_subscriber`) stores, the reader takes the newest or waits for a
newer one (the storing side never waits: it only takes a short lock).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import zenoh

from hardware.errors import HardwareError
from hardware.zenoh_session import ZenohEndpoints, open_session

__all__ = ["LatestValue", "ZenohLink"]

T = TypeVar("T")


class LatestValue(Generic[T]):
    """The newest value of a stream, its sequence number, and the count of refused payloads.

    Args:
        initial: the value before the first :meth:`put` (``None``: nothing known yet).
    """

    def __init__(self, initial: T | None = None) -> None:
        self._cond = threading.Condition()
        self._value: T | None = initial
        self._seq = 0
        self._errors = 0
        self._last_error = ""

    def put(self, value: T) -> None:
        """Store a newer value and wake every waiter (callback thread; never blocks beyond a short lock)."""
        with self._cond:
            self._value = value
            self._seq += 1
            self._cond.notify_all()

    def refuse(self, why: str, replacement: T | None = None) -> None:
        """Count a refused payload (kept: the last reason); optionally store ``replacement`` without
        counting it as a new value (e.g. a fault state that must be seen but is not fresh data)."""
        with self._cond:
            self._errors += 1
            self._last_error = why
            if replacement is not None:
                self._value = replacement

    def get(self) -> T | None:
        """The newest value (or the initial one). Never blocks beyond a short lock."""
        with self._cond:
            return self._value

    def wait_first(self, timeout_s: float) -> T | None:
        """The newest value once one was :meth:`put` (at once if there is one), or None after ``timeout_s`` [s]."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._seq > 0, timeout=timeout_s):
                return None
            return self._value

    def wait_newer(self, timeout_s: float) -> T | None:
        """A value newer than the one stored at the call, or None after ``timeout_s`` [s]."""
        with self._cond:
            seq0 = self._seq
            if not self._cond.wait_for(lambda: self._seq > seq0, timeout=timeout_s):
                return None
            return self._value

    @property
    def errors(self) -> int:
        """Number of refused payloads."""
        with self._cond:
            return self._errors

    @property
    def last_error(self) -> str:
        """Why the last refused payload was refused ("" when none was)."""
        with self._cond:
            return self._last_error


class ZenohLink:
    """One device's zenoh session and entities.

    Args:
        owner: the device's name, for error messages (``"ZenohArm"``).
        endpoints: the session to open on :meth:`open` (owned: closed on :meth:`release`).
        session: an already open session to use instead (never closed here). Exactly one of the two.
    Raises:
        HardwareError: neither or both of ``endpoints`` and ``session`` given.
    """

    def __init__(self, owner: str, endpoints: ZenohEndpoints | None, session: zenoh.Session | None) -> None:
        if (endpoints is None) == (session is None):
            raise HardwareError(f"{owner}: give exactly one of endpoints (to open a session) or session")
        self.owner = owner
        self._endpoints = endpoints
        self._external = session
        self._session: zenoh.Session | None = None
        self._entities: list[Any] = []

    @property
    def session(self) -> zenoh.Session | None:
        """The open session, or None before :meth:`open` / after :meth:`release`."""
        return self._session

    def open(self) -> zenoh.Session:
        """Open (or adopt) the session; idempotent."""
        if self._session is None:
            if self._external is not None:
                self._session = self._external
            else:
                assert self._endpoints is not None
                self._session = open_session(self._endpoints)
        return self._session

    def declare_publisher(self, key: str, **options: Any) -> zenoh.Publisher:
        """Declare a publisher on ``key`` (zenoh options passed on); released with the link."""
        pub: zenoh.Publisher = self._declare("publisher", key, lambda s: s.declare_publisher(key, **options))
        return pub

    def declare_subscriber(self, key: str, callback: Callable[[zenoh.Sample], None]) -> Any:
        """Subscribe ``callback`` to ``key``; released with the link. The callback must never block."""
        return self._declare("subscriber", key, lambda s: s.declare_subscriber(key, callback))

    def declare_polled_subscriber(self, key: str, capacity: int) -> zenoh.Subscriber[zenoh.Handler[zenoh.Sample]]:
        """Subscribe ``key`` into a ring of the newest ``capacity`` samples, read with ``try_recv()``.

        No Python code runs when a sample arrives (zenoh's own thread stores it; an older sample is dropped
        when the ring is full): the reader takes the samples when it wants them, on its own thread.
        Released with the link.

        Raises:
            HardwareError: ``capacity`` is not an integer ≥ 1, or zenoh refused the declaration.
        """
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 1:
            raise HardwareError(
                f"{self.owner}: a polled subscriber's capacity must be an integer >= 1, got {capacity!r}"
            )
        ring: zenoh.handlers.RingChannel[zenoh.Sample] = zenoh.handlers.RingChannel(capacity)
        sub: zenoh.Subscriber[zenoh.Handler[zenoh.Sample]] = self._declare(
            "subscriber", key, lambda s: s.declare_subscriber(key, ring)
        )
        return sub

    def _declare(self, kind: str, key: str, declare: Callable[[zenoh.Session], Any]) -> Any:
        session = self.open()
        try:
            entity = declare(session)
        except Exception as e:  # zenoh.ZError
            raise HardwareError(f"{self.owner}: declaring the {kind} on {key!r} failed: {e}") from e
        self._entities.append(entity)
        return entity

    def release(self) -> None:
        """Undeclare every entity, close the session if the link opened it. Never raises; idempotent."""
        entities, self._entities = self._entities, []
        for entity in entities:
            try:
                entity.undeclare()
            except Exception:  # noqa: S110 - teardown must not raise
                pass
        session, self._session = self._session, None
        if session is not None and self._external is None:
            try:
                session.close()  # type: ignore[no-untyped-call]
            except Exception:  # noqa: S110
                pass
