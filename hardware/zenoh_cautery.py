"""The cautery enable line over zenoh: ``CauteryCommand`` out, ``CauteryStatus`` in (project keys).

The electrosurgical unit (real adapter or mock) switches its output off when commands stop arriving (its own
watchdog, 0.5 s on the mock), so this link repeats the current request every ``keepalive_s`` from a background
thread: if this process dies or the link drops, the unit goes off by itself. ``disable`` publishes at once
from the caller's thread and never raises; ``disconnect`` disables first.

An enable is a *lease* (dead-man's switch): ``enable()`` grants energy for ``lease_s`` only, and the caller's
control loop must renew it by calling ``enable()`` again. A renewal only extends the lease: it publishes
nothing and takes only a short lock that no I/O is done under (the one guarding the request), so the control
loop's thread neither waits for a publish nor does one while it renews; the repeats on the wire are the
keep-alive thread's. When the lease runs out — the control loop stalled, crashed or forgot — the keep-alive
thread switches the request to off and publishes it. So the keep-alive thread can never keep the electrode
energised on its own: safety over convenience. And the renewals check the keep-alive in turn: when its last
repeat failed, when it has not published for twice ``keepalive_s``, or when it has ended, a renewal requests
off and raises ``HardwareError`` (the loop faults and stops) instead of renewing a lease nobody repeats.

Two locks, always taken in this order: the send lock (the publisher, the sequence number, the put) and the
request lock (what is asked for, the lease, the keep-alive's record). Every publish reads the request under
both, so the wire sees the requests in the order they were made: an off can never be overtaken by an older on.

The keep-alive thread is marked as an I/O thread (:func:`hardware.realtime.mark_io_thread`): while a
real-time control loop runs, it runs at ``SCHED_FIFO`` below the loop, so its repeats and the lease's off go
out on time on a loaded machine (when the loop thread ends, it is put back at its own policy).
"""

from __future__ import annotations

import threading
import time

import zenoh

from hardware.cautery import CauteryMode, CauteryState
from hardware.cautery_codec import cautery_state_from_status
from hardware.device import DeviceContext
from hardware.errors import DeviceTimeoutError, HardwareError, NotConnectedError
from hardware.realtime import mark_io_thread
from hardware.ros_messages import MsgType, encode, header, new
from hardware.value_checks import enum_member, real
from hardware.wire_keys import DEFAULT_NAMESPACE, ProjectTopic, WireKeys
from hardware.zenoh_link import LatestValue, ZenohLink
from hardware.zenoh_session import ZenohEndpoints

__all__ = ["ZenohCautery"]

_NO_STATUS = "no CauteryStatus received yet"


