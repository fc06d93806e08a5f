"""The cautery enable line over zenoh: ``CauteryCommand`` out, ``CauteryStatus`` in (project keys).

The electrosurgical unit (real adapter or mock) switches its output off when commands stop arriving (its own
watchdog: 0.25 s on the mock, the default ``lease_s``), so this link repeats the current request every
``keepalive_s`` from a background thread: if this process dies or the link drops, the unit goes off by itself.
``disable`` publishes at once (from the caller's thread, or right after the put in flight of a thread that is
publishing) and never raises nor waits; ``disconnect`` disables first.

An enable is a *lease* (dead-man's switch): ``enable()`` grants energy for ``lease_s`` only, and the caller's
control loop must renew it by calling ``enable()`` again. A renewal only extends the lease: it publishes
nothing and takes only a short lock that no I/O is done under (the one guarding the request), so the control
loop's thread neither waits for a publish nor does one while it renews; the repeats on the wire are the
keep-alive thread's. When the lease runs out — the control loop stalled, crashed or forgot — the keep-alive
thread switches the request to off and publishes it. So the keep-alive thread can never keep the electrode
energised on its own: safety over convenience. A lease that ran out stays out: the next ``enable`` requests
off and raises (the caller stalled for ``lease_s``) until :meth:`ZenohCautery.disable` clears it. And the
renewals check the keep-alive in turn: when the last publish failed, when nothing was published for
:attr:`ZenohCautery.stall_bound_s`, or when the keep-alive thread has ended, a renewal requests off and raises
``HardwareError`` (the loop faults and stops) instead of renewing a lease nobody repeats.

Two locks, always taken in this order: the send lock (the publisher, the sequence number, the put) and the
request lock (what is asked for, the lease, the record of publishes; never held across I/O). Every publish
reads the request under both, so the wire sees the requests in the order they were made: an off can never be
overtaken by an older on. The holder of the send lock publishes every request made before it lets go of it
(it checks a version number under the request lock and lets go inside that section), so the control loop's
thread never waits for the send lock: a request it makes while another thread's put is in flight goes out
right after that put.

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
        self._repeat_error: str | None = None  # the last failed publish, until one succeeds
        self._version = 0  # bumped at every change of the request: a publisher sends the newest before it lets go
        self._lease_expired = False  # the lease ran out un-renewed; cleared by disable() / connect()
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
            self._set_request(False, CauteryMode.OFF)
            self._repeat_error = None
            self._lease_expired = False
            self._connected = True
        stop = threading.Event()  # this connection's: an earlier keep-alive that outlived its join stays stopped
        self._stop = stop
        self._thread = threading.Thread(target=self._keepalive, args=(stop,), name="cautery-keepalive", daemon=True)
        self._thread.start()
        # raised with the I/O threads while a real-time loop runs: its repeats and the lease's off on time
        mark_io_thread(self._thread)
        try:
            self._publish_current(wait=True)  # the unit hears "off" from this connection first
        except Exception as e:  # zenoh.ZError: nothing is left running (thread, session) behind a failed connect
            self.disconnect()
            raise HardwareError(f"ZenohCautery: publishing the first (off) command on {cmd_key!r} failed: {e}") from e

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
    def _set_request(self, enable: bool, mode: CauteryMode) -> None:
        """Change the request (the caller holds the request lock)."""
        self._want_enable, self._want_mode = enable, mode
        self._version += 1

    def _publish_current(self, wait: bool, repeat: bool = False) -> None:
        """Publish the current request, and again until the newest one is out before the send lock is let go.

        The request is read under the request lock while the send lock is held, and the send lock is released
        inside a request-lock section that found no newer request: so whoever holds the send lock publishes
        every request made before it lets go, and a caller that does not get the lock (``wait`` False) may
        leave its request to the holder — it goes out right after the holder's put in flight.

        Args:
            wait: wait for the send lock; False returns at once when another thread holds it (the control
                loop's thread must not wait behind a put in flight).
            repeat: the keep-alive's repeat: the lease is checked in the same critical section (an expired
                one turns the request off before it is published).

        Raises:
            Exception: whatever the put raised (``zenoh.ZError``); recorded for the next renewal to report.
        """
        if not self._send_lock.acquire(blocking=wait):
            return
        locked = True
        try:
            while True:
                publisher = self._publisher
                if publisher is None:
                    return
                with self._request_lock:
                    if repeat:
                        self._expire_if_due(time.monotonic())
                    enable, mode, version = self._want_enable, self._want_mode, self._version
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
                except Exception as e:  # zenoh.ZError; the keep-alive retries (a newer request included)
                    with self._request_lock:
                        self._repeat_error = f"{type(e).__name__}: {e}"
                    raise
                with self._request_lock:
                    self._last_publish = time.monotonic()
                    self._repeat_error = None
                    if self._version == version:  # nothing newer: let go (inside this section, see above)
                        self._send_lock.release()
                        locked = False
                        return
                repeat = False  # a newer request came while this one was sent: send it too
        finally:
            if locked:
                self._send_lock.release()

    def _lease_ended(self, now: float) -> bool:
        """An energy request whose lease has ended at ``now`` [s] (the caller holds the request lock)."""
        return self._want_enable and now > self._lease_until

    def _expire_if_due(self, now: float) -> None:
        """Turn an energy request whose lease has ended off (the caller holds the request lock)."""
        if self._lease_ended(now):
            self._set_request(False, CauteryMode.OFF)
            self._lease_expired = True

    def _keepalive(self, stop: threading.Event) -> None:
        """Repeat the request every ``keepalive_s``; publish the off as soon as the lease runs out."""
        k = self.keepalive_s
        while True:
            with self._request_lock:
                due = self._last_publish + k
                if self._want_enable:
                    due = min(due, self._lease_until)
            # at least k/20: a publish that keeps failing is retried at 20 / keepalive_s, not in a busy loop
            if stop.wait(max(due - time.monotonic(), k / 20)):
                return
            try:
                with self._request_lock:
                    now = time.monotonic()
                    expired = self._lease_ended(now)
                    repeat = now - self._last_publish >= k
                if expired or repeat:
                    self._publish_current(wait=True, repeat=True)
            except Exception:  # noqa: S112 - recorded by _publish_current; the unit's watchdog covers a dead link
                continue

    @property
    def stall_bound_s(self) -> float:
        """How long a renewal tolerates no publish before it refuses [s]: twice ``keepalive_s``, at most
        ``keepalive_s`` + 0.1 s (below the unit's watchdog for every allowed ``keepalive_s``). Sized for a
        keep-alive thread that gets the interpreter lock within milliseconds (the control loop lowers the
        switch interval while it runs); a process with CPU-bound Python threads at the default 5 ms switch
        interval can delay it by more."""
        return min(2.0 * self.keepalive_s, self.keepalive_s + 0.1)

    def enable(self, mode: CauteryMode = CauteryMode.CUT) -> None:
        """Request energy in ``mode`` (CUT or COAG) for ``lease_s``; call again to renew before it runs out.

        A renewal (the same mode, the lease running) publishes nothing and never waits for a publish; a new
        request publishes at once, or — when another thread is publishing — right after that thread's put.

        Raises:
            NotConnectedError: before :meth:`connect` or after (or during) :meth:`disconnect`.
            HardwareError: ``mode`` is not CUT or COAG; publishing this request failed; the lease had run out
                (not renewed within ``lease_s``: the caller stalled; :meth:`disable` first to enable again);
                or, for a renewal, the keep-alive is not repeating the request (its last publish failed,
                nothing published for :attr:`stall_bound_s`, or its thread has ended). The output is then
                requested off first.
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
            self._expire_if_due(now)
            expired, ended = self._lease_expired, self._lease_until
            changed, silent, err = False, 0.0, None
            if not expired:
                changed = not self._want_enable or self._want_mode != m
                if changed:
                    self._set_request(True, m)
                self._lease_until = now + self.lease_s
                silent = now - self._last_publish
                err = self._repeat_error
        if expired:
            self._request_off(clear_expired=False)  # stays out: a repeated enable is refused too
            raise HardwareError(
                f"ZenohCautery: the lease ran out {now - ended:.3f} s ago (not renewed within lease_s "
                f"{self.lease_s:.3f} s: the caller stalled); requested off — disable() before enabling again"
            )
        if not changed:  # a renewal: the keep-alive thread repeats the request every keepalive_s
            thread = self._thread
            bound = self.stall_bound_s
            if err is None and silent <= bound and thread is not None and thread.is_alive():
                return
            if not self._connected:  # disconnect() ran meanwhile (it stops the keep-alive after marking the link)
                raise NotConnectedError("ZenohCautery: enable during disconnect()")
            self.disable()
            if err is not None:
                why = f"its last publish failed: {err}"
            elif thread is None or not thread.is_alive():
                why = "the keep-alive thread has ended"
            else:
                why = f"nothing published for {silent:.3f} s (bound {bound:.3f} s)"
            raise HardwareError(f"ZenohCautery: the enable request is not being repeated: {why} (requested off)")
        try:
            self._publish_current(wait=False)
        except Exception as e:  # zenoh.ZError
            self.disable()
            raise HardwareError(f"ZenohCautery: publishing the enable command failed: {e}") from e

    def disable(self) -> None:
        """Request the output off now: published at once from this thread, or — when another thread is
        publishing — by that thread right after its put in flight (this call never waits for it). Never
        raises; safe at any time, repeatedly, before connect too. Clears an ended lease."""
        self._request_off(clear_expired=True)

    def _request_off(self, clear_expired: bool) -> None:
        try:
            with self._request_lock:
                self._set_request(False, CauteryMode.OFF)
                if clear_expired:
                    self._lease_expired = False
            self._publish_current(wait=False)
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