class ZenohCautery(DeviceContext):
    """:class:`~hardware.cautery.CauteryUnit` over zenoh.

    Args:
        endpoints: session to open on :meth:`connect` (owned). Give exactly one of ``endpoints``/``session``.
        prefix: prefix of the project keys (``lbr`` → ``lbr/cautery/command``, ``lbr/cautery/status``).
        session: an already open session to use (not closed on disconnect).
        keepalive_s: repeat period of the current request [s], in (0, 0.25].
        lease_s: how long one ``enable()`` keeps the request on [s], in [keepalive_s, 1].
    """

    def __init__(
        self,
        endpoints: ZenohEndpoints | None = None,
        prefix: str = DEFAULT_NAMESPACE,
        session: zenoh.Session | None = None,
        keepalive_s: float = 0.1,
        lease_s: float = 0.25,
    ) -> None:
        self.keepalive_s = real("ZenohCautery: keepalive_s", keepalive_s, "s", low=0.0, high=0.25, low_open=True)
        self.lease_s = real("ZenohCautery: lease_s", lease_s, "s", low=self.keepalive_s, high=1.0)
        self._link = ZenohLink("ZenohCautery", endpoints, session)
        self.keys = WireKeys(prefix, prefix)
        self._lease_until = 0.0
        self._last_publish = 0.0
        self._publisher: zenoh.Publisher | None = None
        self._send_lock = threading.Lock()  # the publisher, the sequence number, the put (taken first)
        self._request_lock = threading.Lock()  # the request, the lease, the record below (no I/O under it)
        self._repeat_error: str | None = None  # the keep-alive's last failed publish, until one succeeds
        self._want_enable = False
        self._want_mode = CauteryMode.OFF
        self._seq = 0
        self._status: LatestValue[CauteryState] = LatestValue(
            CauteryState(enabled=False, mode=CauteryMode.OFF, stamp=0.0, fault=_NO_STATUS)
        )
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        """Open (or adopt) the session, declare publisher and subscriber, start the keep-alive; idempotent."""
        if self._connected:
            return
        cmd_key = self.keys.project(ProjectTopic.CAUTERY_COMMAND)
        status_key = self.keys.project(ProjectTopic.CAUTERY_STATUS)
        try:
            self._publisher = self._link.declare_publisher(
                cmd_key, congestion_control=zenoh.CongestionControl.BLOCK, priority=zenoh.Priority.REAL_TIME
            )
            self._link.declare_subscriber(status_key, self._on_status)
        except HardwareError:
            self._release()
            raise
        with self._request_lock:
            self._want_enable, self._want_mode = False, CauteryMode.OFF
            self._repeat_error = None
            self._connected = True
        self._stop.clear()
        self._thread = threading.Thread(target=self._keepalive, name="cautery-keepalive", daemon=True)
        self._thread.start()
        # raised with the I/O threads while a real-time loop runs: its repeats and the lease's off on time
        mark_io_thread(self._thread)
        self._publish_current()

    def disconnect(self) -> None:
        """Send disable, stop the keep-alive, release zenoh. Never raises.

        The link is marked disconnected (under the request lock) before the off request goes out, so an
        ``enable`` racing from another thread either lands before it (and is overridden by it) or is refused.
        """
        with self._request_lock:
            self._connected = False
        try:
            self.disable()
        except Exception:  # noqa: S110 - disable never raises, but be sure
            pass
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=1.0)
        self._thread = None
        self._release()

    def _release(self) -> None:
        with self._send_lock:
            self._publisher = None
        self._link.release()

    # -- commands --------------------------------------------------------------------------------------
    def _publish_current(self, repeat: bool = False) -> None:
        """Publish the current request (under the send lock, the request read under the request lock).

        Args:
            repeat: the keep-alive's repeat: the lease is checked in the same critical section (an expired
                one turns the request off before it is published), and a failure is recorded for the next
                renewal to report.
        """
        with self._send_lock:
            publisher = self._publisher
            if publisher is None:
                return
            with self._request_lock:
                if repeat and self._want_enable and time.monotonic() > self._lease_until:
                    self._want_enable, self._want_mode = False, CauteryMode.OFF
                enable, mode = self._want_enable, self._want_mode
            self._seq = (self._seq + 1) % 2**32
            msg = new(
                MsgType.CAUTERY_COMMAND,
                header=header(time.time()),
                enable=enable,
                mode=mode.value,
                seq=self._seq,
            )
            try:
                publisher.put(encode(MsgType.CAUTERY_COMMAND, msg))
            except Exception as e:  # zenoh.ZError
                if repeat:
                    with self._request_lock:
                        self._repeat_error = f"{type(e).__name__}: {e}"
                raise
            with self._request_lock:
                self._last_publish = time.monotonic()
                self._repeat_error = None

    def _keepalive(self) -> None:
        """Repeat the request every ``keepalive_s``; publish the off as soon as the lease runs out."""
        k = self.keepalive_s
        while True:
            with self._request_lock:
                due = self._last_publish + k
                if self._want_enable:
                    due = min(due, self._lease_until)
            # at least k/20: a publish that keeps failing is retried at 20 / keepalive_s, not in a busy loop
            if self._stop.wait(max(due - time.monotonic(), k / 20)):
                return
            try:
                with self._request_lock:
                    now = time.monotonic()
                    expired = self._want_enable and now > self._lease_until
                    repeat = now - self._last_publish >= k
                if expired or repeat:
                    self._publish_current(repeat=True)
            except Exception:  # noqa: S112 - recorded by _publish_current; the unit's watchdog covers a dead link
                continue

    def enable(self, mode: CauteryMode = CauteryMode.CUT) -> None:
        """Request energy in ``mode`` (CUT or COAG) for ``lease_s``; call again to renew before it runs out.

        Raises:
            NotConnectedError: before :meth:`connect` or after (or during) :meth:`disconnect`.
            HardwareError: ``mode`` is not CUT or COAG; publishing this request failed; or, for a renewal, the
                keep-alive is not repeating it (its last repeat failed, nothing published for twice
                ``keepalive_s``, or its thread has ended). The output is then requested off first.
        """
        m = enum_member("cautery mode", mode, CauteryMode)
        if m == CauteryMode.OFF:
            raise HardwareError(
                f"enable needs an output mode, got {m.value!r}; valid: "
                f"{[c.value for c in CauteryMode if c != CauteryMode.OFF]} (use disable() to switch off)"
            )
        with self._request_lock:
            # checked under the lock that disconnect() takes: no enable can slip in after its off request
            if not self._connected or self._publisher is None:
                raise NotConnectedError("ZenohCautery: enable before connect() or after disconnect()")
            now = time.monotonic()
            changed = not self._want_enable or self._want_mode != m
            self._want_enable, self._want_mode = True, m
            self._lease_until = now + self.lease_s
            silent = now - self._last_publish
            err = self._repeat_error
        if not changed:  # a renewal: the keep-alive thread repeats the request every keepalive_s
            thread = self._thread
            bound = 2.0 * self.keepalive_s
            if err is None and silent <= bound and thread is not None and thread.is_alive():
                return
            self.disable()
            if err is not None:
                why = f"its last repeat failed: {err}"
            elif thread is None or not thread.is_alive():
                why = "the keep-alive thread has ended"
            else:
                why = f"nothing published for {silent:.3f} s (bound {bound:.3f} s: twice keepalive_s)"
            raise HardwareError(f"ZenohCautery: the enable request is not being repeated: {why} (requested off)")
        try:
            self._publish_current()
        except Exception as e:  # zenoh.ZError
            self.disable()
            raise HardwareError(f"ZenohCautery: publishing the enable command failed: {e}") from e

    def disable(self) -> None:
        """Request the output off now. Never raises; safe at any time, repeatedly, before connect too."""
        try:
            with self._request_lock:
                self._want_enable, self._want_mode = False, CauteryMode.OFF
            self._publish_current()
        except Exception:  # noqa: S110 - must never raise; the keep-alive repeats the off request
            pass

    # -- status ----------------------------------------------------------------------------------------
    def _on_status(self, sample: zenoh.Sample) -> None:
        """Zenoh callback: decode and store, nothing else (no zenoh call, no waiting beyond a short lock)."""
        received = time.monotonic()
        try:
            state = cautery_state_from_status(sample.payload.to_bytes(), received)
        except Exception as e:  # MessageError; anything else must not escape into zenoh's thread either
            fault = CauteryState(enabled=False, mode=CauteryMode.OFF, stamp=received, fault=f"invalid status: {e}")
            self._status.refuse(str(e), fault)
            return
        self._status.put(state)

    def state(self) -> CauteryState:
        """The unit's last reported state (``stamp``: local monotonic receive time [s]; 0 before any)."""
        state = self._status.get()
        assert state is not None  # initialised with the "no status yet" state
        return state

    def wait_for_state(self, timeout_s: float = 1.0) -> CauteryState:
        """Block until a status newer than the current one arrives [s]; ``DeviceTimeoutError`` past it."""
        if not self._connected:
            raise NotConnectedError("ZenohCautery: wait_for_state before connect() or after disconnect()")
        state = self._status.wait_newer(timeout_s)
        if state is None:
            raise DeviceTimeoutError(
                f"ZenohCautery: no status on {self.keys.project(ProjectTopic.CAUTERY_STATUS)!r} "
                f"within {timeout_s:.3f} s"
            )
        return state

    @property
    def status_errors(self) -> int:
        """Number of status payloads that could not be decoded."""
        return self._status.errors
